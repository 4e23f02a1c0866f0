#!/usr/bin/env python3
"""Trains SliceNet (docs/networks/slicenet.md, the default) or DPC (docs/networks/dpc.md)
from scratch on `pano-gpu synth` folders.

The networks are the PyTorch reference's `SliceNet` and `DPC`
(tests/reference/generate.py), imported, not copied; their state-dict keys are the
contract with `pano-gpu convert` and are saved unchanged. Runs on CPU (the default where
there is no GPU) or CUDA (`--device cuda`).

Models.
    slicenet  SliceNet(encoder(--backbone), H, hidden=--hidden), RGB only: a torchvision
              ResNet (no pretrained weights: nothing is downloaded) or EfficientNet-Lite
              0-2 (docs/networks/efficientnet.md), whose encoder starts from its ImageNet
              weights (training.py, imagenet_checkpoint: a pip package, recorded as the
              checkpoint's `pretrained`) unless --init or --resume gives weights. Defaults
              resnet18 and hidden 128: 14.4 M parameters at 256x512 (28.8 MB in f16).
              Sizes: the published 256x512 and 512x1024 only (the decoder has log2 H
              blocks, and the checkpoint's `full_size` names one of the two).
    dpc       DPC(H, base=--base, ff=--ff), RGB + a sparse depth map drawn per sample
              (below). Sizes: W = 2H, H a power of two >= 256. Its decoder pads zeros
              along the height (docs/networks/dpc.md: reflection there, as first
              defined, made every prediction constant down the columns); the recipe
              still warns if the first prediction is column-constant.

Data. Each folder holds, per sample `STEM`: `STEM.png` (8-bit sRGB RGB panorama, 2:1)
and `STEM_depth.exr` (float metres along each pixel's ray, channel Y, read with the
OpenEXR package; 0, inf or NaN = no depth); with --object-weight also
`STEM_layout.exr`, the depth of the room's layout alone (`pano-gpu simulate
STEM_layout.obj --bernoulli 1 --size HxW`, weights/train/README.md); the `.json` files are
not used. Samples are resized to --size if they differ (RGB: area/bilinear, depth: nearest).
Everything is read into memory once (uint8 RGB + float32 depth: 0.92 MB per 256x512
sample, 1.8 GB for 2000; with --object-weight a uint8 mask more, 1.05 MB) unless that would pass --max-memory-gb, in which case samples
are read from disk at each use. Nothing is held out here: evaluate on a separate folder
made with another seed (README.md).

Sparse input (DPC only), drawn anew for every training sample (dpc.md, "Sparse depth
patterns"):
    50%  LiDAR: one head at the camera, 360 deg, beams uniform in {0, 16, 32, 64} (so
         12.5% of all samples have 0 beams: no sparse input, pure prediction; 16 / 32 /
         64 beams 12.5% each), simulated as `pano-gpu simulate --lidar` does at the
         camera centre (src/sparse/mod.rs, `lidar`): beam b of N at elevation
         (b / (N - 1) - 0.5) * vfov, a shot every `step` degrees of azimuth; each shot
         reads the depth of the pixel its ray falls in, the return gets isotropic 3D
         gaussian noise and is projected back into the panorama, the nearest return
         staying where several share a pixel. So the noise moves returns into the
         neighbouring rows (1 cm at 2 m is 0.3 deg; a row at 256x512 is 0.7 deg) and,
         at depth edges, onto the other surface's pixels; a tilt makes each beam a
         curve across the rows. Per sample: vfov uniform in [30, 40] deg (dpc.md),
         step in [0.1, 0.4] deg, noise sigma per axis in [0, 2] cm, pitch and roll each
         in [-1, 1] deg (`--check-lidar PANO_GPU` checks this simulation against
         pano-gpu's). (Until 2026-12-17 each beam was one exact pixel row with range
         noise only, and the network trained so kept a quarter of its gain on exact
         rows with `simulate`'s maps: on 10 held-out rooms, MAE
         0.189 m without samples, 0.149 m with 32 exact rows, 0.179 m with `simulate
         --lidar beams=32,vfov=30,step=0.2,noise=0.01`.)
    25%  Bernoulli: each valid pixel kept with probability p, log-uniform in [1%, 25%].
    25%  Feature points: depth at OpenCV SIFT keypoints of the grey image
         (nfeatures 8000, edgeThreshold 5; contrastThreshold the first of 0.04, 0.02,
         0.01, 0.005 giving >= --min-features points: synthetic renders have less
         texture than photos, where the thesis used 0.1). Keypoints are found once per
         image at the training size and cached; they follow the augmentation.
Only valid ground-truth pixels (finite, > 0) are ever sampled. SliceNet skips all this.

Augmentation (valid for equirectangular panoramas, applied to RGB, depth and keypoints
together): a random circular shift along the width (a turn about the vertical axis) and
a horizontal flip with probability 0.5. Photometric, on 80% of the samples (RGB only:
another camera's picture of the same room): gamma log-uniform in [0.75, 1.35], gain
[0.7, 1.3], contrast [0.75, 1.25] about mid-grey, per-channel white balance +-8%,
saturation [0.6, 1.3]; then on 20% of those (16% of all) a Gaussian blur (sigma 0.3-1.2
px) and on 30% (24% of all) a JPEG round trip at quality 40-95 (PHOTOMETRIC). Missing
caps, on --missing-caps of the samples (default none): the image black near the zenith,
the nadir or both, as a rig that did not see them leaves it (Stanford2D3D's panoramas;
training.py, MISSING_CAPS, the layout recipe's); the depth and a LiDAR's or Bernoulli
points stay whole (feature points under a cap are dropped), so the network learns
to carry the ceiling and floor on where it sees nothing.

Initialisation: --init WEIGHTS.safetensors (a `pano-gpu convert` file, such as the
shipped default) starts from those weights with a new optimizer and schedule: how a
long run continues from the shipped weights across runs without optimizer
checkpoints in git. Otherwise the output starts at the training depths' scale (below).

Loss, over valid ground-truth pixels only:
    loss = BerHu + 0.5 * (1 - SSIM) / 2
    BerHu (reverse Huber): |e| where |e| <= c, (e^2 + c^2) / (2c) elsewhere, with
        c = 0.2 * max |e| over the batch's valid pixels (Laina et al. 2016); a weighted
        mean with --object-weight W: W on the pixels of things in front of the room's
        layout (depth under 0.97 x the layout's depth), 1 elsewhere. Such pixels are
        some 9% of the synthetic rooms' and the network got them worst on Structured3D
        (CHANGELOG.md, 2026-12-18).
    SSIM of predicted against true depth, both divided by the sample's largest true
        depth, 3x3 box window on spherically padded maps (circular along the width,
        reflect along the height), C1 = 0.01^2, C2 = 0.03^2; invalid truth pixels are
        filled with the (detached) prediction and the mean is taken over pixels whose
        whole 3x3 window is valid.
MAE (metres, valid pixels) is logged beside it (for DPC also per sparse pattern).

Optimisation: AdamW (betas 0.9 / 0.999, weight decay 0.01 on weights of 2+ dims, none
on biases, norms and PReLU slopes), gradient norm clipped at 1.0, linear warm-up over
--warmup-steps, then cosine decay to 1% of --lr over the budget: the schedule's progress
is max(elapsed / --minutes, step / --max-steps). The output starts at the training
depths' scale: DPC's head bias at their median; SliceNet's last block ends in a
one-channel BatchNorm + PReLU, whose BN bias starts at the median and weight at the
standard deviation. BatchNorm runs in train mode (batch statistics, running averages
kept for inference), SliceNet's Dropout (LSTM and after it, 0.5) as defined. Training
stops when the wall-clock budget (--minutes, training time only: loading is not
counted) or --max-steps is reached, or on SIGINT / SIGTERM. A non-finite loss stops the
run without saving (the last checkpoint written stays).

Output: every --save-minutes and at the end, OUT (the authors' form, which `pano-gpu
convert` reads):
    {'kwargs': slicenet: {'backbone', 'full_size', 'hidden', 'height', 'width', 'steps',
                          'minutes', 'recipe', 'data'}
               dpc:      {'height', 'width', 'base', 'ff', 'steps', 'minutes', 'recipe',
                          'data'},
     'state_dict': model.state_dict() (CPU tensors, keys unchanged)}
and OUT.resume (optimizer, step, elapsed time, random states) for --resume; each written
to a temporary name and renamed. --resume OUT continues the step count, the elapsed time
and the schedule (the budget --minutes is the total over all runs: pass a larger one to
train longer); the model and its sizes come from the checkpoint; without OUT.resume it
loads the weights only and starts a new schedule.

Example: python3 weights/train/train_depth.py --model slicenet --data data/train \\
             --minutes 60 --batch 4 --threads 2 --out slicenet_synth.pth
"""

import argparse
import concurrent.futures
import glob
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time

import cv2
import numpy as np
import OpenEXR
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "reference"))
from training import (PHOTOMETRIC, atomic_save, device_shims, load_imagenet_encoder, load_init, log, lr_at,  # noqa: E402
                      make_optimizer, missing_caps, photometric, restore)
import generate as reference  # noqa: E402  (the SliceNet and DPC definitions)

RECIPE = "weights/train/train_depth.py"
MODELS = ("slicenet", "dpc")
SLICENET_SIZES = ((256, 512), (512, 1024))  # full_size False / True
DEFAULTS = {
    "slicenet": {"height": 256, "width": 512, "backbone": "resnet18", "hidden": 128},
    "dpc": {"height": 256, "width": 512, "base": 64, "ff": 2048},
}

# --- the recipe's constants (the docstring states them) ------------------------------
PATTERN_SHARES = {"lidar": 0.50, "bernoulli": 0.25, "features": 0.25}
LIDAR_BEAMS = (0, 16, 32, 64)
LIDAR_VFOV_DEG = (30.0, 40.0)
LIDAR_STEP_DEG = (0.1, 0.4)
LIDAR_NOISE_M = (0.0, 0.02)
LIDAR_TILT_DEG = 1.0
BERNOULLI_P = (0.01, 0.25)
SIFT_CONTRAST = (0.04, 0.02, 0.01, 0.005)
SIFT_EDGE = 5
SIFT_MAX = 8000
BERHU_C = 0.2
OBJECT_MARGIN = 0.97  # depth under this share of the layout's: a thing in front of the walls
SSIM_WEIGHT = 0.5
SSIM_C1, SSIM_C2 = 0.01 ** 2, 0.03 ** 2
CLIP_NORM = 1.0
KINDS = ("none", "lidar", "bernoulli", "features")  # "none": no sparse input (DPC: 0 beams)


def parse_size(text, model):
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size {text}: expected HxW, e.g. 256x512")
    if model == "slicenet":
        # log2(H) decoder blocks; `full_size` (the converter checks it) names 256x512 or 512x1024.
        if (h, w) not in SLICENET_SIZES:
            raise SystemExit(f"--size {text}: SliceNet takes 256x512 or 512x1024 (the published sizes)")
    # DPC: the decoder doubles the height log2(H) times from 1, and the last level's
    # compression needs H/32 >= 8 (tests/reference/generate.py): H = 256, 512, 1024, ...
    elif w != 2 * h or h < 256 or h & (h - 1):
        raise SystemExit(f"--size {text}: DPC needs W = 2H with H a power of two >= 256")
    return h, w


# --- data ------------------------------------------------------------------------------


def find_samples(dirs, with_layout):
    """(png, depth exr, layout depth exr or None) per sample."""
    samples = []
    for d in dirs:
        if not os.path.isdir(d):
            raise SystemExit(f"--data {d}: not a folder")
        found = 0
        for exr in sorted(glob.glob(os.path.join(d, "*_depth.exr"))):
            stem = exr[: -len("_depth.exr")]
            png = stem + ".png"
            if os.path.isfile(png):
                layout = stem + "_layout.exr" if with_layout else None
                if layout and not os.path.isfile(layout):
                    raise SystemExit(f"{layout}: missing (--object-weight needs each sample's layout depth: "
                                     "weights/train/README.md)")
                samples.append((png, exr, layout))
                found += 1
        if not found:
            raise SystemExit(f"--data {d}: no STEM.png with STEM_depth.exr in it")
    return samples


def read_depth(path):
    """The depth channel (Y; else Z, R or a file's only channel) as float32 H x W."""
    with OpenEXR.File(path) as f:
        channels = f.channels()
        for name in ("Y", "Z", "R"):
            if name in channels:
                break
        else:
            if len(channels) != 1:
                raise SystemExit(f"{path}: no Y, Z or R channel among {sorted(channels)}")
            name = next(iter(channels))
        return np.asarray(channels[name].pixels, dtype=np.float32)


def load_sample(png, exr, layout, h, w):
    """rgb uint8 (H,W,3), depth float32 (H,W) and, given `layout`, the mask (uint8) of the
    pixels of things in front of the layout."""
    bgr = cv2.imread(png, cv2.IMREAD_COLOR)
    if bgr is None:
        raise SystemExit(f"{png}: cannot read")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    depth = read_depth(exr)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
    if rgb.shape[:2] != depth.shape:
        raise SystemExit(f"{png}: {rgb.shape[1]}x{rgb.shape[0]} against a {depth.shape[1]}x{depth.shape[0]} depth")
    if rgb.shape[1] != 2 * rgb.shape[0]:
        raise SystemExit(f"{png}: {rgb.shape[1]}x{rgb.shape[0]} is not 2:1")
    if rgb.shape[:2] != (h, w):
        shrink = rgb.shape[0] > h
        rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        depth = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
    objects = None
    if layout:
        shell = read_depth(layout)
        if shell.shape != (h, w):
            shell = cv2.resize(shell, (w, h), interpolation=cv2.INTER_NEAREST)
        objects = ((depth > 0) & (depth < OBJECT_MARGIN * shell)).astype(np.uint8)
    return np.ascontiguousarray(rgb), depth, objects


def keypoints(rgb, depth, min_points):
    """Flat indices (y * W + x) of SIFT keypoints on valid depth, and the threshold used."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    for contrast in SIFT_CONTRAST:
        sift = cv2.SIFT_create(nfeatures=SIFT_MAX, contrastThreshold=contrast, edgeThreshold=SIFT_EDGE)
        kps = sift.detect(grey, None)
        if len(kps) >= min_points:
            break
    h, w = depth.shape
    if not kps:
        return np.zeros(0, np.int32), contrast
    pts = np.array([k.pt for k in kps], dtype=np.float32)
    # OpenCV puts pixel centres at integers: a keypoint belongs to the pixel it rounds to.
    x = np.clip(np.floor(pts[:, 0] + 0.5), 0, w - 1).astype(np.int64)
    y = np.clip(np.floor(pts[:, 1] + 0.5), 0, h - 1).astype(np.int64)
    idx = np.unique(y * w + x)
    return idx[depth.reshape(-1)[idx] > 0].astype(np.int32), contrast


class Dataset:
    """The samples, in memory when they fit --max-memory-gb; SIFT keypoints with `sift`."""

    def __init__(self, samples, h, w, sift, min_features, max_memory_gb, workers):
        self.samples, self.h, self.w = samples, h, w
        self.sift, self.min_features = sift, min_features
        self.kp = [None] * len(samples)
        self.with_layout = bool(samples) and samples[0][2] is not None
        self.bytes_per_sample = h * w * (3 + 4 + int(self.with_layout))
        self.in_memory = len(samples) * self.bytes_per_sample <= max_memory_gb * 2 ** 30
        self.rgb = self.depth = self.objects = None
        t0 = time.time()
        contrasts = []
        if self.in_memory:
            self.rgb = np.empty((len(samples), h, w, 3), np.uint8)
            self.depth = np.empty((len(samples), h, w), np.float32)
            if self.with_layout:
                self.objects = np.empty((len(samples), h, w), np.uint8)

            def load(i):
                self.rgb[i], self.depth[i], objects = load_sample(*samples[i], h, w)
                if objects is not None:
                    self.objects[i] = objects
                if sift:
                    self.kp[i], c = keypoints(self.rgb[i], self.depth[i], min_features)
                    return c
                return None

            # cv2 and numpy release the GIL: decode on a few threads (not counted in the budget).
            with concurrent.futures.ThreadPoolExecutor(max(1, workers)) as pool:
                for i, c in enumerate(pool.map(load, range(len(samples)))):
                    contrasts.append(c)
                    if (i + 1) % 250 == 0:
                        log(f"  loaded {i + 1}/{len(samples)} ({time.time() - t0:.0f} s)")
            some = self.depth[:: max(1, len(samples) // 64)]
        else:
            log(f"  {len(samples)} samples ({len(samples) * self.bytes_per_sample / 2 ** 30:.2f} GiB) pass "
                f"--max-memory-gb {max_memory_gb}: reading from disk at each use")
            some = np.stack([self.get(i)[1] for i in range(0, len(samples), max(1, len(samples) // 16))])
        valid = some[some > 0]
        self.median_depth = float(np.median(valid)) if valid.size else 3.0
        self.std_depth = float(np.std(valid)) if valid.size else 1.0
        self.load_seconds = time.time() - t0
        counts = [len(k) for k in self.kp if k is not None]
        contrasts = [c for c in contrasts if c is not None]
        self.kp_stats = (float(np.mean(counts)) if counts else 0.0,
                         {c: contrasts.count(c) for c in SIFT_CONTRAST if contrasts.count(c)})

    def __len__(self):
        return len(self.samples)

    def get(self, i):
        """rgb, depth, keypoints (or None), object mask (or None)."""
        if self.in_memory:
            objects = self.objects[i] if self.with_layout else None
            return self.rgb[i], self.depth[i], self.kp[i], objects
        rgb, depth, objects = load_sample(*self.samples[i], self.h, self.w)
        if self.sift and self.kp[i] is None:
            self.kp[i] = keypoints(rgb, depth, self.min_features)[0]
        return rgb, depth, self.kp[i], objects


def lidar(depth, beams, vfov_deg, step_deg, noise_m, pitch_deg, roll_deg, rng):
    """A LiDAR head at the camera centre, as `pano-gpu simulate` makes it (src/sparse/mod.rs,
    `lidar`, in pano-gpu's camera frame, src/geometry: z up, pixel centres at integers):
    the sparse map, H x W metres, 0 where no return landed."""
    h, w = depth.shape
    if beams == 0:
        return np.zeros((h, w), np.float32)
    t = np.arange(beams) / (beams - 1) if beams > 1 else np.array([0.5])
    elevation = (t - 0.5) * math.radians(vfov_deg)
    azimuth = np.arange(round(360.0 / step_deg)) * math.radians(step_deg)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    local = np.stack([np.cos(el) * np.sin(az), -np.cos(el) * np.cos(az), np.sin(el)], -1).reshape(-1, 3)
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    rot_x = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    rot_y = np.array([[math.cos(r), 0, math.sin(r)], [0, 1, 0], [-math.sin(r), 0, math.cos(r)]])
    x, y = pixel_of(local @ (rot_x @ rot_y).T, h, w)
    d = depth[y, x]
    hit = np.isfinite(d) & (d > 0)
    x, y, d = x[hit], y[hit], d[hit]
    point = pixel_ray(x, y, h, w) * d[:, None] + rng.normal(0, noise_m, (d.size, 3))
    ranges = np.linalg.norm(point, axis=1)
    kept = ranges >= 1e-3
    x, y = pixel_of(point[kept], h, w)
    nearest = np.full(h * w, np.inf)
    np.minimum.at(nearest, y * w + x, ranges[kept])
    return np.where(np.isfinite(nearest), nearest, 0).astype(np.float32).reshape(h, w)


def pixel_of(d, h, w):
    """The pixel (x, y) each direction d (N, 3) falls in (pano-gpu's `ray_pixel`)."""
    lon = np.arctan2(d[:, 0], -d[:, 1])
    lat = np.arcsin(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1, 1))
    x = (lon / (2 * math.pi) + 0.5) * w - 0.5
    y = (0.5 - lat / math.pi) * h - 0.5
    return (np.clip(np.floor(x + 0.5), 0, w - 1).astype(np.int64),
            np.clip(np.floor(y + 0.5), 0, h - 1).astype(np.int64))


def pixel_ray(x, y, h, w):
    """The unit rays (N, 3) through the centres of pixels (x, y) (pano-gpu's `pixel_ray`)."""
    lon = ((x + 0.5) / w * 2 - 1) * math.pi
    lat = (1 - (y + 0.5) / h * 2) * (math.pi / 2)
    return np.stack([np.cos(lat) * np.sin(lon), -np.cos(lat) * np.cos(lon), np.sin(lat)], -1)


def check_lidar(pano_gpu):
    """Asserts that lidar() makes `pano-gpu simulate --lidar`'s map (binary `pano_gpu`)
    from a box room's depth, for a tilted noiseless head: the same pixels, the same
    ranges. Measured on 2026-12-17: identical pixels, ranges within 5e-7 m."""
    h, w = 256, 512
    x, y = np.meshgrid(np.arange(w), np.arange(h))
    ray = pixel_ray(x.ravel(), y.ravel(), h, w)
    lo, hi = np.array([-2.0, -1.5, -1.4]), np.array([3.0, 2.5, 1.3])  # the walls about the camera
    with np.errstate(divide="ignore"):  # a ray along a wall never meets it: inf
        depth = np.min(np.where(ray >= 0, hi, lo) / ray, axis=1).reshape(h, w).astype(np.float32)
    head = {"beams": 32, "vfov": 35.0, "step": 0.2, "pitch": 1.5, "roll": -0.7}
    with tempfile.TemporaryDirectory() as tmp:
        room, out = os.path.join(tmp, "box.exr"), os.path.join(tmp, "lidar.exr")
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": depth}).write(room)
        spec = ",".join(f"{k}={v}" for k, v in head.items()) + ",noise=0"
        subprocess.run([pano_gpu, "simulate", room, "--lidar", spec, "-o", out], check=True,
                       stdout=subprocess.DEVNULL)
        theirs = read_depth(out)
    ours = lidar(depth, head["beams"], head["vfov"], head["step"], 0.0, head["pitch"], head["roll"],
                 np.random.default_rng(0))
    differ = int(((ours > 0) != (theirs > 0)).sum())
    both = (ours > 0) & (theirs > 0)
    assert both.any(), "no LiDAR sample in both maps"
    worst = float(np.abs(ours[both] - theirs[both]).max())
    assert differ == 0 and worst < 1e-4, f"{differ} pixels differ, ranges by up to {worst} m"
    log(f"check-lidar: lidar() gives `{pano_gpu} simulate --lidar {spec}`'s {both.sum()} samples "
        f"(ranges within {worst:.1e} m)")


def draw_sample(rgb, depth, kp, objects, rng, with_sparse, caps_share):
    """One augmented training sample: rgb uint8 (H,W,3), depth (1,H,W), sparse (1,H,W)
    or None, kind index, object mask (1,H,W) or None. On `caps_share` of the samples the
    image is black near a pole or both (the depth stays whole)."""
    h, w = depth.shape
    flip = rng.random() < 0.5
    shift = int(rng.integers(w))
    # Flip, then turn by `shift` columns: column j of the result is column cols[j].
    cols = (np.arange(w) - shift) % w
    if flip:
        cols = w - 1 - cols
    rgb, depth = rgb[:, cols], depth[:, cols]  # one gather each (a copy)
    objects = objects[None, :, cols] if objects is not None else None
    if rng.random() < PHOTOMETRIC["share"]:
        rgb = photometric(rgb, rng)
    # At share 0 no number is drawn: earlier recipes keep their random streams.
    capped = caps_share > 0 and rng.random() < caps_share
    if capped:
        rgb = missing_caps(rgb, rng)
    if not with_sparse:
        return rgb, depth[None], None, 0, objects
    kind = rng.choice(list(PATTERN_SHARES), p=list(PATTERN_SHARES.values()))
    if kind == "lidar":
        beams = int(rng.choice(LIDAR_BEAMS))
        if beams == 0:
            kind = "none"
        tilt = rng.uniform(-LIDAR_TILT_DEG, LIDAR_TILT_DEG, 2)
        sparse = lidar(depth, beams, rng.uniform(*LIDAR_VFOV_DEG), rng.uniform(*LIDAR_STEP_DEG),
                       rng.uniform(*LIDAR_NOISE_M), tilt[0], tilt[1], rng)
        return rgb, depth[None], sparse[None], KINDS.index(kind), objects
    sparse = np.zeros((h, w), np.float32)
    if kind == "bernoulli":
        p = math.exp(rng.uniform(math.log(BERNOULLI_P[0]), math.log(BERNOULLI_P[1])))
        keep = (depth > 0) & (rng.random((h, w)) < p)
        sparse[keep] = depth[keep]
    else:
        # The keypoints follow the flip and the turn; they were kept on valid depth only.
        ky, kx = kp // w, kp % w
        if flip:
            kx = w - 1 - kx
        kx = (kx + shift) % w
        if capped:
            # Under a missing cap a feature detector finds nothing.
            seen = rgb[ky, kx].any(axis=1)
            ky, kx = ky[seen], kx[seen]
        sparse[ky, kx] = depth[ky, kx]
    return rgb, depth[None], sparse[None], KINDS.index(kind), objects


class Batches:
    """Draws batches on background threads (numpy and OpenCV release the GIL): rgb uint8
    (B,H,W,3), depth (B,1,H,W), sparse (B,1,H,W) or None, kinds (B,) int64, object masks
    (B,1,H,W) uint8 or None. One worker
    draws from `rng` itself. Several (a GPU outruns one) each draw whole batches from a
    generator seeded from `rng`, which advances it (a resumed run draws new samples);
    the order in which their batches arrive is not reproducible."""

    def __init__(self, data, batch, rng, with_sparse, caps_share, pin, workers=1, prefetch=3):
        self.data, self.batch = data, batch
        self.with_sparse, self.caps_share, self.pin = with_sparse, caps_share, pin
        self.q = queue.Queue(max(prefetch, workers + 1))
        self.stop = threading.Event()
        rngs = [rng] if workers == 1 else [np.random.default_rng(int(x)) for x in rng.integers(2 ** 63, size=workers)]
        self.threads = [threading.Thread(target=self._run, args=(r,), daemon=True) for r in rngs]
        for t in self.threads:
            t.start()

    def _run(self, rng):
        try:
            while not self.stop.is_set():
                idx = rng.integers(len(self.data), size=self.batch)
                items = [draw_sample(*self.data.get(int(i)), rng, self.with_sparse, self.caps_share) for i in idx]
                out = [torch.from_numpy(np.stack([it[0] for it in items])),
                       torch.from_numpy(np.stack([it[1] for it in items])),
                       torch.from_numpy(np.stack([it[2] for it in items])) if self.with_sparse else None,
                       torch.tensor([it[3] for it in items], dtype=torch.int64),
                       torch.from_numpy(np.stack([it[4] for it in items])) if self.data.with_layout else None]
                if self.pin:
                    out = [t.pin_memory() if t is not None else None for t in out]
                while not self.stop.is_set():
                    try:
                        self.q.put(out, timeout=0.5)
                        break
                    except queue.Full:
                        pass
        except BaseException as e:  # surface errors in the main thread
            self.q.put(e)

    def next(self):
        item = self.q.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self):
        self.stop.set()


# --- loss --------------------------------------------------------------------------------


def spherical_pad(x, p):
    x = F.pad(x, (p, p, 0, 0), mode="circular")
    return F.pad(x, (0, 0, p, p), mode="reflect")


def berhu(pred, gt, mask, weight=None):
    """Mean over valid pixels, weighted by `weight` where given, masked by multiplication
    (no boolean indexing, no sync)."""
    err = (pred - gt).abs()
    c = (BERHU_C * (err * mask).amax()).detach().clamp_min(1e-6)
    m = mask.to(pred.dtype) if weight is None else mask * weight
    b = torch.where(err <= c, err, (err * err + c * c) / (2 * c))
    return (b * m).sum() / m.sum().clamp_min(1)


def ssim_term(pred, gt, mask):
    """(1 - SSIM) / 2 over pixels whose whole 3x3 window has valid ground truth."""
    m = mask.float()
    scale = (gt * m).amax(dim=(1, 2, 3), keepdim=True).clamp_min(1e-3)
    x = pred / scale
    y = torch.where(mask, gt, pred.detach()) / scale
    x, y = spherical_pad(x, 1), spherical_pad(y, 1)
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sxx = F.avg_pool2d(x * x, 3, 1) - mu_x * mu_x
    syy = F.avg_pool2d(y * y, 3, 1) - mu_y * mu_y
    sxy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    ssim = ((2 * mu_x * mu_y + SSIM_C1) * (2 * sxy + SSIM_C2)) / (
        (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (sxx + syy + SSIM_C2))
    inside = 1 - F.max_pool2d(spherical_pad(1 - m, 1), 3, 1)  # eroded mask
    return (((1 - ssim) / 2).clamp(0, 1) * inside).sum() / inside.sum().clamp_min(1)


# --- model and checkpoints -------------------------------------------------------------


def build_model(name, cfg):
    if name == "slicenet":
        return reference.SliceNet(reference.encoder(cfg["backbone"]), cfg["height"], hidden=cfg["hidden"])
    return reference.DPC(cfg["height"], base=cfg["base"], ff=cfg["ff"])


def init_output_scale(name, model, median, std):
    with torch.no_grad():
        if name == "slicenet":
            bn = model.decoder[-1].layers[1]  # the last block: conv -> BatchNorm2d(1) -> PReLU(1)
            bn.bias.fill_(median)
            bn.weight.fill_(std)
        else:
            model.head.bias.fill_(median)


def check_vertical(pred):
    """Warns when the prediction is the same down every column. A decoder that starts
    from height 1, upsamples by nearest neighbours and pads by reflection along the
    height (DPC before dpc.md's revision of 2026-12-15) can only make column-constant
    maps: every row sees the same values. Zero padding along the height (SliceNet's
    decoder, and DPC's since the revision) is where the vertical structure comes from."""
    spread = (pred - pred[:, :, :1]).abs().amax().item()
    if spread < 1e-6:
        log("WARNING: the network's output is constant down every column (max deviation "
            f"{spread:.1e} m): it cannot fit a room's depth; see check_vertical() in {RECIPE}")
    return spread


def checkpoint_kwargs(name, cfg, step, elapsed, data):
    h, w = int(cfg["height"]), int(cfg["width"])
    if name == "slicenet":
        kwargs = {"backbone": str(cfg["backbone"]), "full_size": h == 512, "hidden": int(cfg["hidden"]),
                  "height": h, "width": w}
    else:
        kwargs = {"height": h, "width": w, "base": int(cfg["base"]), "ff": int(cfg["ff"])}
    if "pretrained" in cfg:
        kwargs["pretrained"] = cfg["pretrained"]
    kwargs.update({"steps": int(step), "minutes": round(float(elapsed) / 60, 2), "recipe": RECIPE, "data": data})
    return kwargs


def save(out, name, model, cfg, step, elapsed, opt, rng, data):
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    atomic_save({"kwargs": checkpoint_kwargs(name, cfg, step, elapsed, data), "state_dict": state}, out)
    atomic_save({"model": name, "step": int(step), "elapsed_s": float(elapsed), "optimizer": opt.state_dict(),
                 "config": cfg, "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()},
                out + ".resume")


def resolve_config(args):
    """The model and its sizes: from --resume's checkpoint, else the options (defaults)."""
    resumed = sidecar = None
    if args.resume:
        resumed = torch.load(args.resume, map_location="cpu", weights_only=True)
        if os.path.isfile(args.resume + ".resume"):
            sidecar = torch.load(args.resume + ".resume", map_location="cpu", weights_only=False)
        found = "slicenet" if "backbone" in resumed["kwargs"] else "dpc"
        if args.model and args.model != found:
            raise SystemExit(f"--model {args.model}, but {args.resume} is a {found} checkpoint")
        name = found
    else:
        name = args.model or "slicenet"
    cfg = dict(DEFAULTS[name])
    if resumed:
        cfg.update({k: resumed["kwargs"][k] for k in cfg})
        if "pretrained" in resumed["kwargs"]:
            cfg["pretrained"] = resumed["kwargs"]["pretrained"]
    options = {"slicenet": ("backbone", "hidden"), "dpc": ("base", "ff")}
    for other, keys in options.items():
        for key in keys:
            value = getattr(args, key)
            if value is None:
                continue
            if other != name:
                raise SystemExit(f"--{key} is for --model {other}, not {name}")
            if resumed and value != cfg[key]:
                raise SystemExit(f"--{key} {value}, but {args.resume} has {key} {cfg[key]}")
            cfg[key] = value
    if args.size:
        h, w = parse_size(args.size, name)
        if resumed and (h, w) != (cfg["height"], cfg["width"]):
            raise SystemExit(f"--size {args.size}, but {args.resume} is for {cfg['height']}x{cfg['width']}")
        cfg["height"], cfg["width"] = h, w
    parse_size(f"{cfg['height']}x{cfg['width']}", name)
    return name, cfg, resumed, sidecar


# --- main --------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=MODELS, default=None, help="slicenet (default) or dpc")
    ap.add_argument("--data", nargs="+", help="synth folder(s)")
    ap.add_argument("--size", default=None, help="HxW (default 256x512, or the resumed checkpoint's)")
    ap.add_argument("--backbone", default=None,
                    help="SliceNet: a torchvision ResNet name (default resnet18) or efficientnet_lite0..2 "
                         "(starts from ImageNet weights)")
    ap.add_argument("--hidden", type=int, default=None, help="SliceNet: LSTM width (default 128; published 512)")
    ap.add_argument("--base", type=int, default=None, help="DPC: encoder width (default 64; smaller only for tests)")
    ap.add_argument("--ff", type=int, default=None, help="DPC: attention feed-forward width (default 2048)")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--warmup-steps", type=int, default=200)
    ap.add_argument("--minutes", type=float, default=60.0, help="wall-clock training budget, all runs together")
    ap.add_argument("--max-steps", type=int, default=0, help="also stop after this many steps (0: no limit)")
    ap.add_argument("--out", default=None,
                    help="checkpoint to write (.pth); default: --resume's, else slicenet_synth.pth / dpc_synth.pth")
    ap.add_argument("--resume", default=None, help="a checkpoint of this script to continue")
    ap.add_argument("--init", default=None,
                    help="start from these weights (.safetensors, e.g. the shipped default; "
                         "same sizes), with a new optimizer and schedule")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=os.cpu_count(), help="torch CPU threads (and data loading)")
    ap.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:N")
    ap.add_argument("--workers", type=int, default=1,
                    help="threads drawing batches (augmentation, sparse patterns); more for a GPU")
    ap.add_argument("--amp", action="store_true", help="bfloat16 autocast (CUDA)")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--save-minutes", type=float, default=10.0)
    ap.add_argument("--object-weight", type=float, default=1.0,
                    help="BerHu weight of the pixels of things in front of the room's layout (needs "
                         "STEM_layout.exr; default 1: no weighting)")
    ap.add_argument("--missing-caps", type=float, default=0.0,
                    help="share of the samples whose image is black near a pole or both "
                         "(training.py, MISSING_CAPS; default 0)")
    ap.add_argument("--min-features", type=int, default=300, help="DPC: SIFT keypoints wanted per image")
    ap.add_argument("--max-memory-gb", type=float, default=4.0,
                    help="hold the data in memory up to this many GiB (0.92 MB per 256x512 sample, "
                         "1.05 MB with --object-weight), "
                         "else read from disk at each use")
    ap.add_argument("--check-lidar", metavar="PANO_GPU", default=None,
                    help="check the LiDAR simulation against this pano-gpu binary's `simulate`; no training")
    args = ap.parse_args(argv)
    if args.check_lidar:
        check_lidar(args.check_lidar)
        return
    if not args.data:
        ap.error("--data: give the synth folder(s) to train on (or --check-lidar)")
    if args.init and args.resume:
        ap.error("--init starts new training from weights; --resume continues a checkpoint: one of them")
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: at least 1")
    if not 0 <= args.missing_caps <= 1:
        ap.error(f"--missing-caps is a share of the samples, 0 to 1, not {args.missing_caps}")

    torch.set_num_threads(max(1, args.threads))
    cv2.setNumThreads(1)
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                          "cpu" if args.device == "auto" else args.device)
    device_shims(reference, device)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True

    name, cfg, resumed, sidecar = resolve_config(args)
    h, w = cfg["height"], cfg["width"]
    with_sparse = name == "dpc"
    out = args.out or args.resume or f"{name}_synth.pth"
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    data_label = " ".join(args.data)

    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    model = build_model(name, cfg)
    n_params = sum(p.numel() for p in model.parameters())
    sizes = (f"{cfg['backbone']}, hidden {cfg['hidden']}" if name == "slicenet"
             else f"base {cfg['base']}, ff {cfg['ff']}")

    if not args.object_weight > 0:
        raise SystemExit(f"--object-weight {args.object_weight}: must be positive")
    weighted = args.object_weight != 1.0
    samples = find_samples(args.data, weighted)
    log(f"{name} {h}x{w} ({sizes}): {n_params / 1e6:.2f} M parameters ({2 * n_params / 1e6:.1f} MB in f16); "
        f"{len(samples)} samples in {data_label}")
    data = Dataset(samples, h, w, with_sparse, args.min_features, args.max_memory_gb, args.threads)
    msg = (f"loaded in {data.load_seconds:.1f} s ("
           f"{'in memory, %.2f GiB' % (len(data) * data.bytes_per_sample / 2 ** 30) if data.in_memory else 'from disk'}); "
           f"depth median {data.median_depth:.2f} m, std {data.std_depth:.2f} m")
    if weighted:
        msg += f"; objects weighted {args.object_weight}"
    if args.missing_caps > 0:
        msg += f"; {args.missing_caps:.0%} of the images black near a pole or both"
    if with_sparse:
        mean_kp, thresholds = data.kp_stats
        msg += f"; SIFT keypoints on valid depth: {mean_kp:.0f} per image (contrast thresholds used: {thresholds})"
    log(msg)

    if resumed:
        model.load_state_dict(resumed["state_dict"])
    elif args.init:
        load_init(model, args.init)
    else:
        init_output_scale(name, model, data.median_depth, data.std_depth)
        if name == "slicenet" and cfg["backbone"].startswith("efficientnet_lite"):
            cfg["pretrained"] = load_imagenet_encoder(model.feature_extractor.encoder, cfg["backbone"])
    model.to(device).train()
    opt = make_optimizer(model, args.lr)
    step, elapsed_before = restore(opt, rng, resumed, sidecar, args.resume)
    log(f"device {device}, {torch.get_num_threads()} threads, {args.workers} data workers, batch {args.batch}, "
        f"lr {args.lr}, budget {args.minutes} min" + (f", at most {args.max_steps} steps" if args.max_steps else "")
        + f"; writing {out}")

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    batches = Batches(data, args.batch, rng, with_sparse, args.missing_caps, pin=device.type == "cuda",
                      workers=args.workers)
    budget = args.minutes * 60
    t_start = time.time()
    last_save = t_start
    # Running sums stay on the device (no per-step synchronisation): loss, berhu, ssim, mae.
    sums = torch.zeros(4, dtype=torch.float64, device=device)
    kind_sum = torch.zeros(len(KINDS), dtype=torch.float64, device=device)
    kind_n = torch.zeros(len(KINDS), dtype=torch.float64, device=device)
    n_acc, wait_s, t_interval = 0, 0.0, time.perf_counter()
    elapsed = elapsed_before
    first_step = step
    last_saved_step = step if resumed else None
    non_blocking = device.type == "cuda"

    def finite_or_stop():
        if not torch.isfinite(sums).all():
            where = f"the last checkpoint written is at step {last_saved_step}" if last_saved_step is not None \
                else "no checkpoint was written"
            raise SystemExit(f"step {step}: the loss became non-finite; stopping without saving ({where})")

    try:
        while elapsed < budget and not (args.max_steps and step >= args.max_steps) and stop["signal"] is None:
            t0 = time.perf_counter()
            rgb8, gt, sparse, kinds, objects = batches.next()
            wait_s += time.perf_counter() - t0
            # uint8 NHWC -> float NCHW in [0, 1], contiguous (channels-last activations measured no faster on CPU).
            rgb = rgb8.to(device, non_blocking=non_blocking).permute(0, 3, 1, 2).float().div_(255).contiguous()
            gt = gt.to(device, non_blocking=non_blocking)
            lr = lr_at(step, elapsed, args.lr, args.minutes, args.max_steps, args.warmup_steps)
            for g in opt.param_groups:
                g["lr"] = lr
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.amp):
                if with_sparse:
                    pred = model(rgb, sparse.to(device, non_blocking=non_blocking))
                else:
                    pred = model(rgb).unsqueeze(1)  # SliceNet gives (B, H, W)
            pred = pred.float()
            if with_sparse and step == first_step:
                check_vertical(pred)
            mask = gt > 0
            weight = None
            if weighted:
                weight = 1 + (args.object_weight - 1) * objects.to(device, non_blocking=non_blocking).float()
            l_berhu = berhu(pred, gt, mask, weight)
            l_ssim = ssim_term(pred, gt, mask)
            loss = l_berhu + SSIM_WEIGHT * l_ssim
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), CLIP_NORM)
            opt.step()
            with torch.no_grad():
                err = (pred - gt).abs() * mask
                n_valid = mask.sum(dim=(1, 2, 3)).clamp_min(1)
                per = err.sum(dim=(1, 2, 3)) / n_valid
                mae = err.sum() / n_valid.sum()
                sums += torch.stack([loss.detach(), l_berhu.detach(), l_ssim.detach(), mae]).double()
                kinds = kinds.to(device, non_blocking=non_blocking)
                kind_sum.index_add_(0, kinds, per.double())
                kind_n.index_add_(0, kinds, torch.ones_like(per, dtype=torch.float64))
            step += 1
            n_acc += 1
            elapsed = elapsed_before + time.time() - t_start
            if step % args.log_every == 0 or step == first_step + 1:
                finite_or_stop()
                now = time.perf_counter()
                s = (sums / n_acc).tolist()
                ks, kn = kind_sum.tolist(), kind_n.tolist()
                per_kind = (" [" + " ".join(f"{KINDS[i]} {ks[i] / kn[i]:.3f}" for i in range(len(KINDS)) if kn[i])
                            + "]") if with_sparse else ""
                log(f"step {step:6d}  {elapsed / 60:7.2f} min  lr {lr:.2e}  loss {s[0]:.4f} "
                    f"(berhu {s[1]:.4f}, ssim {s[2]:.4f})  MAE {s[3]:.3f} m{per_kind}  "
                    f"{(now - t_interval) / n_acc:.3f} s/step (of which {wait_s / n_acc:.3f} s waiting for data)")
                sums.zero_(), kind_sum.zero_(), kind_n.zero_()
                n_acc, wait_s, t_interval = 0, 0.0, time.perf_counter()
            if time.time() - last_save >= args.save_minutes * 60:
                finite_or_stop()
                save(out, name, model, cfg, step, elapsed, opt, rng, data_label)
                last_save, last_saved_step = time.time(), step
                log(f"saved {out} at step {step}")
    finally:
        batches.close()
    finite_or_stop()
    why = (f"signal {stop['signal']}" if stop["signal"] is not None else
           "max steps" if args.max_steps and step >= args.max_steps else "time budget")
    save(out, name, model, cfg, step, elapsed, opt, rng, data_label)
    log(f"stopped ({why}) at step {step} after {elapsed / 60:.2f} min; saved {out} and {out}.resume")
    return 0


if __name__ == "__main__":
    sys.exit(main())
