// F.interpolate, nearest or bilinear, per-axis source scale computed on the host
// (in/out, 1/scale_factor, or (in-1)/(out-1) for align_corners=True).

struct Params {
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    out_plane: u32,
    scale_h: f32,
    scale_w: f32,
    mode: u32,          // 0 nearest, 1 bilinear
    align_corners: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

// Source coordinate of output index `d` (PyTorch's area_pixel_compute_source_index).
fn source_coord(d: u32, scale: f32) -> f32 {
    if (p.align_corners != 0u) {
        return f32(d) * scale;
    }
    return max((f32(d) + 0.5) * scale - 0.5, 0.0);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let q = flat_workgroup(wg, nwg) * 64u + lane;
    if (q >= p.npix) {
        return;
    }
    let plane = p.in_base + wg.z * p.in_plane;
    let oy = q / p.out_w;
    let ox = q % p.out_w;
    var v: f32;
    if (p.mode == 0u) {
        let iy = min(u32(floor(f32(oy) * p.scale_h)), p.in_h - 1u);
        let ix = min(u32(floor(f32(ox) * p.scale_w)), p.in_w - 1u);
        v = src[plane + iy * p.in_w + ix];
    } else {
        let sy = source_coord(oy, p.scale_h);
        let sx = source_coord(ox, p.scale_w);
        let y0 = min(u32(sy), p.in_h - 1u);
        let x0 = min(u32(sx), p.in_w - 1u);
        let y1 = min(y0 + 1u, p.in_h - 1u);
        let x1 = min(x0 + 1u, p.in_w - 1u);
        let ly = sy - f32(y0);
        let lx = sx - f32(x0);
        let top = (1.0 - lx) * src[plane + y0 * p.in_w + x0] + lx * src[plane + y0 * p.in_w + x1];
        let bottom = (1.0 - lx) * src[plane + y1 * p.in_w + x0] + lx * src[plane + y1 * p.in_w + x1];
        v = (1.0 - ly) * top + ly * bottom;
    }
    dst[p.out_base + wg.z * p.out_plane + q] = v;
}
