"""pano-gpu over a dataset with Ray Data: each actor loads its network once and maps
batches of panoramas to depth maps (or room meshes), written one per image and named
after it, with a Parquet table of per-image statistics.

    python examples/ray_depth.py depth    IMAGES OUT --weights weights/slicenet_synth_256x512.safetensors
    python examples/ray_depth.py complete IMAGES OUT --weights weights/dpc_synth_256x512.safetensors --sparse SPARSE
    python examples/ray_depth.py layout   IMAGES OUT --weights weights/layout_synth_256x512.safetensors \
        --depth-weights weights/slicenet_synth_256x512.safetensors

OUT/depth/NAME.npy (or .exr, --format), OUT/meshes/NAME.obj for layout, and the table in
OUT/stats/. On a cluster, start Ray (`ray start --head`, then `ray start --address
HEAD:6379` on each worker) and submit this script (`ray job submit --working-dir .
-- python examples/ray_depth.py ... --address auto --num-gpus 1`): with --num-gpus each
actor holds a GPU, and pano-gpu opens the one Ray gives it (CUDA_VISIBLE_DEVICES).
"""

import argparse
from pathlib import Path

import numpy as np
import ray

import pano_gpu


class Predictor:
    """One network per actor; `__call__` maps a batch of decoded panoramas."""

    def __init__(self, task: str, weights: str, out: str, fmt: str, depth_weights=None, sparse=None):
        self.task, self.fmt = task, fmt
        self.out = Path(out)
        if task == "depth":
            self.net = pano_gpu.Depth(weights)
        elif task == "complete":
            self.net = pano_gpu.Complete(weights)
        else:
            self.net = pano_gpu.Layout(weights, depth_weights=depth_weights)
        self.sparse = Path(sparse) if sparse else None
        (self.out / ("meshes" if task == "layout" else "depth")).mkdir(parents=True, exist_ok=True)

    def sparse_of(self, name: str):
        """The sparse map of image `name`: SPARSE/NAME.exr, .png (mm) or .npy."""
        for ext in ("exr", "png", "npy"):
            path = self.sparse / f"{name}.{ext}"
            if path.is_file():
                return np.load(path) if ext == "npy" else pano_gpu.read_depth(path)
        raise FileNotFoundError(f"no sparse map {name}.exr, .png or .npy in {self.sparse}")

    def write_depth(self, name: str, depth: np.ndarray) -> None:
        path = self.out / "depth" / f"{name}.{self.fmt}"
        if self.fmt == "npy":
            np.save(path, depth)
        else:
            pano_gpu.write_depth(path, depth, overwrite=True)

    def __call__(self, batch: dict) -> dict:
        names = [Path(p).stem for p in batch["path"]]
        images = list(batch["image"])
        stats = {"path": list(batch["path"])}
        if self.task == "layout":
            meshes = [self.net.predict(rgb) for rgb in images]
            for name, mesh in zip(names, meshes):
                mesh.save(self.out / "meshes" / f"{name}.obj", overwrite=True)
            extents = [m.vertices.max(axis=0) - m.vertices.min(axis=0) for m in meshes]
            stats["width_m"] = [float(e[0]) for e in extents]
            stats["depth_m"] = [float(e[1]) for e in extents]
            stats["height_m"] = [float(e[2]) for e in extents]
            return stats
        if self.task == "depth":
            depths = self.net.predict(images)
        else:
            depths = [self.net.predict(rgb, self.sparse_of(n) if self.sparse else None) for n, rgb in zip(names, images)]
        for name, depth in zip(names, depths):
            self.write_depth(name, depth)
        stats["mean_m"] = [float(d.mean()) for d in depths]
        stats["median_m"] = [float(np.median(d)) for d in depths]
        stats["min_m"] = [float(d.min()) for d in depths]
        stats["max_m"] = [float(d.max()) for d in depths]
        return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", choices=["depth", "complete", "layout"])
    parser.add_argument("images", help="a folder (or files Ray reads) of panoramas")
    parser.add_argument("out", help="the output folder")
    parser.add_argument("--weights", required=True)
    parser.add_argument("--depth-weights", help="layout: fit each mesh to this SliceNet's depth")
    parser.add_argument("--sparse", help="complete: a folder of sparse maps named after the images")
    parser.add_argument("--format", choices=["npy", "exr"], default="npy", dest="fmt")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--concurrency", type=int, default=1, help="actors, each with its own network")
    parser.add_argument("--num-gpus", type=float, default=0, help="GPUs per actor")
    parser.add_argument("--address", help="a running Ray cluster (auto); default: a local one")
    parser.add_argument(
        "--num-cpus",
        type=int,
        help="CPUs of the local cluster: each actor holds one, and reading the images needs one more",
    )
    args = parser.parse_args()

    ray.init(address=args.address, num_cpus=None if args.address else args.num_cpus)
    images = ray.data.read_images(args.images, mode="RGB", include_paths=True)
    stats = images.map_batches(
        Predictor,
        fn_constructor_kwargs=dict(
            task=args.task,
            weights=str(Path(args.weights).resolve()),
            out=str(Path(args.out).resolve()),
            fmt=args.fmt,
            depth_weights=str(Path(args.depth_weights).resolve()) if args.depth_weights else None,
            sparse=str(Path(args.sparse).resolve()) if args.sparse else None,
        ),
        batch_size=args.batch_size,
        batch_format="numpy",
        concurrency=args.concurrency,
        num_gpus=args.num_gpus,
    )
    # Run once: the table is small, the outputs are already written by then.
    stats = stats.materialize()
    stats.write_parquet(str(Path(args.out).resolve() / "stats"))
    print(f"wrote {args.out}: {stats.count()} panoramas")


if __name__ == "__main__":
    main()
