// Depthwise 2-D convolution (groups == Cin == Cout) with fused epilogue. Each lane
// computes 8 consecutive output pixels of one row of one channel (workgroup z), the
// segments of conv2d.wgsl (`Segments`): per tap, one run of 8 input pixels (2-3 vec4 loads) and
// one weight feed 8 FMAs, where one lane per pixel paid a padded scalar load per FMA
// (llvmpipe: 0.23 GFLOP/s). Interior segments read whole runs of the input row;
// border segments (a few columns per row, their own dispatch) map each pixel through
// the padding. Rows are padded by index arithmetic in both.

struct Params {
    win: Window,
    cols: Segments,
    in_base: u32,    // element offset of the window's first channel in `src`
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    out_plane: u32,
    rows: u32,       // output rows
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

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let segs = p.cols.seg_a + p.cols.seg_b;
    let g = flat_workgroup(wg, nwg) * 64u + lane;
    if (g >= segs * p.rows) {
        return;
    }
    let c = wg.z;
    let oy = g / segs;
    let s = g % segs;
    let seg = segment(s);
    let ox0 = seg.x;
    let live_from = seg.y;
    let live = seg.z;
    let ox_lo = vec4<u32>(ox0) + vec4<u32>(0u, 1u, 2u, 3u);
    let ix_lo = vec4<i32>(ox_lo * p.win.stride_w) - vec4<i32>(p.win.pad_w);
    let ix_hi = ix_lo + vec4<i32>(4 * i32(p.win.stride_w));
    let live_lo = vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(live);
    let live_hi = vec4<u32>(4u, 5u, 6u, 7u) < vec4<u32>(live);
    let plane = p.in_base + c * p.in_plane;
    var wi = (p.ch_base + c) * p.win.k_h * p.win.k_w;
    var lo = vec4<f32>(0.0);
    var hi = vec4<f32>(0.0);
    for (var ky = 0u; ky < p.win.k_h; ky++) {
        let iy = pad_index(i32(oy * p.win.stride_h + ky) - p.win.pad_h, i32(p.in_h), p.win.mode_h);
        if (iy < 0) {
            wi += p.win.k_w;
            continue;
        }
        let row = plane + u32(iy) * p.in_w;
        if (p.cols.border == 0u && p.win.stride_w == 1u) {
            let e = row + u32(ix_lo.x);
            for (var kx = 0u; kx < p.win.k_w; kx++) {
                let run = load_run8(e + kx);
                let w = vec4<f32>(weights[wi]);
                lo = fma(run[0], w, lo);
                hi = fma(run[1], w, hi);
                wi += 1u;
            }
        } else if (p.cols.border == 0u) {
            let e = row + u32(ix_lo.x);
            for (var kx = 0u; kx < p.win.k_w; kx++) {
                let w = vec4<f32>(weights[wi]);
                lo = fma(load_run_stride2(e + kx), w, lo);
                hi = fma(load_run_stride2(e + kx + 8u), w, hi);
                wi += 1u;
            }
        } else {
            for (var kx = 0u; kx < p.win.k_w; kx++) {
                let a = pad_columns(ix_lo + vec4<i32>(i32(kx)));
                let b = pad_columns(ix_hi + vec4<i32>(i32(kx)));
                let w = vec4<f32>(weights[wi]);
                lo = fma(border_run(row, a, (a >= vec4<i32>(0)) & live_lo), w, lo);
                hi = fma(border_run(row, b, (b >= vec4<i32>(0)) & live_hi), w, hi);
                wi += 1u;
            }
        }
    }
    let bias = channel_bias(c);
    let alpha = channel_alpha(c);
    let o = c * p.out_plane + oy * p.out_w + ox0;
    for (var i = live_from; i < live; i++) {
        finish_output(o + i, select(lo[i % 4u], hi[i % 4u], i >= 4u), bias, alpha);
    }
}
