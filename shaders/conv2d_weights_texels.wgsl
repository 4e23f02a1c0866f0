// Prelude of the cpu tier's convolution reading its weights as texels (texels.wgsl:
// constants as uploaded, runtime weights as to_texels.wgsl copied them): llvmpipe
// fetches a texel for all of its SIMD lanes at once where it loads from a storage
// buffer lane by lane (a 1x1 convolution 1.3x faster).
@group(0) @binding(2) var w: texture_2d<f32>;

fn weights_at(i: u32) -> vec4<f32> {
    return texel(w, i);
}
