// Strided 4-D copy: dst[d_base + sum i_k*d_stride_k] = src[s_base + sum i_k*s_stride_k]
// over an index space of `shape`. Permute, concat (dst offset), slice and crop.

struct Params {
    shape: vec4<u32>,
    src_stride: vec4<u32>,
    dst_stride: vec4<u32>,
    src_base: u32,
    dst_base: u32,
    len: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let i = flat_workgroup(wg, nwg) * 64u + lane;
    if (i >= p.len) {
        return;
    }
    var rest = i;
    let i3 = rest % p.shape.w;
    rest /= p.shape.w;
    let i2 = rest % p.shape.z;
    rest /= p.shape.z;
    let i1 = rest % p.shape.y;
    let i0 = rest / p.shape.y;
    let idx = vec4<u32>(i0, i1, i2, i3);
    let s = p.src_base + dot(idx, p.src_stride);
    let d = p.dst_base + dot(idx, p.dst_stride);
    dst[d] = src[s];
}
