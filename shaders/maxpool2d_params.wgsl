// The max-pooling kernels' shared prelude (maxpool2d.wgsl, the gpu tier, a lane per
// output; maxpool2d_runs.wgsl, the cpu tier, a lane per run of 8): Params, mirrored by
// `MaxPool2dParams` in src/kernels/pool.rs, and the bindings but the input, `src`
// (binding 1), which each kernel reads its own way. Zero-mode padding means
// "outside": those cells are -inf and never chosen (PyTorch's MaxPool2d); circular
// and reflect padding read real cells.

struct Params {
    win: Window,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    lanes: u32,      // lanes per channel
    out_plane: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
