// Copies `len` vec4s of a buffer, from element `src_base`, into texels `first`.. of
// the node's texel scratch (`Buf::ScratchTexels` in src/graph/passes.rs): weights
// computed at run time (the second operand of a product of two activations), which
// the cpu tier's convolution then reads as texels like constant weights.

struct Params {
    src_base: u32,
    first: u32,
    len: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var dst: texture_storage_2d<rgba32float, write>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let i = flat_workgroup(wg, nwg) * 64u + lane;
    if (i >= p.len) {
        return;
    }
    let s = p.src_base + 4u * i;
    let t = p.first + i;
    let value = vec4<f32>(src[s], src[s + 1u], src[s + 2u], src[s + 3u]);
    textureStore(dst, vec2<u32>(t % TEXELS_PER_ROW, t / TEXELS_PER_ROW), value);
}
