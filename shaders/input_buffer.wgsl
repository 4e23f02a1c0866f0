// Prelude of kernels that read their main input from a storage buffer, `src`, through
// vec4_loads.wgsl's `src_vec4`.

@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;

fn src_vec4(i: u32) -> vec4<f32> {
    return src[i];
}
