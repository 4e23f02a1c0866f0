// The tiled depthwise kernels' shared prelude (depthwise_conv2d_tiled.wgsl, the gpu
// tier; depthwise_conv2d_strips.wgsl, the cpu tier): Params, mirrored by
// `DepthwiseTiledParams` in src/kernels/conv2d/depthwise.rs, and the bindings but the
// input, `src` (binding 1), which each kernel reads its own way.

struct Params {
    win: Window,
    in_base: u32,    // element offset of the window's first channel in `src`
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_h: u32,
    out_w: u32,
    out_plane: u32,
    tile_rows: u32,  // output rows per workgroup (gpu tier) or lane (cpu tier)
    tile_h: u32,     // gpu tier: input footprint, (tile_rows - 1) * stride_h + k_h rows
    tile_w: u32,     // and 63 * stride_w + k_w columns, at most TILE_ELEMS together;
                     // cpu tier: the first strip column of the dispatch, and how many
    ch_base: u32,    // first channel of this pass (weights, bias, slopes)
    alpha_base: u32,
    act: u32,
    elu_alpha: f32,
    res_base: u32,
    flags: u32,      // 4: add `residual` before the activation; 8: multiply by it after
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;
