// lstm_step.wgsl's weights prelude for W_hh as rgba32float texels, a vec4 each.

fn w_pair(i: u32) -> array<vec4<f32>, 2> {
    return array<vec4<f32>, 2>(texel(w_hh, 2u * i), texel(w_hh, 2u * i + 1u));
}
