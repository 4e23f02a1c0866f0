// conv2d.wgsl variant for devices without (wide enough) subgroups: every lane reads
// the eight weight vec4s of a step itself.

fn load_weights(wi: u32, sid: u32) -> array<vec4<f32>, 8> {
    return array<vec4<f32>, 8>(w[wi], w[wi + 1u], w[wi + 2u], w[wi + 3u],
                               w[wi + 4u], w[wi + 5u], w[wi + 6u], w[wi + 7u]);
}

// Each lane is on its own.
fn whole_subgroup(b: bool) -> bool {
    return b;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    convolve(wg, nwg, lane, 0u);
}
