"""What the training recipes (train_depth.py, train_layout.py) share: logging, the
reference's device shims, checkpoint writing, the optimiser and the schedule."""

import math
import os

import torch

WEIGHT_DECAY = 0.01
MIN_LR_FRACTION = 0.01


def log(msg):
    print(msg, flush=True)


def device_shims(reference, device):
    """The reference builds two constant tensors on the CPU inside forward() (ImageNet
    mean/std, the position encoding of DPC and Deep3DLayout); on another device they
    are made there instead. Same values; the reference is left as it is on the CPU."""
    if device.type == "cpu":
        return
    mean = torch.tensor(reference.IMAGENET_MEAN, device=device).view(1, 3, 1, 1)
    std = torch.tensor(reference.IMAGENET_STD, device=device).view(1, 3, 1, 1)
    reference.Normalize.forward = lambda self, rgb: (rgb - mean.to(rgb.dtype)) / std.to(rgb.dtype)
    encode, cache = reference.sinusoidal_encoding, {}

    def on_device(length, d):
        if (length, d) not in cache:
            cache[(length, d)] = encode(length, d).to(device)
        return cache[(length, d)]

    reference.sinusoidal_encoding = on_device


def atomic_save(obj, path):
    """torch.save under a temporary name, then renamed: a crash never leaves half a file."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def make_optimizer(model, lr):
    """AdamW, weight decay on weights of 2+ dimensions only (not biases or norms)."""
    params = list(model.parameters())
    groups = [{"params": [p for p in params if p.ndim >= 2], "weight_decay": WEIGHT_DECAY},
              {"params": [p for p in params if p.ndim < 2], "weight_decay": 0.0}]
    try:  # one fused kernel for all parameters (CPU and CUDA, PyTorch >= 2.4)
        return torch.optim.AdamW(groups, lr=lr, betas=(0.9, 0.999), fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.AdamW(groups, lr=lr, betas=(0.9, 0.999))


def lr_at(step, elapsed, lr, minutes, max_steps, warmup_steps):
    """Linear warm-up, then cosine decay to MIN_LR_FRACTION of `lr`; the progress is
    max(elapsed / budget, step / max_steps) (max_steps 0: the time budget alone)."""
    progress = elapsed / (minutes * 60)
    if max_steps:
        progress = max(progress, step / max_steps)
    warm = min(1.0, (step + 1) / max(1, warmup_steps))
    cos = MIN_LR_FRACTION + (1 - MIN_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
    return lr * warm * cos


def restore(opt, rng, resumed, sidecar, path):
    """Puts back the optimizer, progress and random states that OUT.resume (`sidecar`)
    holds; returns (step, seconds trained): (0, 0) for a new run or weights alone."""
    if sidecar:
        opt.load_state_dict(sidecar["optimizer"])
        rng.bit_generator.state = sidecar["numpy_rng"]
        torch.set_rng_state(sidecar["torch_rng"])
        log(f"resumed {path} at step {sidecar['step']}, {sidecar['elapsed_s'] / 60:.2f} min trained")
        return sidecar["step"], sidecar["elapsed_s"]
    if resumed:
        log(f"loaded weights from {path} (no {path}.resume: new optimizer and schedule)")
    return 0, 0.0
