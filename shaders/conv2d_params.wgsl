// The convolution kernels' shared prelude (conv2d.wgsl, the cpu tier; conv2d_tiled.wgsl,
// the gpu tier): Params (mirrored by `Conv2dParams` in src/kernels/conv2d/params.rs), the
// epilogue flags, the bindings but the input's (binding 1: input_buffer.wgsl or
// input_texels.wgsl) and the weights' (binding 2: conv2d_weights_buffer.wgsl or
// conv2d_weights_texels.wgsl), and the epilogue of one output element.

struct Params {
    win: Window,
    cols: Segments,
    in_base: u32,    // element offset of this pass's first input channel in `src`
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    cin: u32,        // input channels reduced by this pass
    out_base: u32,   // element offset of this dispatch's first output channel in `dst`
    out_w: u32,
    out_sc: u32,     // output strides: channel, linear pixel index (oy * out_w + ox)
    out_sq: u32,
    rows: u32,       // output rows
    w_base: u32,     // vec4 offset of this pass's first channel group's weights in `w`
    ch_base: u32,    // index of this dispatch's channel 0 in `channel`
    alpha_base: u32, // offset of the PReLU slopes in `channel` (0 without them)
    res_base: u32,   // element offset of the residual's first channel in `residual`
    flags: u32,
    act: u32,
    elu_alpha: f32,
    // Channels [co_first, cout) of the pass are written; channel c of the pass is lane
    // c % 32 of the dispatch's channel group c / 32 (the cpu tier's workgroup z; the gpu
    // tier's workgroups take a pair of groups each).
    co_first: u32,
    cout: u32,
    w_group_stride: u32, // vec4s between the weights of consecutive channel groups
    // The gpu tier's split reduction (split.rs, `Split`): reduction indices per part (all
    // of them unsplit) and elements between the parts' partial sums.
    k_part: u32,
    part_stride: u32,
}

const ACCUMULATE: u32 = 1u;   // add what dst holds (input-channel windows after the first)
const EPILOGUE: u32 = 2u;     // bias, residual, activation (last pass only)
const RESIDUAL: u32 = 4u;     // add `residual` before the activation (ResNet blocks)
const GATE: u32 = 8u;         // multiply by `residual` after the activation (gated convs)
const INPUT_QUADS: u32 = 16u; // gpu tier, 1x1 kernels: a lane's pixels q .. q + 3
                              // (q % 4 == 0) are the aligned vec4 at plane + q

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

fn store_one(co: u32, c: u32, alpha: f32, y_in: f32, q: u32) {
    let o = p.out_base + (co - p.co_first) * p.out_sc + q * p.out_sq;
    var y = y_in;
    if ((p.flags & ACCUMULATE) != 0u) {
        y += dst[o];
    }
    if ((p.flags & EPILOGUE) != 0u) {
        y += channel[c];
        let other = p.res_base + (co - p.co_first) * p.out_sc + q * p.out_sq;
        if ((p.flags & RESIDUAL) != 0u) {
            y += residual[other];
        }
        y = activate(y, p.act, alpha);
        if ((p.flags & GATE) != 0u) {
            y *= residual[other];
        }
    }
    dst[o] = y;
}
