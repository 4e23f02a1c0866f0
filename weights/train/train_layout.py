#!/usr/bin/env python3
"""Trains Deep3DLayout (docs/networks/deep3dlayout.md) from scratch on `pano-gpu synth`
folders.

The network is the PyTorch reference's `Deep3DLayout` with its `ResNetEncoder`
(tests/reference/generate.py), imported, not copied; its state-dict keys are the
contract with `pano-gpu convert` and are saved unchanged. Runs on the CPU (default) or
CUDA (`--device cuda`).

Model. Deep3DLayout(ResNetEncoder(BasicBlock, [2, 2, 2, 2], base=--base),
    hidden=--hidden, heads=4, ff=--ff, level=--level): ResNet-18's topology (no
    pretrained weights: nothing is downloaded), gravity-aligned features, two refinement
    stages on the level-3 icosphere (642 vertices, then 2562). Defaults base 32, hidden
    128, ff 512: 6.88 M parameters (13.8 MB in f16; the published base 64, ff 2048 is
    29.86 M). Input 256x512 (--size HxW: W = 2H, H a multiple of 32). The engine fixes
    the attention at 4 heads, so there is no option for it. Initialisation: PyTorch's
    defaults, except the graph convolutions (He-uniform / 7, zero bias: their features
    stay of order 1 through the 12 layers, where the defaults grow them ~4000x) and the
    vertex offsets (zero, as in the authors' model: the untrained network returns the
    sphere). --backbone efficientnet_lite0 (1, 2) takes EfficientNet-Lite instead
    (docs/networks/efficientnet.md), its encoder from its ImageNet weights (training.py,
    imagenet_checkpoint; recorded as the checkpoint's `pretrained`).

Data. Each folder holds, per sample `STEM`: `STEM.png` (8-bit sRGB panorama, 2:1,
resized to --size if it differs) and `STEM_layout.obj` (the room's closed bounding
surface in metres, network axes: camera at the origin, Z up, image centre along -Y,
image right along +X; polygons are split into fans). `STEM_depth.exr` and `STEM.json`
are not used. The meshes are read once; the images from disk at each use (a PNG decodes
in a few ms, against about a second of network per sample). Per mesh, its crease edges
are found once: edges whose two faces' normals differ by more than 30 degrees (an edge
of only one face counts too).

Augmentation (valid for panoramas; image and mesh together): a circular shift of the
image by s columns, uniform in [0, W), which turns the room about Z by +2 pi s / W
(x' = x cos a - y sin a, y' = x sin a + y cos a: under the network's projection
u = atan2(x, -y) / pi the content moves right, as the image does), after a horizontal
flip with probability 0.5 (image columns reversed, mesh x -> -x, face winding reversed
so the faces stay outward). `--self-check` verifies both (and the stages below).
Photometric, on 80% of the samples (the image only): the depth recipe's gamma, gain,
contrast, white balance, saturation, blur and JPEG (training.py, PHOTOMETRIC). Missing
caps, on --missing-caps of the samples (default none): the image black near the zenith,
the nadir or both, as a rig that did not see them leaves it (Stanford2D3D's panoramas;
training.py, MISSING_CAPS); the mesh stays whole. --no-augment turns all of it off.

Initialisation: --init WEIGHTS.safetensors (a `pano-gpu convert` file, such as the
shipped default) starts from those weights with a new optimizer and schedule, as the
depth recipe's does. Otherwise PyTorch's defaults, except the mesh layers (Model).

Forward. As Deep3DLayout.forward, but through the module's own parts so that both
stages' meshes are kept: normalize, feature_extractor and slicing_module on the whole
batch (BatchNorm on the statistics of --batch images), then per sample (the
reference's stages take one item) p2m.stages[0] on the icosphere, subdivide vertices
and features, and p2m.stages[1]. Losses are averaged over the batch: one optimizer step
per --batch samples. The transformers' dropout in training is --dropout, default 0
where the reference defines 0.1 (nn's default): a run sees each room about once, so it
does not overfit, and without dropout the attention takes PyTorch's fused kernel, which
halves a step on the CPU. Inference (eval mode) has no dropout either way.

Losses, per stage, against the ground-truth mesh, resampled every step (pure torch):
--samples points area-weighted on its faces, with their face normals, and
--sharp-samples points length-weighted on its crease edges. Nearest neighbours are found
without gradient, then the distances to them are differentiated.
    chamfer  mean over predicted vertices of the squared distance to the nearest
             sample, plus the mean over samples of the squared distance to the
             nearest vertex (m^2).
    normal   (Pixel2Mesh) for every predicted edge (i, j) and each of its ends i:
             (unit(v_j - v_i) . n_q)^2, n_q the normal of the sample nearest v_i;
             mean over both ends of all edges.
    sharp    mean over crease samples of the squared distance to the nearest
             predicted vertex (m^2).
    edge     mean squared edge length of the predicted mesh (m^2).
    smooth   feature-preserving smoothness: uniform Laplacian |v_i - mean of its
             neighbours|^2, weighted per vertex by 1 - s_q, s_q = 1 where the sample
             nearest v_i lies within 0.1 m of a crease edge, else 0 (m^2).
    stage loss = --w-chamfer * chamfer + --w-normal * normal + --w-sharp * sharp
                 + --w-edge * edge + --w-smooth * smooth  (defaults 1, 0.1, 1, 0.1, 1)
    loss = --stage0-weight (0.5) * stage-0 loss + stage-1 loss
Logged every --log-every steps: the loss, each stage-1 term, and the chamfer distance
in metres of both stages, CD = sqrt((mean squared vertex-to-sample distance + mean
squared sample-to-vertex distance) / 2). It has a floor from the sampling itself (the
vertices and samples are some 0.1-0.3 m apart on a room's surface): compare CDs
measured alike, not with other metrics (`pano-gpu eval layout` gives those).
With --val DIR: every --val-every steps and at the end, the CD of both stages on the
first --val-count scenes of DIR in eval mode (BatchNorm running statistics, no
dropout, no augmentation, the same samples every time).

Optimisation: AdamW (betas 0.9 / 0.999, weight decay 0.01 on weights of 2+ dims, none
on biases and norms), gradient norm clipped at --clip (1.0), linear warm-up over
--warmup-steps, then cosine decay to 1% of --lr; the schedule's progress is
max(elapsed / --minutes, step / --steps). Training stops at the wall-clock budget
(--minutes, all runs together, validation included, reading the meshes not), at
--steps, or on SIGINT / SIGTERM, and saves. A non-finite loss stops the run without
saving (the last checkpoint written stays).

Output: every --save-minutes and at the end, OUT (the authors' form, which `pano-gpu
convert` reads):
    {'kwargs': {'backbone': 'resnet18-topology-base32' (the name pano-gpu gives the
                encoder's weights; 'resnet18' at base 64), 'input_size': [H, W],
                'icosphere_level', 'hidden', 'ff', 'heads', 'base', 'steps', 'minutes',
                'recipe', 'data'},
     'state_dict': model.state_dict() (CPU tensors, keys unchanged)}
and OUT.resume (optimizer, step, elapsed time, random states), each written to a
temporary name and renamed. --resume OUT continues the step count, the elapsed time
and the schedule (pass a larger --minutes to train longer); the model and its sizes
come from the checkpoint; without OUT.resume it loads the weights only and starts a new
schedule.

Example: python3 weights/train/train_layout.py --data data/train --val data/test \\
             --minutes 50 --batch 4 --out layout_synth.pth
"""

import argparse
import glob
import math
import os
import signal
import sys
import tempfile
import time

import numpy as np
import torch
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(REPO, "tests", "reference"))
from training import (MISSING_CAPS, PHOTOMETRIC, atomic_save, device_shims, load_imagenet_encoder,  # noqa: E402
                      load_init, log, lr_at, make_optimizer, missing_caps, photometric, restore)
import generate as reference  # noqa: E402  (the Deep3DLayout definition)

RECIPE = "weights/train/train_layout.py"
DEFAULTS = {"height": 256, "width": 512, "backbone": "resnet18", "base": 32, "hidden": 128, "ff": 512, "level": 3}
HEADS = 4  # pano-gpu's Deep3DLayout has 4 attention heads (src/models/deep3dlayout.rs)
F16_BUDGET_BYTES = 30e6

# --- the recipe's constants (the docstring states them) ------------------------------
CREASE_DEG = 30.0
NEAR_CREASE_M = 0.1
TERMS = ("chamfer", "normal", "sharp", "edge", "smooth")


def parse_size(text):
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--size {text}: expected HxW, e.g. 256x512")
    if w != 2 * h or h % 32:
        raise SystemExit(f"--size {text}: needs W = 2H with H a multiple of 32 (the encoder's stride)")
    return h, w


# --- data ------------------------------------------------------------------------------


def read_obj(path):
    """Vertices (n, 3) float32 and triangles (m, 3) int64 of an OBJ's `v` and `f` lines
    (1-based or negative indices, `i/t/n` tokens; polygons split into fans)."""
    verts, faces = [], []
    with open(path) as f:
        for number, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            try:
                if parts[0] == "v":
                    verts.append([float(t) for t in parts[1:4]])
                elif parts[0] == "f":
                    idx = [int(t.split("/")[0]) for t in parts[1:]]
                    idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                    faces += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
            except ValueError:
                raise SystemExit(f"{path}:{number}: cannot read {line.strip()!r}")
    verts, faces = np.asarray(verts, np.float32).reshape(-1, 3), np.asarray(faces, np.int64).reshape(-1, 3)
    if not len(faces):
        raise SystemExit(f"{path}: no faces")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise SystemExit(f"{path}: a face refers to a vertex it does not have ({len(verts)} vertices)")
    return verts, faces


def face_normals(verts, faces):
    """Unit normals (m, 3) and areas (m,) of triangles; numpy or torch alike."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if isinstance(verts, torch.Tensor):
        cross = torch.cross(b - a, c - a, dim=1)
        area = cross.norm(dim=1)
        return cross / area.clamp_min(1e-12)[:, None], area / 2
    cross = np.cross(b - a, c - a)
    area = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(area, 1e-12)[:, None], area / 2


def crease_edges(verts, faces):
    """Vertex pairs (k, 2) of the edges whose faces' normals differ by more than
    CREASE_DEG, or that have a single face. Degenerate faces take no part."""
    normals, area = face_normals(verts, faces)
    by_edge = {}
    for f, tri in enumerate(faces.tolist()):
        if area[f] <= 1e-10:
            continue
        for k in range(3):
            a, b = tri[k], tri[(k + 1) % 3]
            by_edge.setdefault((min(a, b), max(a, b)), []).append(f)
    cos_max = math.cos(math.radians(CREASE_DEG))
    creases = [e for e, fs in by_edge.items()
               if len(fs) == 1 or min(float(normals[i] @ normals[j]) for i in fs for j in fs) < cos_max]
    return np.asarray(sorted(creases), np.int64).reshape(-1, 2)


class Scene:
    def __init__(self, png, obj):
        self.png = png
        self.verts, self.faces = read_obj(obj)
        self.creases = crease_edges(self.verts, self.faces)


def find_scenes(dirs, what, limit=None):
    """The scenes of `dirs` (STEM.png with STEM_layout.obj), in name order; the first `limit`."""
    pairs = []
    for d in dirs:
        if not os.path.isdir(d):
            raise SystemExit(f"{what} {d}: not a folder")
        found = [(obj[: -len("_layout.obj")] + ".png", obj) for obj in sorted(glob.glob(os.path.join(d, "*_layout.obj")))]
        found = [p for p in found if os.path.isfile(p[0])]
        if not found:
            raise SystemExit(f"{what} {d}: no STEM.png with STEM_layout.obj in it (made by `pano-gpu synth`?)")
        pairs += found
    return [Scene(png, obj) for png, obj in pairs[:limit]]


def load_rgb(path, h, w):
    try:
        img = Image.open(path).convert("RGB")
    except OSError as e:
        raise SystemExit(f"{path}: cannot read ({e})")
    if img.width != 2 * img.height:
        raise SystemExit(f"{path}: {img.width}x{img.height} is not 2:1")
    if (img.height, img.width) != (h, w):
        img = img.resize((w, h), Image.BOX if img.height > h else Image.BILINEAR)
    return np.asarray(img)


def augment(rgb, verts, faces, shift, flip):
    """Flip (if `flip`), then turn by `shift` columns: rgb (H, W, 3) and the mesh
    together. Column j of the result is column cols[j] of the input."""
    w = rgb.shape[1]
    cols = (np.arange(w) - shift) % w
    verts = verts.copy()
    if flip:
        cols = w - 1 - cols
        verts[:, 0] = -verts[:, 0]
        faces = faces[:, ::-1]
    a = 2 * math.pi * shift / w
    x, y = verts[:, 0].copy(), verts[:, 1].copy()
    verts[:, 0] = x * math.cos(a) - y * math.sin(a)
    verts[:, 1] = x * math.sin(a) + y * math.cos(a)
    return rgb[:, cols], verts, np.ascontiguousarray(faces)


# --- ground-truth samples and losses -----------------------------------------------------


def segment_distance(points, a, b):
    """Distance (n,) from each point to the nearest of the segments a[k]-b[k]."""
    ab = b - a
    t = (((points[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-12)).clamp(0, 1)
    return (points[:, None] - (a[None] + t[..., None] * ab[None])).norm(dim=-1).amin(dim=1)


def sample_truth(verts, faces, creases, n, n_sharp, gen):
    """`n` area-weighted surface samples with their face normals and crease flags, and
    `n_sharp` length-weighted crease samples (none if the mesh has no crease)."""
    verts, faces = torch.from_numpy(verts), torch.from_numpy(faces)
    normals, area = face_normals(verts, faces)
    f = torch.multinomial(area, n, replacement=True, generator=gen)
    r1, r2 = torch.rand(n, generator=gen).sqrt(), torch.rand(n, generator=gen)
    tri = verts[faces[f]]
    points = ((1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1]
              + (r1 * r2)[:, None] * tri[:, 2])
    if len(creases):
        a, b = verts[creases[:, 0]], verts[creases[:, 1]]
        e = torch.multinomial((b - a).norm(dim=1).clamp_min(1e-9), n_sharp, replacement=True, generator=gen)
        t = torch.rand(n_sharp, 1, generator=gen)
        sharp = a[e] + t * (b[e] - a[e])
        near = (segment_distance(points, a, b) < NEAR_CREASE_M).float()
    else:
        sharp, near = torch.zeros(0, 3), torch.zeros(n)
    return {"points": points, "normals": normals[f], "near": near, "sharp": sharp}


class Topology:
    """The predicted meshes' fixed connectivity: edges (e, 2) and vertex degrees."""

    def __init__(self, faces, n_verts):
        self.edges, _ = reference.mesh_edges(faces, n_verts)
        self.degree = torch.zeros(n_verts).index_add_(0, self.edges.flatten(), torch.ones(self.edges.numel()))

    def to(self, device):
        self.edges, self.degree = self.edges.to(device), self.degree.to(device)
        return self


def mesh_losses(v, topo, gt):
    """The five terms (5,) of one predicted mesh `v` (n, 3) and its CD in metres."""
    p, i, j = gt["points"], topo.edges[:, 0], topo.edges[:, 1]
    with torch.no_grad():
        d2 = torch.cdist(v, p)
        to_gt_idx, to_pred_idx = d2.argmin(dim=1), d2.argmin(dim=0)
    to_gt = (v - p[to_gt_idx]).pow(2).sum(1).mean()
    to_pred = (p - v[to_pred_idx]).pow(2).sum(1).mean()
    e = v[j] - v[i]
    length2 = e.pow(2).sum(1)
    u = e / (length2 + 1e-12).sqrt()[:, None]
    n = gt["normals"][to_gt_idx]
    normal = 0.5 * ((u * n[i]).sum(1).pow(2).mean() + (u * n[j]).sum(1).pow(2).mean())
    if len(gt["sharp"]):
        with torch.no_grad():
            nearest = torch.cdist(gt["sharp"], v).argmin(dim=1)
        sharp = (gt["sharp"] - v[nearest]).pow(2).sum(1).mean()
    else:
        sharp = v.new_zeros(())
    neighbours = torch.zeros_like(v).index_add(0, i, v[j]).index_add(0, j, v[i])
    lap = (v - neighbours / topo.degree[:, None]).pow(2).sum(1)
    smooth = ((1 - gt["near"][to_gt_idx]) * lap).mean()
    terms = torch.stack([to_gt + to_pred, normal, sharp, length2.mean(), smooth])
    return terms, ((to_gt + to_pred) / 2).detach().sqrt()


# --- model ---------------------------------------------------------------------------------


def lite(cfg):
    return cfg.get("backbone", "resnet18").startswith("efficientnet_lite")


def backbone_name(cfg):
    """As pano-gpu names the encoder it finds in the weights (resnet.rs and
    efficientnet.rs `name`)."""
    if lite(cfg):
        return cfg["backbone"]
    return "resnet18" if cfg["base"] == 64 else f"resnet18-topology-base{cfg['base']}"


def build_model(cfg):
    from torchvision.models.resnet import BasicBlock

    if lite(cfg):
        encoder = reference.encoder(cfg["backbone"])
    else:
        encoder = reference.ResNetEncoder(BasicBlock, [2, 2, 2, 2], base=cfg["base"])
    return reference.Deep3DLayout(encoder, hidden=cfg["hidden"], heads=HEADS, ff=cfg["ff"], level=cfg["level"])


def init_mesh_layers(model):
    """Graph convolutions: He-uniform / 7, zero bias (y sums w0 of a vertex and w1 of its
    ~6 neighbours, whose features are alike: with nn.Linear's default the features grow
    ~4000x over the 12 layers, and the first Adam steps throw the vertices metres away);
    vertex offsets zero, so the untrained network returns the sphere."""
    with torch.no_grad():
        for stage in model.p2m.stages:
            for gconv in stage.gconvs:
                for lin in (gconv.w0, gconv.w1):
                    torch.nn.init.kaiming_uniform_(lin.weight, nonlinearity="relu")
                    lin.weight.div_(7)
                    lin.bias.zero_()
            stage.vert_offset.weight.zero_()
            stage.vert_offset.bias.zero_()


def set_dropout(model, p):
    """The transformer layers' dropout in training (the reference's is nn's default, 0.1)."""
    for layer in model.modules():
        if isinstance(layer, torch.nn.TransformerEncoderLayer):
            layer.dropout.p = layer.dropout1.p = layer.dropout2.p = p
            layer.self_attn.dropout = p


class Sphere:
    """The level-L icosphere, and the connectivity of both stages' meshes."""

    def __init__(self, level, device):
        verts, faces = reference.ico_sphere(level)
        fine_verts, fine_faces, _ = reference.subdivide(verts, faces)
        self.topo = (Topology(faces, len(verts)).to(device), Topology(fine_faces, len(fine_verts)).to(device))
        self.verts, self.faces = verts.to(device), faces.to(device)


def run_stages(model, rgb, sphere):
    """Deep3DLayout.forward, keeping both stages: [(stage-0 verts, stage-1 verts)] per item."""
    maps = model.slicing_module(model.feature_extractor(model.normalize(rgb[:, :3])))
    out = []
    for b in range(rgb.shape[0]):
        m = [x[b:b + 1] for x in maps]
        v0, feats = model.p2m.stages[0](sphere.verts.to(rgb.dtype), sphere.faces, m, None)
        v1, faces1, feats1 = reference.subdivide(v0, sphere.faces, feats)
        v1, _ = model.p2m.stages[1](v1, faces1, m, feats1)
        out.append((v0, v1))
    return out


def to_input(images, device):
    """uint8 (H, W, 3) images -> float (B, 3, H, W) in [0, 1]."""
    x = torch.from_numpy(np.stack(images)).to(device)
    return x.permute(0, 3, 1, 2).float().div_(255).contiguous()


# --- checkpoints and schedule --------------------------------------------------------------


def checkpoint_kwargs(cfg, step, elapsed, data):
    extra = {"pretrained": cfg["pretrained"]} if "pretrained" in cfg else {}
    return {**extra, "backbone": backbone_name(cfg), "input_size": [int(cfg["height"]), int(cfg["width"])],
            "icosphere_level": int(cfg["level"]), "hidden": int(cfg["hidden"]), "ff": int(cfg["ff"]),
            "heads": HEADS, "base": int(cfg["base"]), "steps": int(step),
            "minutes": round(float(elapsed) / 60, 2), "recipe": RECIPE, "data": data}


def save(out, model, cfg, step, elapsed, opt, rng, data):
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    atomic_save({"kwargs": checkpoint_kwargs(cfg, step, elapsed, data), "state_dict": state}, out)
    atomic_save({"step": int(step), "elapsed_s": float(elapsed), "optimizer": opt.state_dict(), "config": cfg,
                 "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, out + ".resume")


def resolve_config(args):
    """The sizes: from --resume's checkpoint, else the options (else the defaults)."""
    resumed = sidecar = None
    cfg = dict(DEFAULTS)
    if args.resume:
        resumed = torch.load(args.resume, map_location="cpu", weights_only=True)
        k = resumed.get("kwargs", {})
        if "icosphere_level" not in k or "p2m.stages.0.vert_offset.weight" not in resumed.get("state_dict", {}):
            raise SystemExit(f"--resume {args.resume}: not a Deep3DLayout checkpoint of this script")
        cfg.update({"height": k["input_size"][0], "width": k["input_size"][1], "base": k["base"],
                    "hidden": k["hidden"], "ff": k["ff"], "level": k["icosphere_level"]})
        if k["backbone"].startswith("efficientnet_lite"):
            cfg["backbone"] = k["backbone"]
        if "pretrained" in k:
            cfg["pretrained"] = k["pretrained"]
        if os.path.isfile(args.resume + ".resume"):
            sidecar = torch.load(args.resume + ".resume", map_location="cpu", weights_only=False)
    options = {"backbone": args.backbone, "base": args.base, "hidden": args.hidden, "ff": args.ff,
               "level": args.level}
    if args.size:
        options["height"], options["width"] = parse_size(args.size)
    for key, value in options.items():
        if value is None:
            continue
        if resumed and value != cfg[key]:
            raise SystemExit(f"--{'size' if key in ('height', 'width') else key}: {args.resume} has "
                             f"{key} {cfg[key]}, not {value}")
        cfg[key] = value
    if lite(cfg) and args.base is not None:
        raise SystemExit(f"--base is the ResNet's width; {cfg['backbone']} has its own")
    if not lite(cfg) and (15 * cfg["base"]) % HEADS:
        raise SystemExit(f"--base {cfg['base']}: the {15 * cfg['base']} vertex features must split into {HEADS} heads")
    return cfg, resumed, sidecar


# --- validation and self-check ---------------------------------------------------------------


@torch.no_grad()
def validate(model, scenes, sphere, cfg, args, device):
    """Mean CD (m) of stage 0 and stage 1 over `scenes`, eval mode, fixed samples."""
    model.eval()
    cds = torch.zeros(2, dtype=torch.float64)
    for k, s in enumerate(scenes):
        gt = sample_truth(s.verts, s.faces, s.creases, args.samples, args.sharp_samples,
                          torch.Generator().manual_seed(k))
        gt = {key: t.to(device) for key, t in gt.items()}
        rgb = to_input([load_rgb(s.png, cfg["height"], cfg["width"])], device)
        (v0, v1), = run_stages(model, rgb, sphere)
        cds += torch.stack([mesh_losses(v, t, gt)[1].cpu().double() for v, t in zip((v0, v1), sphere.topo)])
    model.train()
    return (cds / len(scenes)).tolist()


def signed_volume(verts, faces):
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float((a * np.cross(b, c)).sum() / 6)


def self_check():
    """Asserts that the augmentation keeps image and mesh together under the network's
    own projection (reference.vertex_pool), that the losses' geometry is right on a box,
    and that run_stages gives Deep3DLayout.forward's mesh. Needs no data."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    h, w = 256, 512
    # A smooth periodic image: every content has its place, and bilinear sampling is exact
    # enough that the align_corners=True grid (1/W column off a true turn) does not matter.
    lat, lon = np.meshgrid((np.arange(h) + 0.5) / h * math.pi, (np.arange(w) + 0.5) / w * 2 * math.pi, indexing="ij")
    img = np.stack([np.cos(lon) * np.sin(lat), np.sin(2 * lon + 1) * np.cos(lat), np.sin(lon - 0.5) * np.sin(2 * lat)],
                   axis=-1).astype(np.float32)
    # Points of a room-sized cloud, away from the poles and from the seam behind the camera.
    az = rng.uniform(-0.8 * math.pi, 0.8 * math.pi, 500)
    el = rng.uniform(-1.0, 1.0, 500)
    r = rng.uniform(1.0, 4.0, 500)
    pts = np.stack([r * np.sin(az) * np.cos(el), -r * np.cos(az) * np.cos(el), r * np.sin(el)], 1).astype(np.float32)

    def look(image, points):
        maps = [torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None]]
        return reference.vertex_pool(torch.from_numpy(points), maps)

    box = np.array([[x, y, z] for x in (-2.0, 3.0) for y in (-1.5, 2.5) for z in (-1.4, 1.3)], np.float32)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    with tempfile.NamedTemporaryFile("w", suffix=".obj") as f:
        f.writelines([f"v {x} {y} {z}\n" for x, y, z in box] + ["f " + " ".join(str(i + 1) for i in q) + "\n"
                                                               for q in quads])
        f.flush()
        verts, faces = read_obj(f.name)
    assert faces.shape == (12, 3) and signed_volume(verts, faces) > 0, "OBJ fans: 6 outward quads -> 12 triangles"

    worst = 0.0
    for flip in (False, True):
        for shift in (0, 5, w // 4, 77, w - 3):
            # Only the points that stay clear of the seam after the turn are compared.
            _, moved, _ = augment(img, pts, faces, shift, flip)
            keep = np.abs(np.arctan2(moved[:, 0], -moved[:, 1])) < 0.8 * math.pi
            aug_img, aug_pts, _ = augment(img, pts[keep], faces, shift, flip)
            err = (look(img, pts[keep]) - look(aug_img, aug_pts)).abs().max().item()
            assert err < 0.08, f"shift {shift}, flip {flip}: content moved off its vertex by {err:.3f}"
            worst = max(worst, err)
            if shift or flip:  # the opposite turn, or no mirror, must fail
                wrong = aug_pts * np.float32([-1, 1, 1]) if flip else augment(img, pts[keep], faces, w - shift, False)[1]
                bad = (look(img, pts[keep]) - look(aug_img, wrong)).abs().max().item()
                assert bad > 5 * err + 0.1, f"shift {shift}, flip {flip}: the check cannot tell ({bad:.3f})"
            _, bv, bf = augment(img, verts, faces, shift, flip)
            assert signed_volume(bv, bf) > 0, f"shift {shift}, flip {flip}: the faces turned inward"
            assert abs(signed_volume(bv, bf) - signed_volume(verts, faces)) < 1e-3
    log(f"self-check: the augmentation keeps the image and the mesh together (max error {worst:.3f} on a unit "
        "image under reference.vertex_pool; the opposite turn or a missing mirror fails), faces stay outward")

    grey = np.full((h, w, 3), 128, np.uint8)
    lo, hi = MISSING_CAPS["rows"][0] - MISSING_CAPS["ragged"], MISSING_CAPS["rows"][1] + MISSING_CAPS["ragged"]
    for _ in range(20):
        capped = missing_caps(grey, rng) == 0
        assert (capped == capped[:, :, :1]).all(), "caps: all three channels"
        capped = capped[:, :, 0]
        # Per pole, every column black from the pole down to its edge and nowhere else, or none.
        for half in (capped[:h // 2], capped[h // 2:][::-1]):
            rows = half.sum(0)
            assert (rows == 0).all() or (lo * h - 1 <= rows.min() and rows.max() <= hi * h + 1), rows
            assert (half == (np.arange(h // 2)[:, None] < rows[None, :])).all(), "caps: black from the pole down"
        assert capped.any(), "caps: at least one pole"
    log("self-check: missing caps black each column from a pole down to a wavering edge, 3-20% of the height")

    creases = crease_edges(verts, faces)
    assert len(creases) == 12, f"a box has 12 crease edges (its 6 diagonals are not), found {len(creases)}"
    gt = sample_truth(verts, faces, creases, 3000, 500, torch.Generator().manual_seed(1))
    lo, hi = torch.from_numpy(box.min(0)), torch.from_numpy(box.max(0))
    on_face = ((gt["points"] - lo).abs() < 1e-5) | ((gt["points"] - hi).abs() < 1e-5)
    assert on_face.any(1).all(), "surface samples must lie on the box"
    axis = on_face.float().argmax(1)
    assert torch.allclose(gt["normals"].abs()[torch.arange(3000), axis], torch.ones(3000)), "face normals"
    assert (on_face.sum(1) >= 2).float().mean() < 0.01, "few samples on the edges themselves"
    sharp_on = ((gt["sharp"] - lo).abs() < 1e-5) | ((gt["sharp"] - hi).abs() < 1e-5)
    assert (sharp_on.sum(1) >= 2).all(), "crease samples must lie on the box's edges"
    band = 2 * NEAR_CREASE_M * (5 * 4 + 4 * 4 + 4 * 2.7) / (2 * (5 * 4 + 5 * 2.7 + 4 * 2.7))  # ~ crease band area
    assert abs(gt["near"].mean().item() - band) < 0.03, f"near-crease share {gt['near'].mean():.3f} vs {band:.3f}"
    # The box subdivided 4 times (1538 vertices on its surface) against a sphere around it.
    v, f = torch.from_numpy(verts), torch.from_numpy(faces)
    for _ in range(4):
        v, f, _ = reference.subdivide(v, f)
    fit, fit_cd = mesh_losses(v, Topology(f, len(v)), gt)
    d2 = torch.cdist(v, gt["points"]).pow(2)
    assert torch.allclose(fit[0], d2.amin(1).mean() + d2.amin(0).mean()), "chamfer against brute force"
    sv, sf = reference.ico_sphere(4)
    off, off_cd = mesh_losses(2.5 * sv, Topology(sf, len(sv)), gt)
    for k, name in enumerate(TERMS[:3]):
        assert fit[k] < off[k] / 5, f"{name}: the box's own surface {fit[k]:.4f}, a sphere {off[k]:.4f}"
    assert fit_cd < 0.12 < 0.5 < off_cd, f"CD {fit_cd:.3f} m on the box, {off_cd:.3f} m for a sphere"
    log("self-check: OBJ fans, crease edges (12 on a box), surface / crease samples, normals and loss terms")

    # nn.Linear's own initialisation (no zero offsets): the meshes move.
    model = build_model({"base": 8, "hidden": 16, "ff": 64, "level": 2}).eval()
    rgb = torch.rand(2, 3, 128, 256)
    sphere = Sphere(2, torch.device("cpu"))
    with torch.no_grad():
        batch = run_stages(model, rgb, sphere)
        for b in range(2):
            want = model(rgb[b:b + 1])
            (v0, v1), = run_stages(model, rgb[b:b + 1], sphere)
            assert torch.equal(v1, want), "run_stages must give Deep3DLayout.forward's vertices"
            assert v0.shape == (162, 3) and want.shape == (642, 3)
            # In a batch the convolutions may sum in another order: float32 rounding only.
            assert (batch[b][1] - want).abs().max() <= 1e-5 * want.abs().max()
    assert not torch.allclose(batch[0][1], batch[1][1]), "two images, two meshes"
    model = build_model(DEFAULTS)
    init_mesh_layers(model)
    with torch.no_grad():
        rgb = torch.rand(1, 3, DEFAULTS["height"], DEFAULTS["width"])
        maps = model.slicing_module(model.feature_extractor(model.normalize(rgb)))
        (v0, v1), = run_stages(model, rgb, Sphere(DEFAULTS["level"], torch.device("cpu")))
    assert [m.shape[2] for m in maps] == [8, 4, 2, 1] and v0.shape == (642, 3) and v1.shape == (2562, 3)
    n = sum(p.numel() for p in model.parameters())
    log(f"self-check: run_stages matches Deep3DLayout.forward per item (tiny model, level 2); the default model "
        f"({n / 1e6:.2f} M parameters) runs at {DEFAULTS['height']}x{DEFAULTS['width']} (GAF heights 8, 4, 2, 1; "
        "642 then 2562 vertices); all passed")


# --- main --------------------------------------------------------------------------------


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="+", help="synth folder(s) to train on")
    ap.add_argument("--val", nargs="+", default=None, help="synth folder(s) of held-out scenes for the CD log")
    ap.add_argument("--val-count", type=int, default=8, help="validation scenes (the first of --val)")
    ap.add_argument("--val-every", type=int, default=100, help="steps between validations")
    ap.add_argument("--size", default=None, help="HxW (default 256x512, or the resumed checkpoint's)")
    ap.add_argument("--backbone", default=None,
                    help="resnet18 (ResNet-18's topology at --base; the default) or efficientnet_lite0..2 "
                         "(from its ImageNet weights)")
    ap.add_argument("--base", type=int, default=None, help="ResNet encoder width (default 32; published 64)")
    ap.add_argument("--hidden", type=int, default=None, help="graph-convolution width (default 128)")
    ap.add_argument("--ff", type=int, default=None, help="transformer feed-forward width (default 512; published 2048)")
    ap.add_argument("--level", type=int, default=None, help="icosphere level (default 3)")
    ap.add_argument("--batch", type=int, default=4, help="samples per optimizer step")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--warmup-steps", type=int, default=50)
    ap.add_argument("--clip", type=float, default=1.0, help="gradient norm clip")
    ap.add_argument("--minutes", type=float, default=50.0, help="wall-clock training budget, all runs together")
    ap.add_argument("--steps", type=int, default=0, help="also stop after this many steps (0: no limit)")
    ap.add_argument("--samples", type=int, default=4000, help="surface samples per mesh and step")
    ap.add_argument("--sharp-samples", type=int, default=1000, help="crease samples per mesh and step")
    ap.add_argument("--w-chamfer", type=float, default=1.0)
    ap.add_argument("--w-normal", type=float, default=0.1)
    ap.add_argument("--w-sharp", type=float, default=1.0)
    ap.add_argument("--w-edge", type=float, default=0.1)
    ap.add_argument("--w-smooth", type=float, default=1.0)
    ap.add_argument("--stage0-weight", type=float, default=0.5)
    ap.add_argument("--dropout", type=float, default=0.0,
                    help="the transformers' dropout in training (default 0; the reference defines 0.1)")
    ap.add_argument("--missing-caps", type=float, default=0.0,
                    help="share of the samples whose image is black near a pole or both "
                         "(training.py, MISSING_CAPS; default 0)")
    ap.add_argument("--no-augment", action="store_true",
                    help="no flip, turn, photometric change or missing caps (e.g. for an overfitting test)")
    ap.add_argument("--out", default=None, help="checkpoint to write (.pth); default: --resume's, else layout_synth.pth")
    ap.add_argument("--resume", default=None, help="a checkpoint of this script to continue")
    ap.add_argument("--init", default=None,
                    help="start from these weights (.safetensors, e.g. the shipped default; "
                         "same sizes), with a new optimizer and schedule")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--save-minutes", type=float, default=10.0)
    ap.add_argument("--self-check", action="store_true", help="check augmentation, losses and stages; no training")
    args = ap.parse_args(argv)
    if args.init and args.resume:
        ap.error("--init starts new training from weights; --resume continues a checkpoint: one of them")
    if not 0 <= args.missing_caps <= 1:
        ap.error(f"--missing-caps is a share of the samples, 0 to 1, not {args.missing_caps}")

    torch.set_num_threads(max(1, args.threads))
    if args.self_check:
        self_check()
        return 0
    if not args.data:
        raise SystemExit("--data: give the synth folder(s) to train on (or --self-check)")
    device = torch.device(args.device)
    device_shims(reference, device)

    cfg, resumed, sidecar = resolve_config(args)
    h, w = cfg["height"], cfg["width"]
    out = args.out or args.resume or "layout_synth.pth"
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    data_label = " ".join(args.data)

    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    model = build_model(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    log(f"Deep3DLayout {h}x{w} ({backbone_name(cfg)}, hidden {cfg['hidden']}, ff {cfg['ff']}, "
        f"level {cfg['level']}): {n_params / 1e6:.2f} M parameters ({2 * n_params / 1e6:.1f} MB in f16)")
    if 2 * n_params > F16_BUDGET_BYTES:
        log(f"WARNING: over the {F16_BUDGET_BYTES / 1e6:.0f} MB f16 budget; lower --base or --ff")
    t0 = time.time()
    scenes = find_scenes(args.data, "--data")
    val = find_scenes(args.val, "--val", args.val_count) if args.val else []
    n_creases = np.mean([len(s.creases) for s in scenes])
    log(f"{len(scenes)} scenes in {data_label}, {len(val)} for validation; meshes read in {time.time() - t0:.1f} s "
        f"({np.mean([len(s.faces) for s in scenes]):.0f} triangles, {n_creases:.1f} crease edges on average)")

    if resumed:
        model.load_state_dict(resumed["state_dict"])
    elif args.init:
        load_init(model, args.init)
    else:
        init_mesh_layers(model)
        if lite(cfg):
            cfg["pretrained"] = load_imagenet_encoder(model.feature_extractor.encoder, cfg["backbone"])
    set_dropout(model, args.dropout)
    model.to(device).train()
    sphere = Sphere(cfg["level"], device)
    opt = make_optimizer(model, args.lr)
    step, elapsed_before = restore(opt, rng, resumed, sidecar, args.resume)
    log(f"device {device}, {torch.get_num_threads()} threads, batch {args.batch}, lr {args.lr}, "
        f"budget {args.minutes} min" + (f", at most {args.steps} steps" if args.steps else "") + f"; writing {out}")

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    weights = torch.tensor([args.w_chamfer, args.w_normal, args.w_sharp, args.w_edge, args.w_smooth], device=device)
    budget = args.minutes * 60
    t_start = last_save = time.time()
    # Running sums on the device: loss, stage-1 terms (5), stage-0 CD, stage-1 CD.
    sums = torch.zeros(8, dtype=torch.float64, device=device)
    n_acc, t_interval, data_s = 0, time.perf_counter(), 0.0
    elapsed = elapsed_before
    first_step = step
    last_saved_step = step if resumed else None

    def finite_or_stop():
        if not torch.isfinite(sums).all():
            where = f"the last checkpoint written is at step {last_saved_step}" if last_saved_step is not None \
                else "no checkpoint was written"
            raise SystemExit(f"step {step}: the loss became non-finite; stopping without saving ({where})")

    def run_validation():
        cd0, cd1 = validate(model, val, sphere, cfg, args, device)
        log(f"val   {step:6d}  {len(val)} scenes  CD stage 1 {cd1:.3f} m  stage 0 {cd0:.3f} m")

    while elapsed < budget and not (args.steps and step >= args.steps) and stop["signal"] is None:
        t0 = time.perf_counter()
        images, truths = [], []
        for i in rng.integers(len(scenes), size=args.batch):
            s = scenes[int(i)]
            rgb, verts, faces = load_rgb(s.png, h, w), s.verts, s.faces
            if not args.no_augment:
                rgb, verts, faces = augment(rgb, verts, faces, int(rng.integers(w)), bool(rng.random() < 0.5))
                if rng.random() < PHOTOMETRIC["share"]:
                    rgb = photometric(rgb, rng)
                if args.missing_caps > 0 and rng.random() < args.missing_caps:
                    rgb = missing_caps(rgb, rng)
            gt = sample_truth(verts, faces, s.creases, args.samples, args.sharp_samples, None)
            images.append(rgb)
            truths.append({k: t.to(device) for k, t in gt.items()})
        rgb = to_input(images, device)
        data_s += time.perf_counter() - t0
        lr = lr_at(step, elapsed, args.lr, args.minutes, args.steps, args.warmup_steps)
        for g in opt.param_groups:
            g["lr"] = lr
        loss = 0.0
        logged = torch.zeros(7, device=device)
        for (v0, v1), gt in zip(run_stages(model, rgb, sphere), truths):
            terms0, cd0 = mesh_losses(v0, sphere.topo[0], gt)
            terms1, cd1 = mesh_losses(v1, sphere.topo[1], gt)
            loss = loss + (args.stage0_weight * (weights * terms0).sum() + (weights * terms1).sum()) / args.batch
            logged += torch.cat([terms1.detach(), cd0[None], cd1[None]]) / args.batch
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), args.clip)
        opt.step()
        sums += torch.cat([loss.detach()[None], logged]).double()
        step += 1
        n_acc += 1
        elapsed = elapsed_before + time.time() - t_start
        if step % args.log_every == 0 or step == first_step + 1:
            finite_or_stop()
            s = (sums / n_acc).tolist()
            per_step = (time.perf_counter() - t_interval) / n_acc
            log(f"step {step:6d}  {elapsed / 60:6.2f} min  lr {lr:.2e}  loss {s[0]:.4f}  stage 1: "
                + "  ".join(f"{name} {v:.4f}" for name, v in zip(TERMS, s[1:6]))
                + f"  CD {s[7]:.3f} m (stage 0 {s[6]:.3f} m)  {per_step:.2f} s/step "
                f"({per_step / args.batch:.2f} s/sample, data {data_s / n_acc:.2f} s/step)")
            sums.zero_()
            n_acc, t_interval, data_s = 0, time.perf_counter(), 0.0
        if val and step % args.val_every == 0:
            run_validation()
        if time.time() - last_save >= args.save_minutes * 60:
            finite_or_stop()
            save(out, model, cfg, step, elapsed, opt, rng, data_label)
            last_save, last_saved_step = time.time(), step
            log(f"saved {out} at step {step}")
    finite_or_stop()
    if val and step % args.val_every:
        run_validation()
    why = (f"signal {stop['signal']}" if stop["signal"] is not None else
           "--steps" if args.steps and step >= args.steps else "time budget")
    save(out, model, cfg, step, elapsed, opt, rng, data_label)
    log(f"stopped ({why}) at step {step} after {elapsed / 60:.2f} min; saved {out} and {out}.resume")
    return 0


if __name__ == "__main__":
    sys.exit(main())
