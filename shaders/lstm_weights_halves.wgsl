// lstm_step.wgsl's weights prelude for W_hh whose every weight is a half (the shipped
// files, `convert --half`): each rgba32float texel holds the bits of eight halves, two
// a component (src/kernels/lstm.rs, `recurrent_halves`), so one fetch gives two vec4s,
// the same values the float texels would. Bits pass a texel fetch unchanged: a 32-bit
// format is not converted, finite halves never make a NaN's bits, and those that make
// a denormal's (a zero second half) are not flushed (the engine's LSTM test has them).

fn w_pair(i: u32) -> array<vec4<f32>, 2> {
    let t = bitcast<vec4<u32>>(texel(w_hh, i));
    return array<vec4<f32>, 2>(vec4<f32>(unpack2x16float(t.x), unpack2x16float(t.y)),
                               vec4<f32>(unpack2x16float(t.z), unpack2x16float(t.w)));
}
