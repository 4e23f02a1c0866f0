#!/usr/bin/env python3
"""A tiny stand-in for `pano-gpu synth`, to smoke-test train_dpc.py without it.

Writes, per sample `room_NNNNNN` in the output folder, the files `pano-gpu synth` writes:
`room_NNNNNN.png` (8-bit sRGB equirectangular panorama, H x 2H), `room_NNNNNN_depth.exr`
(one FLOAT channel "Y", metres along each pixel's ray, RLE in 64x64 tiles as the `exr`
crate writes it; inf through a "window"), `room_NNNNNN_layout.obj` (the box) and
`room_NNNNNN.json`. The rooms are boxes seen from a random point, textured with
checkers so that SIFT finds keypoints. Not training data: only a format and plumbing test.

Usage: python3 weights/train/fake_synth.py --count 8 --res 256x512 --seed 1 -o /tmp/fake
"""

import argparse
import json
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from exr_io import write_exr  # noqa: E402


def rays(h, w):
    """Unit rays of pixel centres, pano-gpu's convention (src/geometry/mod.rs): Z up,
    column x at longitude ((x + 0.5) / W * 2 - 1) * pi, row y at latitude
    (1 - (y + 0.5) / H * 2) * pi / 2, image centre along -Y."""
    lon = ((np.arange(w) + 0.5) / w * 2 - 1) * np.pi
    lat = (1 - (np.arange(h) + 0.5) / h * 2) * np.pi / 2
    lon, lat = np.meshgrid(lon, lat)
    return np.stack([np.cos(lat) * np.sin(lon), -np.cos(lat) * np.cos(lon), np.sin(lat)], axis=-1)


def room(h, w, rng):
    size = np.array([rng.uniform(3, 8), rng.uniform(3, 8), rng.uniform(2.4, 3.2)])
    cam = np.array([rng.uniform(0.5, size[0] - 0.5), rng.uniform(0.5, size[1] - 0.5), rng.uniform(1.0, 1.7)])
    lo, hi = -cam, size - cam  # the box in the camera frame
    d = rays(h, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_axes = np.where(d > 0, hi / d, np.where(d < 0, lo / d, np.inf))
    axis = np.argmin(t_axes, axis=-1)
    t = np.take_along_axis(t_axes, axis[..., None], -1)[..., 0]
    p = d * t[..., None] + cam  # room coordinates of the hit
    face = axis * 2 + (np.take_along_axis(d, axis[..., None], -1)[..., 0] > 0)
    base = rng.uniform(0.25, 0.85, (6, 3))
    # Checker in the two in-plane coordinates of each face, 0.4-0.8 m cells.
    cell = rng.uniform(0.4, 0.8)
    u = np.where(axis == 0, p[..., 1], p[..., 0])
    v = np.where(axis == 2, p[..., 1], p[..., 2])
    checker = ((np.floor(u / cell) + np.floor(v / cell)) % 2)[..., None]
    shade = 0.6 + 0.4 * np.abs(np.take_along_axis(d, axis[..., None], -1))
    rgb = base[face] * (0.7 + 0.3 * checker) * shade
    # A window on one wall: nothing behind it (depth inf), bright.
    wall = rng.integers(0, 4)
    win = (face == wall) & (np.abs(np.where(wall < 2, p[..., 1] - size[1] / 2, p[..., 0] - size[0] / 2)) < 0.6) \
        & (np.abs(p[..., 2] - 1.5) < 0.5)
    depth = t.astype(np.float32)
    depth[win] = np.inf
    rgb[win] = 0.95
    rgb = np.clip(rgb + rng.normal(0, 0.01, rgb.shape), 0, 1)
    return (rgb * 255 + 0.5).astype(np.uint8), depth, lo, hi, cam, size


def write_obj(path, lo, hi):
    v = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    quads = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    with open(path, "w") as f:
        f.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v)
        for a, b, c, d in quads:
            f.write(f"f {a} {b} {c}\nf {a} {c} {d}\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--res", default="256x512")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("-o", "--out", required=True)
    args = ap.parse_args(argv)
    h, w = map(int, args.res.lower().split("x"))
    os.makedirs(args.out, exist_ok=True)
    for i in range(args.count):
        seed = args.seed + i
        rng = np.random.default_rng(seed)
        rgb, depth, lo, hi, cam, size = room(h, w, rng)
        stem = os.path.join(args.out, f"room_{seed:06d}")
        cv2.imwrite(stem + ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        write_exr(stem + "_depth.exr", depth, name="depth")
        write_obj(stem + "_layout.obj", lo, hi)
        with open(stem + ".json", "w") as f:
            json.dump({"seed": seed, "fake": True, "room_size_m": size.tolist(), "camera_m": cam.tolist()}, f)
    print(f"{args.count} fake samples at {h}x{w} in {args.out}")


if __name__ == "__main__":
    main()
