// Depthwise 2-D convolution (groups == Cin == Cout). One lane per output pixel, one
// channel per workgroup row (z), weights read as uniform scalars.

struct Params {
    win: Window,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    out_plane: u32,
    ch_base: u32,    // first channel of this pass (weights, bias, slopes)
    alpha_base: u32,
    act: u32,
    elu_alpha: f32,
    res_base: u32,
    flags: u32,      // 4 = residual before the activation
    groups: u32,     // workgroups along pixels
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let q = flat_workgroup(wg, nwg) * 64u + lane;
    if (q >= p.npix) {
        return;
    }
    let c = wg.z;
    let oy = i32(q / p.out_w) * i32(p.win.stride_h) - p.win.pad_h;
    let ox = i32(q % p.out_w) * i32(p.win.stride_w) - p.win.pad_w;
    let plane = p.in_base + c * p.in_plane;
    var wi = (p.ch_base + c) * p.win.k_h * p.win.k_w;
    var acc = 0.0;
    for (var ky = 0u; ky < p.win.k_h; ky++) {
        let iy = pad_index(oy + i32(ky), i32(p.in_h), p.win.mode_h);
        for (var kx = 0u; kx < p.win.k_w; kx++) {
            let ix = pad_index(ox + i32(kx), i32(p.in_w), p.win.mode_w);
            if (iy >= 0 && ix >= 0) {
                acc = fma(src[plane + u32(iy) * p.in_w + u32(ix)], weights[wi], acc);
            }
            wi += 1u;
        }
    }
    let o = c * p.out_plane + q;
    var v = acc + channel[p.ch_base + c];
    if ((p.flags & 4u) != 0u) {
        v += residual[p.res_base + o];
    }
    let alpha = select(p.elu_alpha, channel[p.alpha_base + p.ch_base + c], p.act == ACT_PRELU);
    dst[p.out_base + o] = activate(v, p.act, alpha);
}
