"""PyTorch CPU baseline for `pano-gpu bench`: the reference definitions of the three
networks (generate.py) with random weights, median forward time after a warm-up.

    python3 tests/reference/torch_bench.py --model dpc --res 512x1024 --runs 3

Prints one JSON line per model. Run it on the same machine in the same session as
`pano-gpu bench` and quote the ratio.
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
    args = parser.parse_args()
    h, w = map(int, args.res.split("x"))
    gen = torch.Generator().manual_seed(1)
    for name in args.model:
        net, sparse = build(name, h)
        net.eval()
        inputs = [torch.rand(1, 3, h, w, generator=gen)]
        if sparse:
            inputs.append(generate.sparse_depth(gen, h, w, p=0.02))
        times = []
        with torch.inference_mode():
            net(*inputs)
            for _ in range(args.runs):
                start = time.perf_counter()
                net(*inputs)
                times.append(time.perf_counter() - start)
        times.sort()
        print(json.dumps({"model": name, "res": args.res, "threads": torch.get_num_threads(),
                          "torch": torch.__version__, "median_s": times[len(times) // 2], "best_s": times[0]}),
              flush=True)


if __name__ == "__main__":
    main()
