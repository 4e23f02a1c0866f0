// conv2d.wgsl variant for devices with subgroups of at least 8 lanes: lane i of
// each subgroup gathers the i-th of the eight weight vec4s of a step and
// subgroupBroadcast shares them, eight times fewer loads than every lane loading all
// eight (measured 2x on llvmpipe, whose subgroups are 8 wide).

fn load_weights(wi: u32, sid: u32) -> array<vec4<f32>, 8> {
    return broadcast8(weights_at(wi + sid % 8u));
}

// True where `b` holds for the whole subgroup, so that lanes skip work together and
// none that a broadcast reads from leaves.
fn whole_subgroup(b: bool) -> bool {
    return subgroupAll(b);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32,
        @builtin(subgroup_invocation_id) sid: u32) {
    convolve(wg, nwg, lane, sid);
}
