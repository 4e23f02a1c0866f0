"""PyTorch baseline for `pano-gpu bench`: the reference definitions of the three
networks (generate.py) with random weights, median forward time after a warm-up, on
the CPU or, with `--device cuda`, a GPU (FP32; `--tf32` lets matmuls and convolutions
use TF32 tensor cores).

    python3 tests/reference/torch_bench.py --model dpc --res 512x1024 --runs 3
    python3 tests/reference/torch_bench.py --device cuda --tf32 --res 2048x4096 --model dpc

Prints one JSON line per model. Run it on the same machine, back to back with
`pano-gpu bench`, and quote the ratio (docs/benchmarks.md).
"""
import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import generate  # noqa: E402


def build(model, h):
    if model == "slicenet":
        return generate.SliceNet(generate.resnet_encoder("resnet50"), h), False
    if model == "dpc":
        return generate.DPC(h), True
    if model == "layout":
        return generate.Deep3DLayout(generate.resnet_encoder("resnet18")), False
    raise SystemExit(f"unknown model {model}")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", nargs="+", default=["slicenet", "dpc", "layout"])
    parser.add_argument("--res", default="512x1024")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--tf32", action="store_true")
    args = parser.parse_args()
    h, w = map(int, args.res.split("x"))
    device = torch.device(args.device)
    torch.backends.cuda.matmul.allow_tf32 = args.tf32
    torch.backends.cudnn.allow_tf32 = args.tf32
    # Timings end when the device has finished, not when the launches return.
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    gen = torch.Generator().manual_seed(1)
    for name in args.model:
        net, sparse = build(name, h)
        net.eval().to(device)
        inputs = [torch.rand(1, 3, h, w, generator=gen)]
        if sparse:
            inputs.append(generate.sparse_depth(gen, h, w, p=0.02))
        inputs = [x.to(device) for x in inputs]
        times = []
        with torch.inference_mode():
            net(*inputs)
            sync()
            for _ in range(args.runs):
                start = time.perf_counter()
                net(*inputs)
                sync()
                times.append(time.perf_counter() - start)
        times.sort()
        print(json.dumps({"model": name, "res": args.res, "device": args.device, "tf32": args.tf32,
                          "threads": torch.get_num_threads(),
                          "torch": torch.__version__, "median_s": times[len(times) // 2], "best_s": times[0]}),
              flush=True)


if __name__ == "__main__":
    main()
