// Prelude of the cpu tier's convolution reading its input as texels (texels.wgsl): the
// input window copied into the node's texel scratch (`to_texels.wgsl`), where
// llvmpipe fetches for all of its SIMD lanes at once; a storage-buffer load runs lane
// by lane, and was two thirds of a small convolution's time (DPC's head).

@group(0) @binding(1) var src: texture_2d<f32>;

fn src_vec4(i: u32) -> vec4<f32> {
    return texel(src, i);
}
