// conv2d.wgsl variant for devices without (wide enough) subgroups: every lane reads
// the eight weight vec4s of a step itself.

fn load_weights(wi: u32, sid: u32) -> array<vec4<f32>, 8> {
    return array<vec4<f32>, 8>(weights_at(wi), weights_at(wi + 1u), weights_at(wi + 2u),
                               weights_at(wi + 3u), weights_at(wi + 4u), weights_at(wi + 5u),
                               weights_at(wi + 6u), weights_at(wi + 7u));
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
