// Resamples an equirectangular map under a rotation: output pixel (x, y) takes the
// input where its ray `m * ray(x, y)` points (m row-major in the three vec4s' xyz).
// Rays follow src/geometry/mod.rs (column x: longitude -pi..pi, row 0 the zenith,
// image centre along -Y, Z up). Bilinear (columns wrap around the seam, rows clamp at
// the poles) or nearest (depth maps: no blending across depth edges).

struct Params {
    m0: vec4<f32>,
    m1: vec4<f32>,
    m2: vec4<f32>,
    in_base: u32,
    out_base: u32,
    h: u32,
    w: u32,
    plane: u32,
    nearest: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn at(base: u32, x: i32, y: i32) -> f32 {
    let xx = u32((x % i32(p.w) + i32(p.w)) % i32(p.w));
    let yy = u32(clamp(y, 0, i32(p.h) - 1));
    return src[base + yy * p.w + xx];
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let q = flat_workgroup(wg, nwg) * 64u + lane;
    if (q >= p.plane) {
        return;
    }
    let lon = ((f32(q % p.w) + 0.5) / f32(p.w) * 2.0 - 1.0) * PI;
    let lat = (1.0 - (f32(q / p.w) + 0.5) / f32(p.h) * 2.0) * PI * 0.5;
    let ray = vec3<f32>(cos(lat) * sin(lon), -cos(lat) * cos(lon), sin(lat));
    let d = vec3<f32>(dot(p.m0.xyz, ray), dot(p.m1.xyz, ray), dot(p.m2.xyz, ray));
    let src_lon = atan2_f32(d.x, -d.y);
    let src_lat = atan_f32(d.z / sqrt(d.x * d.x + d.y * d.y));
    // Continuous pixel coordinates, pixel centres at integers.
    let sx = (src_lon / PI + 1.0) * 0.5 * f32(p.w) - 0.5;
    let sy = (0.5 - src_lat / PI) * f32(p.h) - 0.5;
    let base = p.in_base + wg.z * p.plane;
    var v: f32;
    if (p.nearest != 0u) {
        v = at(base, i32(round(sx)), i32(round(sy)));
    } else {
        let x0 = floor(sx);
        let y0 = floor(sy);
        let fx = sx - x0;
        let fy = sy - y0;
        let ix = i32(x0);
        let iy = i32(y0);
        let top = mix(at(base, ix, iy), at(base, ix + 1, iy), fx);
        let bottom = mix(at(base, ix, iy + 1), at(base, ix + 1, iy + 1), fx);
        v = mix(top, bottom, fy);
    }
    dst[p.out_base + wg.z * p.plane + q] = v;
}
