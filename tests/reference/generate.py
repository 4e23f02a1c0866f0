#!/usr/bin/env python3
"""PyTorch reference dumps for pano-gpu's layer-by-layer tests.

Every case is a small torch.nn.Module built from PyTorch's own modules and functions
(nn.Conv2d, F.pad, F.interpolate, F.grid_sample, nn.LSTM, nn.MultiheadAttention, ...),
so that the reference does not depend on our reading of them. For each case one
safetensors file holds:

- the module's state dict, keyed as PyTorch names it (the weight prefix is the module
  path, e.g. ``conv.1.weight`` for a circularly padded conv);
- the input(s), keyed ``input`` or ``input.<name>``;
- the output of every named module, keyed by its module path;

and, as metadata, the case's configuration (JSON), the module paths in the order they
ran (``order``), the seed and the torch version. Every parameter and buffer is
randomised from the seed, batch-norm running statistics included.

Usage:  python tests/reference/generate.py [--out DIR] [--seed N] [--only CASE ...]
Writes tests/reference/dumps/ops/*.safetensors by default.
"""

import argparse
import json
import math
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))


# --- building blocks --------------------------------------------------------------


class CircularPadW(nn.Module):
    """SliceNet's LR_PAD: circular padding of the width only."""

    def __init__(self, pad):
        super().__init__()
        self.pad = pad

    def forward(self, x):
        return torch.cat([x[..., -self.pad:], x, x[..., : self.pad]], dim=3)


class SphericalPad(nn.Module):
    """DPC's spherical padding: circular along W, reflect along H (PyTorch F.pad)."""

    def __init__(self, pad):
        super().__init__()
        self.pad = pad

    def forward(self, x):
        x = F.pad(x, (self.pad, self.pad, 0, 0), mode="circular")
        return F.pad(x, (0, 0, self.pad, self.pad), mode="reflect")


class Named(nn.Module):
    """A case: one child module under a meaningful name (its module path)."""

    def __init__(self, name, module):
        super().__init__()
        self.add_module(name, module)
        self.name = name

    def forward(self, *xs):
        return getattr(self, self.name)(*xs)


class Lambda(nn.Module):
    def __init__(self, fn, **config):
        super().__init__()
        self.fn = fn
        self.config = config

    def forward(self, *xs):
        return self.fn(*xs, **self.config)


class SelfAttention(nn.Module):
    """nn.MultiheadAttention over one sequence, (L, N, E), queries = keys = values."""

    def __init__(self, d, heads):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads)

    def forward(self, x):
        return self.self_attn(x, x, x, need_weights=False)[0]


class PreNormEncoderLayer(nn.Module):
    """The pre-norm transformer layer of pytorch-semantics.md."""

    def __init__(self, d, heads, ff):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads)
        self.linear1 = nn.Linear(d, ff)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)

    def forward(self, x):
        y = self.norm1(x)
        x = x + self.self_attn(y, y, y, need_weights=False)[0]
        return x + self.linear2(F.relu(self.linear1(self.norm2(x))))


def sinusoidal_encoding(length, d):
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
    pe = torch.zeros(length, d)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


# --- randomisation -----------------------------------------------------------------


def randomise(module, gen):
    """Every parameter and buffer from the seed, at scales that keep activations in a
    realistic range: weights ~ U(-1, 1) / sqrt(fan_in), biases small, batch-norm
    statistics spread around identity, PReLU slopes in [0, 0.5]."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            leaf = name.rsplit(".", 1)[-1]
            owner = module.get_submodule(name.rsplit(".", 1)[0]) if "." in name else module
            u = torch.rand(p.shape, generator=gen) * 2 - 1
            if isinstance(owner, nn.PReLU):
                p.copy_(torch.rand(p.shape, generator=gen) * 0.5)
            elif isinstance(owner, (nn.BatchNorm2d, nn.LayerNorm)) and leaf == "weight":
                p.copy_(1.0 + 0.3 * u)
            elif leaf.startswith("bias") or p.dim() == 1:
                p.copy_(0.1 * u)
            else:
                fan_in = p[0].numel() if leaf != "in_proj_weight" else p.shape[1]
                p.copy_(u * math.sqrt(3.0 / fan_in))
        for name, b in module.named_buffers():
            leaf = name.rsplit(".", 1)[-1]
            if leaf == "running_mean":
                b.copy_(0.2 * (torch.rand(b.shape, generator=gen) * 2 - 1))
            elif leaf == "running_var":
                b.copy_(0.5 + torch.rand(b.shape, generator=gen))


# --- capture -----------------------------------------------------------------------


def first_tensor(out):
    while isinstance(out, (tuple, list)):
        out = out[0]
    return out


def run_case(module, inputs, gen):
    """Runs `module` in eval mode on `inputs` (name -> tensor), recording the output of
    every named submodule by its path, in the order they finish."""
    randomise(module, gen)
    module.eval()
    outputs, order = {}, []

    def hook(path):
        def fn(_mod, _inp, out):
            t = first_tensor(out)
            if isinstance(t, torch.Tensor):
                outputs[path] = t.detach().clone()
                if path not in order:
                    order.append(path)
        return fn

    handles = [m.register_forward_hook(hook(p)) for p, m in module.named_modules() if p]
    with torch.no_grad():
        final = module(*inputs.values())
    for h in handles:
        h.remove()
    outputs["output"] = first_tensor(final).detach().clone()
    order.append("output")
    return outputs, order


def save_case(out_dir, name, module, inputs, config, seed, gen):
    outputs, order = run_case(module, inputs, gen)
    tensors = {k: v.detach().contiguous().float() for k, v in module.state_dict().items()}
    for k, v in inputs.items():
        tensors["input" if len(inputs) == 1 else f"input.{k}"] = v.contiguous().float()
    for k, v in outputs.items():
        tensors[k] = v.contiguous().float()
    meta = {
        "case": name,
        "config": json.dumps(config),
        "order": json.dumps(order),
        "inputs": json.dumps(list(inputs)),
        "seed": str(seed),
        "torch": torch.__version__,
    }
    path = os.path.join(out_dir, f"{name}.safetensors")
    save_file(tensors, path, metadata=meta)
    out = outputs["output"]
    print(f"{name:28s} output {tuple(out.shape)} mean {out.mean():+.3f} std {out.std():.3f} "
          f"max|.| {out.abs().max():.3f}")


# --- op-level cases ----------------------------------------------------------------


def op_cases(gen):
    """(name, module, inputs, config) for every kernel family, on awkward shapes."""
    r = lambda *shape: torch.rand(shape, generator=gen) * 2 - 1  # noqa: E731
    cases = []

    def add(name, module, inputs, **config):
        cases.append((name, module, inputs, config))

    add("conv_zeros", Named("conv", nn.Conv2d(5, 7, 3, padding=1)), {"x": r(1, 5, 9, 11)},
        stride=[1, 1], padding=[1, 1], modes=["zeros", "zeros"])
    # SliceNet's LR_PAD pattern: keys conv.1.weight, stride (2,1), 70 output channels.
    lr = nn.Sequential(CircularPadW(1), nn.Conv2d(6, 70, 3, stride=(2, 1), padding=(1, 0)))
    add("conv_circular_w_stride21", Named("conv", lr), {"x": r(1, 6, 8, 5)},
        stride=[2, 1], padding=[1, 1], modes=["zeros", "circular"])
    add("conv_reflect_5x5", Named("conv", nn.Conv2d(3, 9, 5, padding=2, padding_mode="reflect")),
        {"x": r(1, 3, 6, 7)}, stride=[1, 1], padding=[2, 2], modes=["reflect", "reflect"])
    add("conv_spherical_stride2", Named("conv", nn.Sequential(SphericalPad(3), nn.Conv2d(4, 33, 7, stride=2))),
        {"x": r(1, 4, 13, 26)}, stride=[2, 2], padding=[3, 3], modes=["reflect", "circular"])
    add("depthwise_spherical",
        Named("conv", nn.Sequential(SphericalPad(1), nn.Conv2d(5, 5, 3, stride=2, groups=5))),
        {"x": r(2, 5, 9, 12)}, stride=[2, 2], padding=[1, 1], modes=["reflect", "circular"])
    add("conv_bn_prelu",
        Named("block", nn.Sequential(nn.Conv2d(6, 10, 3, padding=1, bias=False), nn.BatchNorm2d(10), nn.PReLU(10))),
        {"x": r(1, 6, 7, 1)}, stride=[1, 1], padding=[1, 1], modes=["zeros", "zeros"])
    add("maxpool_3x3_s2", Named("pool", nn.MaxPool2d(3, 2, 1)), {"x": r(1, 3, 7, 9)},
        kernel=[3, 3], stride=[2, 2], padding=[1, 1])
    add("interpolate_nearest_2x1",
        Named("resize", Lambda(F.interpolate, scale_factor=(2, 1), mode="nearest")), {"x": r(1, 4, 3, 5)},
        scale_factor=[2.0, 1.0], mode="nearest")
    for align in (False, True):
        add(f"interpolate_bilinear_align_{str(align).lower()}",
            Named("resize", Lambda(F.interpolate, size=(9, 13), mode="bilinear", align_corners=align)),
            {"x": r(1, 3, 5, 7)}, size=[9, 13], mode="bilinear", align_corners=align)
    # Sample points inside and outside [-1, 1]: zeros padding matters.
    add("grid_sample_zeros_align",
        Named("sample", Lambda(F.grid_sample, mode="bilinear", padding_mode="zeros", align_corners=True)),
        {"x": r(1, 3, 5, 7), "grid": r(1, 1, 23, 2) * 1.2},
        mode="bilinear", padding_mode="zeros", align_corners=True)
    add("linear", Named("fc", nn.Linear(37, 70)), {"x": r(3, 5, 37)})
    add("layer_norm", Named("norm", nn.LayerNorm(33)), {"x": r(5, 33) * 3 + 1}, eps=1e-5)
    add("softmax", Named("softmax", nn.Softmax(dim=-1)), {"x": r(6, 19) * 8})
    add("lstm_bidirectional_2_layers", Named("rnn", nn.LSTM(12, 8, num_layers=2, bidirectional=True)),
        {"x": r(9, 1, 12)}, hidden=8, layers=2)
    add("multihead_attention", Named("attention", SelfAttention(16, 4)), {"x": r(7, 1, 16)}, heads=4)
    add("transformer_prenorm", Named("layer", PreNormEncoderLayer(24, 4, 40)),
        {"x": r(11, 1, 24) + sinusoidal_encoding(11, 24)[:, None, :]}, heads=4, ff=40)
    return cases


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=os.path.join(HERE, "dumps"))
    parser.add_argument("--seed", type=int, default=1234)
    parser.add_argument("--only", nargs="*", help="case names to regenerate")
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    ops_dir = os.path.join(args.out, "ops")
    os.makedirs(ops_dir, exist_ok=True)
    for name, module, inputs, config in op_cases(gen):
        if args.only and name not in args.only:
            continue
        # Each case gets its own generator state derived from the seed and its name,
        # so regenerating one case reproduces it exactly.
        case_gen = torch.Generator().manual_seed(args.seed + sum(map(ord, name)))
        save_case(ops_dir, name, module, inputs, config, args.seed, case_gen)
    return 0


if __name__ == "__main__":
    sys.exit(main())
