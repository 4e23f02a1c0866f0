// Shared prelude, prepended to every kernel by src/kernels/mod.rs.

// Padding modes (mirrors `PadMode` in src/kernels/mod.rs).
const PAD_ZERO: u32 = 0u;
const PAD_CIRCULAR: u32 = 1u;
const PAD_REFLECT: u32 = 2u;

// A sliding window over the two spatial axes (convolution, pooling), mirrored by
// `WindowParams` in src/kernels/mod.rs. First member of each Params that has one.
struct Window {
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
}

// Maps coordinate `i` of an axis of length `n` into the axis, or returns -1 where
// zero padding applies. Reflect follows PyTorch: -1 reads 1 (needs pad < n).
fn pad_index(i: i32, n: i32, mode: u32) -> i32 {
    if (i >= 0 && i < n) {
        return i;
    }
    if (mode == PAD_CIRCULAR) {
        return ((i % n) + n) % n;
    }
    if (mode == PAD_REFLECT) {
        var j = abs(i);
        if (j >= n) {
            j = 2 * (n - 1) - j;
        }
        return j;
    }
    return -1;
}

// Activations (mirrors `Activation` in src/kernels/mod.rs).
const ACT_IDENTITY: u32 = 0u;
const ACT_RELU: u32 = 1u;
const ACT_PRELU: u32 = 2u;
const ACT_ELU: u32 = 3u;
const ACT_SIGMOID: u32 = 4u;
const ACT_TANH: u32 = 5u;
const ACT_RELU6: u32 = 6u;

// exp(-|x|) never overflows, so both forms stay finite for any x.
fn stable_sigmoid(x: f32) -> f32 {
    let e = exp(-abs(x));
    return select(e / (1.0 + e), 1.0 / (1.0 + e), x >= 0.0);
}

fn stable_tanh(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    return sign(x) * (1.0 - e) / (1.0 + e);
}

// `alpha` is the PReLU slope of the channel or the ELU alpha.
fn activate(x: f32, act: u32, alpha: f32) -> f32 {
    switch act {
        case 1u: { return max(x, 0.0); }
        case 2u: { return max(x, 0.0) + alpha * min(x, 0.0); }
        case 3u: { return select(alpha * (exp(x) - 1.0), x, x > 0.0); }
        case 4u: { return stable_sigmoid(x); }
        case 5u: { return stable_tanh(x); }
        case 6u: { return clamp(x, 0.0, 6.0); }
        default: { return x; }
    }
}

fn minus_infinity() -> f32 {
    return -bitcast<f32>(0x7f800000u);
}

// Workgroups are spread over x and y when one dimension's 65535 is not enough.
fn flat_workgroup(wg: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wg.x + wg.y * nwg.x;
}

const PI: f32 = 3.14159265358979;

// atan to about 2e-7 relative (Cephes' atanf: range reduction, then a minimax
// polynomial). Driver atan/atan2 can be far coarser (llvmpipe: about 10x PyTorch's
// float32 rounding in grid_sample's features; angle errors are multiplied by half the
// map width wherever a direction becomes a pixel).
fn atan_f32(x: f32) -> f32 {
    let a = abs(x);
    var y0 = 0.0;
    var z = a;
    if (a > 2.414213562373095) {
        y0 = PI / 2.0;
        z = -1.0 / a;
    } else if (a > 0.4142135623730950) {
        y0 = PI / 4.0;
        z = (a - 1.0) / (a + 1.0);
    }
    let z2 = z * z;
    let poly = (((8.05374449538e-2 * z2 - 1.38776856032e-1) * z2 + 1.99777106478e-1) * z2 - 3.33329491539e-1) * z2 * z + z;
    return sign(x) * (y0 + poly);
}

fn atan2_f32(y: f32, x: f32) -> f32 {
    if (x > 0.0) {
        return atan_f32(y / x);
    }
    if (x < 0.0) {
        return atan_f32(y / x) + select(-PI, PI, y >= 0.0);
    }
    return select(select(0.0, -PI / 2.0, y < 0.0), PI / 2.0, y > 0.0);
}
