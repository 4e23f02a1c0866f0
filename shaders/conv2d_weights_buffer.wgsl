// Prelude of the convolution kernels that read their weights from a storage buffer:
// the gpu tier's, and the cpu tier's where the weights (constants, or a matrix
// product's runtime operand) are larger than the device's textures.
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;

fn weights_at(i: u32) -> vec4<f32> {
    return w[i];
}
