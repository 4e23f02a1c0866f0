// Linear layer y = x W^T + b over rows of features (`nn.Linear`). Each lane owns one
// row and the 32 output features of the dispatch, whose weights come from a 64 KiB
// uniform-buffer window laid out [k/4][32] as vec4s along k (see `linear_weights` in
// src/kernels/linear.rs): one storage load of four features feeds 128 FMAs, as in
// conv2d.wgsl. Long rows are reduced in passes that accumulate into dst.

struct Params {
    x_base: u32,    // element offset of this pass's first feature of row 0 in `src`
    x_stride: u32,  // elements per input row
    k: u32,         // features reduced by this pass
    rows: u32,
    out_base: u32,  // element offset of this dispatch's first output feature of row 0
    out_stride: u32,
    cout: u32,      // output features written (<= 32)
    w_base: u32,    // vec4 offset of this pass's weights in `w`
    ch_base: u32,
    alpha_base: u32,
    flags: u32,
    act: u32,
    elu_alpha: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const ACCUMULATE: u32 = 1u;
const EPILOGUE: u32 = 2u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> w: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

fn mac(acc: ptr<function, array<vec4<f32>, 32>>, x: vec4<f32>, wi: u32) {
    (*acc)[0] = fma(x, w[wi + 0u], (*acc)[0]);
    (*acc)[1] = fma(x, w[wi + 1u], (*acc)[1]);
    (*acc)[2] = fma(x, w[wi + 2u], (*acc)[2]);
    (*acc)[3] = fma(x, w[wi + 3u], (*acc)[3]);
    (*acc)[4] = fma(x, w[wi + 4u], (*acc)[4]);
    (*acc)[5] = fma(x, w[wi + 5u], (*acc)[5]);
    (*acc)[6] = fma(x, w[wi + 6u], (*acc)[6]);
    (*acc)[7] = fma(x, w[wi + 7u], (*acc)[7]);
    (*acc)[8] = fma(x, w[wi + 8u], (*acc)[8]);
    (*acc)[9] = fma(x, w[wi + 9u], (*acc)[9]);
    (*acc)[10] = fma(x, w[wi + 10u], (*acc)[10]);
    (*acc)[11] = fma(x, w[wi + 11u], (*acc)[11]);
    (*acc)[12] = fma(x, w[wi + 12u], (*acc)[12]);
    (*acc)[13] = fma(x, w[wi + 13u], (*acc)[13]);
    (*acc)[14] = fma(x, w[wi + 14u], (*acc)[14]);
    (*acc)[15] = fma(x, w[wi + 15u], (*acc)[15]);
    (*acc)[16] = fma(x, w[wi + 16u], (*acc)[16]);
    (*acc)[17] = fma(x, w[wi + 17u], (*acc)[17]);
    (*acc)[18] = fma(x, w[wi + 18u], (*acc)[18]);
    (*acc)[19] = fma(x, w[wi + 19u], (*acc)[19]);
    (*acc)[20] = fma(x, w[wi + 20u], (*acc)[20]);
    (*acc)[21] = fma(x, w[wi + 21u], (*acc)[21]);
    (*acc)[22] = fma(x, w[wi + 22u], (*acc)[22]);
    (*acc)[23] = fma(x, w[wi + 23u], (*acc)[23]);
    (*acc)[24] = fma(x, w[wi + 24u], (*acc)[24]);
    (*acc)[25] = fma(x, w[wi + 25u], (*acc)[25]);
    (*acc)[26] = fma(x, w[wi + 26u], (*acc)[26]);
    (*acc)[27] = fma(x, w[wi + 27u], (*acc)[27]);
    (*acc)[28] = fma(x, w[wi + 28u], (*acc)[28]);
    (*acc)[29] = fma(x, w[wi + 29u], (*acc)[29]);
    (*acc)[30] = fma(x, w[wi + 30u], (*acc)[30]);
    (*acc)[31] = fma(x, w[wi + 31u], (*acc)[31]);
}

fn store(n: u32, v: vec4<f32>, m: u32) {
    if (n >= p.cout) {
        return;
    }
    let o = p.out_base + m * p.out_stride + n;
    var y = v.x + v.y + v.z + v.w;
    if ((p.flags & ACCUMULATE) != 0u) {
        y += dst[o];
    }
    if ((p.flags & EPILOGUE) != 0u) {
        let c = p.ch_base + n;
        let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
        y = activate(y + channel[c], p.act, alpha);
    }
    dst[o] = y;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let m = flat_workgroup(wg, nwg) * 64u + lane;
    if (m >= p.rows) {
        return;
    }
    var acc: array<vec4<f32>, 32>;
    let row = p.x_base + m * p.x_stride;
    let full = p.k / 4u;
    var wi = p.w_base;
    for (var k4 = 0u; k4 < full; k4++) {
        mac(&acc, load_run(row + 4u * k4), wi);
        wi += 32u;
    }
    let rest = p.k % 4u;
    if (rest != 0u) {
        // The last features of the row; what follows it is not read into the sum.
        let keep = vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(rest);
        mac(&acc, select(vec4<f32>(0.0), load_run(row + 4u * full), keep), wi);
    }
    store(0u, acc[0], m);
    store(1u, acc[1], m);
    store(2u, acc[2], m);
    store(3u, acc[3], m);
    store(4u, acc[4], m);
    store(5u, acc[5], m);
    store(6u, acc[6], m);
    store(7u, acc[7], m);
    store(8u, acc[8], m);
    store(9u, acc[9], m);
    store(10u, acc[10], m);
    store(11u, acc[11], m);
    store(12u, acc[12], m);
    store(13u, acc[13], m);
    store(14u, acc[14], m);
    store(15u, acc[15], m);
    store(16u, acc[16], m);
    store(17u, acc[17], m);
    store(18u, acc[18], m);
    store(19u, acc[19], m);
    store(20u, acc[20], m);
    store(21u, acc[21], m);
    store(22u, acc[22], m);
    store(23u, acc[23], m);
    store(24u, acc[24], m);
    store(25u, acc[25], m);
    store(26u, acc[26], m);
    store(27u, acc[27], m);
    store(28u, acc[28], m);
    store(29u, acc[29], m);
    store(30u, acc[30], m);
    store(31u, acc[31], m);
}
