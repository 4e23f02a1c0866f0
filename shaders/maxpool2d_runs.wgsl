// The cpu tier's 2-D max pooling (maxpool2d_params.wgsl): each lane takes a run of 8
// consecutive outputs of a row. Where the run's windows lie inside the row (stride 1
// with kernels up to 5 wide, stride 2 up to 7), each input row of the window is four
// or six vec4 loads for all its taps (vec4_loads.wgsl), where a lane per output loads
// every tap alone (a 3x3 at stride 2: 18 vec4 loads for 8 outputs against 72 scalar
// ones; DPC's pool 181 -> 121-137 ms on llvmpipe). Runs at the row's ends go through
// the padding one element at a time.

const RUN: u32 = 8u;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let g = flat_workgroup(wg, nwg) * 64u + lane;
    if (g >= p.lanes) {
        return;
    }
    let runs = (p.out_w + RUN - 1u) / RUN;
    let oy = g / runs;
    let ox0 = g % runs * RUN;
    let plane = p.in_base + wg.z * p.in_plane;
    let sw = p.win.stride_w;
    let iy0 = i32(oy * p.win.stride_h) - p.win.pad_h;
    let ix0 = i32(ox0 * sw) - p.win.pad_w;
    let widest = select(5u, 7u, sw == 2u);
    let inside = sw <= 2u && p.win.k_w <= widest && ix0 >= 0
        && ix0 + i32((RUN - 1u) * sw + p.win.k_w) <= i32(p.in_w);
    var best = array<f32, 8>(minus_infinity(), minus_infinity(), minus_infinity(),
                             minus_infinity(), minus_infinity(), minus_infinity(),
                             minus_infinity(), minus_infinity());
    if (inside) {
        var lo = vec4<f32>(minus_infinity());
        var hi = lo;
        for (var ky = 0u; ky < p.win.k_h; ky++) {
            let iy = pad_index(iy0 + i32(ky), i32(p.in_h), p.win.mode_h);
            if (iy < 0) {
                continue;
            }
            let e = plane + u32(iy) * p.in_w + u32(ix0);
            let s = e % 4u;
            if (sw == 1u) {
                let v = load_vec4s4(e);
                for (var kx = 0u; kx < p.win.k_w; kx++) {
                    let r = run8_in(v, s + kx);
                    lo = max(lo, r[0]);
                    hi = max(hi, r[1]);
                }
            } else {
                let v = load_vec4s6(e);
                for (var kx = 0u; kx < p.win.k_w; kx++) {
                    let r = stride2_in(v, s + kx);
                    lo = max(lo, r[0]);
                    hi = max(hi, r[1]);
                }
            }
        }
        best = array<f32, 8>(lo.x, lo.y, lo.z, lo.w, hi.x, hi.y, hi.z, hi.w);
    } else {
        for (var ky = 0u; ky < p.win.k_h; ky++) {
            let iy = pad_index(iy0 + i32(ky), i32(p.in_h), p.win.mode_h);
            if (iy < 0) {
                continue;
            }
            let row = plane + u32(iy) * p.in_w;
            for (var j = 0u; j < RUN; j++) {
                for (var kx = 0u; kx < p.win.k_w; kx++) {
                    let ix = pad_index(ix0 + i32(j * sw + kx), i32(p.in_w), p.win.mode_w);
                    if (ix >= 0) {
                        best[j] = max(best[j], load_one(row + u32(ix)));
                    }
                }
            }
        }
    }
    let o = p.out_base + wg.z * p.out_plane + oy * p.out_w + ox0;
    for (var j = 0u; j < min(RUN, p.out_w - ox0); j++) {
        dst[o + j] = best[j];
    }
}
