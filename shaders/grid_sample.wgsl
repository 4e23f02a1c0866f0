// F.grid_sample (bilinear, zeros padding, align_corners=True) of one NCHW map (batch 1)
// at N points, written points-major as `dst` [N, C]: per-vertex features. The points are either
// (u, v) pairs in [-1, 1], or 3-D vertices projected as Deep3DLayout's vertex pooling
// does (+0.001 on each coordinate, u = atan2(x, -y) / pi, v = -2 atan(z / |xy|) / pi,
// both clamped to [-1, 1]).

struct Params {
    channels: u32,
    h: u32,
    w: u32,
    points: u32,
    vertices: u32,  // 1: `pts` holds [N, 3] vertices; 0: [N, 2] (u, v)
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> map: array<f32>;
@group(0) @binding(2) var<storage, read> pts: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

fn tap(c: u32, x: i32, y: i32) -> f32 {
    if (x < 0 || y < 0 || x >= i32(p.w) || y >= i32(p.h)) {
        return 0.0;
    }
    return map[(c * p.h + u32(y)) * p.w + u32(x)];
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let n = flat_workgroup(wg, nwg) * 64u + lane;
    if (n >= p.points) {
        return;
    }
    var uv: vec2<f32>;
    if (p.vertices != 0u) {
        let v = vec3<f32>(pts[3u * n], pts[3u * n + 1u], pts[3u * n + 2u]) + vec3<f32>(0.001);
        uv = clamp(vec2<f32>(atan2_f32(v.x, -v.y) / PI, -2.0 * atan_f32(v.z / sqrt(v.x * v.x + v.y * v.y)) / PI),
                   vec2<f32>(-1.0), vec2<f32>(1.0));
    } else {
        uv = vec2<f32>(pts[2u * n], pts[2u * n + 1u]);
    }
    let x = (uv.x + 1.0) * 0.5 * f32(p.w - 1u);
    let y = (uv.y + 1.0) * 0.5 * f32(p.h - 1u);
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    let ix = i32(x0);
    let iy = i32(y0);
    for (var c = 0u; c < p.channels; c++) {
        let top = tap(c, ix, iy) * (1.0 - fx) + tap(c, ix + 1, iy) * fx;
        let bottom = tap(c, ix, iy + 1) * (1.0 - fx) + tap(c, ix + 1, iy + 1) * fx;
        dst[n * p.channels + c] = top * (1.0 - fy) + bottom * fy;
    }
}
