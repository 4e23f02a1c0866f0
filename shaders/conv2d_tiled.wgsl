// The gpu tier's convolution (also linear layers and products of two activations, as
// 1x1 convolutions over rows): an implicit GEMM per workgroup of 128 threads over a
// tile of 32 output channels (one channel group, workgroup z) x 64 output pixels. The
// reduction (kernel row, input channel, kernel column) runs in steps of 16, each staged
// through workgroup memory: the step's weights, 16 runs of 32 floats, each read
// coalesced (their layout is [ci][tap][32], `group_weights`), and its 16 x 64 input values
// gathered through the padding (zeros, circular, reflect) by index arithmetic. Each
// thread then keeps 4 channels x 4 pixels in registers: a few outputs per thread, within
// any GPU's register file. Params, bindings and the epilogue: conv2d_params.wgsl.
//
// The pass's output pixels are its `rows` rows of `cols.end_a` columns, written at row
// pitch `out_w` (twice the width for one row parity of an upsampled-rows convolution).

const TILE_PX: u32 = 64u;
const TILE_K: u32 = 16u;

var<workgroup> weights_tile: array<vec4<f32>, 128>; // [k][8 channel quads]
var<workgroup> input_tile: array<f32, 1024>;        // [k][64 pixels]

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) t: u32) {
    let width = p.cols.end_a;
    let pixels = p.rows * width;
    let tile = flat_workgroup(wg, nwg) * TILE_PX;
    let taps = p.win.k_h * p.win.k_w;
    let k_total = p.cin * taps;
    let w_first = p.w_base + wg.z * p.w_group_stride;
    // What this thread stages: weight quad t of the step, and 8 input values of row
    // t / 8 of the step, pixels (t % 8) * 8 ..
    let stage_k = t / 8u;
    let stage_px = (t % 8u) * 8u;
    // What it computes: channels 4 * (t % 8) .., pixels 4 * (t / 8) ..
    let quad = t % 8u;
    let px = 4u * (t / 8u);
    var acc = array<vec4<f32>, 4>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var k0 = 0u; k0 < k_total; k0 += TILE_K) {
        // Reduction index k runs over (kernel row, input channel, kernel column), the
        // cpu tier's order, so that both tiers round alike.
        let kw = k0 + stage_k;
        let ky = kw / (p.cin * p.win.k_w);
        let ci = (kw / p.win.k_w) % p.cin;
        let kx = kw % p.win.k_w;
        var wv = vec4<f32>(0.0);
        if (kw < k_total) {
            wv = w[w_first + (ci * taps + ky * p.win.k_w + kx) * 8u + quad];
        }
        weights_tile[t] = wv;
        for (var j = 0u; j < 8u; j++) {
            let q = tile + stage_px + j;
            var v = 0.0;
            if (kw < k_total && q < pixels) {
                let oy = q / width;
                let ox = q % width;
                let iy = pad_index(i32(oy * p.win.stride_h + ky) - p.win.pad_h, i32(p.in_h), p.win.mode_h);
                let ix = pad_index(i32(ox * p.win.stride_w + kx) - p.win.pad_w, i32(p.in_w), p.win.mode_w);
                if (iy >= 0 && ix >= 0) {
                    v = load_one(p.in_base + ci * p.in_plane + u32(iy) * p.in_w + u32(ix));
                }
            }
            input_tile[stage_k * TILE_PX + stage_px + j] = v;
        }
        workgroupBarrier();
        for (var k = 0u; k < TILE_K; k++) {
            let a = weights_tile[k * 8u + quad];
            let base = k * TILE_PX + px;
            let b = vec4<f32>(input_tile[base], input_tile[base + 1u], input_tile[base + 2u], input_tile[base + 3u]);
            acc[0] = fma(b, vec4<f32>(a.x), acc[0]);
            acc[1] = fma(b, vec4<f32>(a.y), acc[1]);
            acc[2] = fma(b, vec4<f32>(a.z), acc[2]);
            acc[3] = fma(b, vec4<f32>(a.w), acc[3]);
        }
        workgroupBarrier();
    }
    for (var j = 0u; j < 4u; j++) {
        let co = wg.z * 32u + 4u * quad + j;
        if (co < p.co_first || co >= p.cout) {
            continue;
        }
        let c = p.ch_base + co;
        let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
        for (var i = 0u; i < 4u; i++) {
            let q = tile + px + i;
            if (q < pixels) {
                store_one(co, c, alpha, acc[j][i], (q / width) * p.out_w + q % width);
            }
        }
    }
}
