// Elementwise ops over flat windows: binary (a op b), unary activation, and the
// per-channel affine map x * scale[c] + shift[c] (input normalisation).

struct Params {
    a_base: u32,
    b_base: u32,
    out_base: u32,
    len: u32,
    op: u32,        // 0 add, 1 mul, 2 activation of a, 3 channel affine of a
    act: u32,
    alpha: f32,     // ELU alpha or shared PReLU slope
    plane: u32,     // elements per channel (channel affine)
    channels: u32,  // channels per batch item (channel affine)
    first: u32,     // flat index of this pass's first element in the tensor
    groups: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// a, b and dst, and load_a: elementwise_bindings.wgsl, or
// elementwise_in_place_bindings.wgsl where dst holds a.

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let i = flat_workgroup(wg, nwg) * 64u + lane;
    if (i >= p.len) {
        return;
    }
    let x = load_a(p.a_base + i);
    var v: f32;
    switch p.op {
        case 0u: { v = x + b[p.b_base + i]; }
        case 1u: { v = x * b[p.b_base + i]; }
        case 2u: { v = activate(x, p.act, p.alpha); }
        default: {
            let c = ((p.first + i) / p.plane) % p.channels;
            v = fma(x, b[c], b[p.channels + c]);
        }
    }
    dst[p.out_base + i] = v;
}
