// Direct 2-D convolution (also linear layers: a 1x1 conv over rows with strided
// addressing). Each workgroup owns PX consecutive output pixels and one block of 64
// output channels; each of its 16 lanes owns 4 of those channels as a vec4.
// The pixel-side addressing (padding, stride) is uniform over the workgroup, so on
// CPU drivers its loads are scalar broadcasts; only the weight load is per lane, and
// it is one contiguous vec4 thanks to the block layout chosen at load:
//   weights[co_block][tap][ci][64]  (see `block_weights` in src/kernels/conv2d.rs).
// Large tensors are processed in passes over channel windows (split-K over input
// channels accumulates into dst; only the last pass applies the epilogue).

struct Params {
    in_base: u32,    // element offset of this pass's first input channel in `src`
    in_h: u32,
    in_w: u32,
    cin: u32,        // input channels reduced by this pass
    in_sc: u32,      // input strides: channel, row, column
    in_sy: u32,
    in_sx: u32,
    out_base: u32,   // element offset of this pass's first output channel in `dst`
    out_w: u32,
    npix: u32,       // output pixels (out_h * out_w)
    cout: u32,       // output channels written by this pass
    out_sc: u32,     // output strides: channel, linear pixel index
    out_sq: u32,
    w_base: u32,     // vec4 offset of this pass's first channel block in `weights`
    w_cin: u32,      // input channels per tap in the weight layout
    ci_offset: u32,  // first input channel of this pass in the weight layout
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
    ch_base: u32,    // index of this pass's first output channel in `channel`
    alpha_base: u32, // offset of the per-channel activation slopes in `channel`
    res_base: u32,   // element offset of the residual in `residual`
    flags: u32,
    act: u32,
    elu_alpha: f32,
    tiles: u32,      // pixel tiles in this pass
    _pad: u32,
}

const ACCUMULATE: u32 = 1u;   // add to what dst holds (split-K passes after the first)
const EPILOGUE: u32 = 2u;     // bias, residual, activation (last pass only)
const RESIDUAL: u32 = 4u;     // add `residual` before the activation (ResNet blocks)

const PX: u32 = 16u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> weights: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(16)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let tile = flat_workgroup(wg, nwg);
    if (tile >= p.tiles) {
        return;
    }
    let q0 = tile * PX;
    var oy: array<i32, PX>;
    var ox: array<i32, PX>;
    for (var i = 0u; i < PX; i++) {
        let q = min(q0 + i, p.npix - 1u);
        oy[i] = i32(q / p.out_w) * i32(p.stride_h) - p.pad_h;
        ox[i] = i32(q % p.out_w) * i32(p.stride_w) - p.pad_w;
    }
    var acc: array<vec4<f32>, PX>;
    let w_lane = p.w_base + wg.z * (p.k_h * p.k_w * p.w_cin * 16u) + lane;
    for (var ky = 0u; ky < p.k_h; ky++) {
        for (var kx = 0u; kx < p.k_w; kx++) {
            var offs: array<u32, PX>;
            var keep: array<f32, PX>;
            for (var i = 0u; i < PX; i++) {
                let iy = pad_index(oy[i] + i32(ky), i32(p.in_h), p.mode_h);
                let ix = pad_index(ox[i] + i32(kx), i32(p.in_w), p.mode_w);
                let inside = iy >= 0 && ix >= 0;
                offs[i] = select(0u, u32(iy) * p.in_sy + u32(ix) * p.in_sx, inside);
                keep[i] = select(0.0, 1.0, inside);
            }
            var wi = w_lane + ((ky * p.k_w + kx) * p.w_cin + p.ci_offset) * 16u;
            var si = p.in_base;
            for (var ci = 0u; ci < p.cin; ci++) {
                let w = weights[wi];
                for (var i = 0u; i < PX; i++) {
                    acc[i] = fma(vec4<f32>(src[si + offs[i]] * keep[i]), w, acc[i]);
                }
                wi += 16u;
                si += p.in_sc;
            }
        }
    }
    let co0 = wg.z * 64u + lane * 4u;
    for (var i = 0u; i < PX; i++) {
        let q = q0 + i;
        if (q >= p.npix) {
            break;
        }
        for (var j = 0u; j < 4u; j++) {
            let co = co0 + j;
            if (co >= p.cout) {
                break;
            }
            let o = p.out_base + co * p.out_sc + q * p.out_sq;
            var v = acc[i][j];
            if ((p.flags & ACCUMULATE) != 0u) {
                v += dst[o];
            }
            if ((p.flags & EPILOGUE) != 0u) {
                let c = p.ch_base + co;
                v += channel[c];
                if ((p.flags & RESIDUAL) != 0u) {
                    v += residual[p.res_base + co * p.out_sc + q * p.out_sq];
                }
                let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
                v = activate(v, p.act, alpha);
            }
            dst[o] = v;
        }
    }
}
