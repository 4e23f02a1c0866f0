// Prelude of kernels that read a constant as rgba32float texels (`Buf::Texels` in
// src/graph/passes.rs): vec4 i of the constant is texel (i % TEXELS_PER_ROW,
// i / TEXELS_PER_ROW). On CPU drivers a texel fetch gathers for all the SIMD lanes at
// once where a storage-buffer load loops over them, one lane at a time (llvmpipe:
// about 6x the bytes per second).

const TEXELS_PER_ROW: u32 = 1024u;

fn texel(t: texture_2d<f32>, i: u32) -> vec4<f32> {
    return textureLoad(t, vec2<u32>(i % TEXELS_PER_ROW, i / TEXELS_PER_ROW), 0);
}
