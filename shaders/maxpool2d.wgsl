// 2-D max pooling. Zero-mode padding means "outside": those cells are -inf and never
// chosen (PyTorch's MaxPool2d); circular and reflect padding read real cells.

struct Params {
    win: Window,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    lanes: u32,      // per channel: a lane per output
    out_plane: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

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
    var best = -bitcast<f32>(0x7f800000u);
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
