// The gpu tier's 2-D max pooling (maxpool2d_params.wgsl): a lane per output.

@group(0) @binding(1) var<storage, read> src: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let q = flat_workgroup(wg, nwg) * 64u + lane;
    if (q >= p.lanes) {
        return;
    }
    let c = wg.z;
    let oy = i32(q / p.out_w) * i32(p.win.stride_h) - p.win.pad_h;
    let ox = i32(q % p.out_w) * i32(p.win.stride_w) - p.win.pad_w;
    let plane = p.in_base + c * p.in_plane;
    var best = minus_infinity();
    for (var ky = 0u; ky < p.win.k_h; ky++) {
        let iy = pad_index(oy + i32(ky), i32(p.in_h), p.win.mode_h);
        for (var kx = 0u; kx < p.win.k_w; kx++) {
            let ix = pad_index(ox + i32(kx), i32(p.in_w), p.win.mode_w);
            if (iy >= 0 && ix >= 0) {
                best = max(best, src[plane + u32(iy) * p.in_w + u32(ix)]);
            }
        }
    }
    dst[p.out_base + c * p.out_plane + q] = best;
}
