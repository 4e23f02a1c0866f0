"""pano-gpu: indoor 360° panoramas to depth and room layout.

Three networks run with hand-written WGSL kernels on any GPU wgpu reaches (Vulkan,
Metal, DX12) and on Mesa's lavapipe without one:

    import pano_gpu
    depth = pano_gpu.Depth("weights/slicenet_synth_256x512.safetensors")
    metres = depth.predict(pano_gpu.read_image("room.png"))   # float32 H x W

``Depth`` (SliceNet), ``Complete`` (DPC, with optional sparse depth), ``Layout``
(Deep3DLayout, a closed room ``Mesh``), ``read_image``, ``read_depth`` and
``write_depth`` (files as the CLI reads and writes them), ``simulate_lidar``, ``eval_depth``,
``convert`` (PyTorch checkpoints to safetensors) and ``info``. Every call releases
the GIL while the library works; bad input raises ``ValueError``, a missing file
``FileNotFoundError``, anything else ``PanoGpuError``, with the CLI's messages.
"""

from ._native import (
    Complete,
    Depth,
    Layout,
    Mesh,
    PanoGpuError,
    convert,
    eval_depth,
    info,
    read_depth,
    read_image,
    simulate_lidar,
    write_depth,
)

__all__ = [
    "Complete",
    "Depth",
    "Layout",
    "Mesh",
    "PanoGpuError",
    "convert",
    "eval_depth",
    "info",
    "read_depth",
    "read_image",
    "simulate_lidar",
    "write_depth",
]
