// elementwise.wgsl writing over its input: a is read from dst, element by element
// before the same lane writes it.
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn load_a(i: u32) -> f32 {
    return dst[i];
}
