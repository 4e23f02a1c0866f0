// The gpu tier's convolution (also linear layers and products of two activations, as
// 1x1 convolutions over rows): an implicit GEMM per workgroup of 128 threads over a
// tile of 64 output channels (a pair of 32-channel groups: workgroup z is part x pairs
// + pair) x 64 output pixels. The reduction (kernel row, input channel, kernel column) runs in
// steps of 8, double-buffered through workgroup memory: while a step is multiplied, the
// next one's values are already loaded into registers, and one barrier per step
// suffices. Each step stages 8 rows of the two groups' weights (their layout is
// [ci][tap][32], `group_weights`: 16 lanes read a row's 16 vec4s, two runs of 128
// contiguous bytes, one per group) and 8 x 64 input values gathered through the padding
// (zeros, circular, reflect) by index arithmetic, each lane 4 neighbouring pixels and
// neighbouring lanes the next 4 (one vec4 load for 1x1 kernels, `INPUT_QUADS`). Each
// thread keeps 8 channels x 4 pixels in registers; the 16 lanes of a channel octet
// store 64 consecutive pixels (the rows layout: `store_rows`). Params, bindings and
// the epilogue: conv2d_params.wgsl.
//
// A split reduction (split.rs, `Split`; layers with too few tiles to fill a GPU) runs
// its parts side by side: workgroup z is part * channel-group pairs + pair, each part
// reducing `k_part` indices and storing its raw sums `part_stride` elements after the
// previous part's (conv2d_split_sum.wgsl adds them).
//
// The pass's output pixels are its `rows` rows of `cols.end_a` columns, written at row
// pitch `out_w` (twice the width for one row parity of an upsampled-rows convolution).

const TILE_PX: u32 = 64u;
const TILE_K: u32 = 8u;

// Two buffers of one step each: [k][16 channel quads] and [k][16 pixel quads]. Every
// element is written whole by one thread: a component written alone would race with
// its neighbours' (WGSL lets such a write touch the whole vector).
var<workgroup> weights_tile: array<vec4<f32>, 256>;
var<workgroup> input_tile: array<vec4<f32>, 256>;

// One step's values as one thread stages them: a weight quad and 4 input values.
struct Stage {
    weights: vec4<f32>,
    inputs: vec4<f32>,
}

// The staged values of reduction index `k` (this thread's row of the step) for its
// weight quad and its 4 pixels, whose first input row and column (before the kernel
// offset) are `iy0`, `ix0`; zeros past the part's reduction (`k_end`), the pass's
// channels (`w_live`) and its pixels (`live`).
fn stage(k: u32, k_end: u32, w_at: u32, w_live: bool, iy0: vec4<i32>, ix0: vec4<i32>,
         live: vec4<bool>, q0: u32) -> Stage {
    var s = Stage(vec4<f32>(0.0), vec4<f32>(0.0));
    if (k >= k_end) {
        return s;
    }
    // Reduction index k runs over (kernel row, input channel, kernel column), the
    // cpu tier's order, so that both tiers round alike.
    let ky = k / (p.cin * p.win.k_w);
    let ci = (k / p.win.k_w) % p.cin;
    let kx = k % p.win.k_w;
    if (w_live) {
        s.weights = w[w_at + (ci * p.win.k_h * p.win.k_w + ky * p.win.k_w + kx) * 8u];
    }
    let plane = p.in_base + ci * p.in_plane;
    if ((p.flags & INPUT_QUADS) != 0u && all(live)) {
        s.inputs = src[(plane + q0) / 4u];
        return s;
    }
    for (var j = 0u; j < 4u; j++) {
        if (live[j]) {
            let iy = pad_index(iy0[j] + i32(ky), i32(p.in_h), p.win.mode_h);
            let ix = pad_index(ix0[j] + i32(kx), i32(p.in_w), p.win.mode_w);
            if (iy >= 0 && ix >= 0) {
                s.inputs[j] = load_one(plane + u32(iy) * p.in_w + u32(ix));
            }
        }
    }
    return s;
}

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) t: u32) {
    let width = p.cols.end_a;
    let pixels = p.rows * width;
    let tile = flat_workgroup(wg, nwg) * TILE_PX;
    let pairs = (p.cout + 63u) / 64u;
    let pair = wg.z % pairs;
    let part = wg.z / pairs;
    let k_begin = part * p.k_part;
    let k_end = min(k_begin + p.k_part, p.cin * p.win.k_h * p.win.k_w);
    // What this thread stages: row t / 16 of each step; weight quad t % 16 (of group
    // 2 pair, then 2 pair + 1), and pixel quad t % 16 of the tile.
    let stage_k = t / 16u;
    let lane = t % 16u;
    let group = 2u * pair + lane / 8u;
    let w_live = group * 32u < p.cout;
    let w_at = p.w_base + group * p.w_group_stride + lane % 8u;
    let q = vec4<u32>(tile + 4u * lane) + vec4<u32>(0u, 1u, 2u, 3u);
    let live = q < vec4<u32>(pixels);
    let iy0 = vec4<i32>((q / width) * p.win.stride_h) - p.win.pad_h;
    let ix0 = vec4<i32>((q % width) * p.win.stride_w) - p.win.pad_w;
    // What it computes: channels 8 * (t / 16) .. + 8 of the tile, pixels 4 * (t % 16) ..
    let octet = t / 16u;
    let px_quad = t % 16u;
    var acc = array<vec4<f32>, 8>();
    var next = stage(k_begin + stage_k, k_end, w_at, w_live, iy0, ix0, live, q.x);
    var buf = 0u;
    for (var k0 = k_begin; k0 < k_end; k0 += TILE_K) {
        let row = buf + stage_k * 16u;
        weights_tile[row + lane] = next.weights;
        input_tile[row + lane] = next.inputs;
        workgroupBarrier();
        next = stage(k0 + TILE_K + stage_k, k_end, w_at, w_live, iy0, ix0, live, q.x);
        for (var k = 0u; k < TILE_K; k++) {
            let at = buf + k * 16u;
            let a0 = weights_tile[at + 2u * octet];
            let a1 = weights_tile[at + 2u * octet + 1u];
            let b = input_tile[at + px_quad];
            acc[0] = fma(b, vec4<f32>(a0.x), acc[0]);
            acc[1] = fma(b, vec4<f32>(a0.y), acc[1]);
            acc[2] = fma(b, vec4<f32>(a0.z), acc[2]);
            acc[3] = fma(b, vec4<f32>(a0.w), acc[3]);
            acc[4] = fma(b, vec4<f32>(a1.x), acc[4]);
            acc[5] = fma(b, vec4<f32>(a1.y), acc[5]);
            acc[6] = fma(b, vec4<f32>(a1.z), acc[6]);
            acc[7] = fma(b, vec4<f32>(a1.w), acc[7]);
        }
        buf = 128u - buf;
    }
    if (p.out_sq != 1u) {
        store_rows(acc, tile, pixels, pair, octet, px_quad, t);
        return;
    }
    for (var j = 0u; j < 8u; j++) {
        let co = pair * 64u + 8u * octet + j;
        if (co < p.co_first || co >= p.cout) {
            continue;
        }
        let c = p.ch_base + co;
        let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
        for (var i = 0u; i < 4u; i++) {
            let q = tile + 4u * px_quad + i;
            if (q < pixels) {
                // A part's sums lie part_stride further (out_sq is 1 for them).
                let at = (q / width) * p.out_w + q % width + part * p.part_stride;
                store_one(co, c, alpha, acc[j][i], at);
            }
        }
    }
}

// A tile of the rows layout (`out_sq` = channels: linear layers, matrix products),
// where a thread's pixels lie a row of channels apart: stored through workgroup memory
// (both tiles, free after the reduction) half by half, 32 channels x 64 pixels at a
// time as [pixel][channel quad], so that 8 neighbouring lanes store one pixel's 32
// channels, 128 contiguous bytes over their 4 stores, where each lane would store 32
// scattered values. Pixel x's quads are kept in the order quad ^ (x / 4 % 8), so that
// the 16 lanes of an octet, 4 pixels apart, write 8 different quads of their rows
// rather than 16 writes 512 bytes apart, on one bank.
fn store_rows(acc: array<vec4<f32>, 8>, tile: u32, pixels: u32, pair: u32, octet: u32,
              px_quad: u32, t: u32) {
    for (var half = 0u; half < 2u; half++) {
        workgroupBarrier();
        if (octet / 4u == half) {
            for (var i = 0u; i < 4u; i++) {
                let row = (4u * px_quad + i) * 8u;
                let quad = (octet % 4u) * 2u;
                put_quad(row + (quad ^ (px_quad % 8u)),
                         vec4<f32>(acc[0][i], acc[1][i], acc[2][i], acc[3][i]));
                put_quad(row + ((quad + 1u) ^ (px_quad % 8u)),
                         vec4<f32>(acc[4][i], acc[5][i], acc[6][i], acc[7][i]));
            }
        }
        workgroupBarrier();
        for (var r = 0u; r < 4u; r++) {
            let e = t + 128u * r;
            let q = tile + e / 8u;
            if (q >= pixels) {
                continue;
            }
            let v = get_quad(e);
            let quad = (e % 8u) ^ (e / 32u % 8u);
            for (var j = 0u; j < 4u; j++) {
                let co = pair * 64u + half * 32u + quad * 4u + j;
                if (co >= p.co_first && co < p.cout) {
                    let c = p.ch_base + co;
                    let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
                    store_one(co, c, alpha, v[j], q);
                }
            }
        }
    }
}

// Quad `i` of the 512 of both workgroup tiles.
fn put_quad(i: u32, v: vec4<f32>) {
    if (i < 256u) {
        weights_tile[i] = v;
    } else {
        input_tile[i - 256u] = v;
    }
}

fn get_quad(i: u32) -> vec4<f32> {
    if (i < 256u) {
        return weights_tile[i];
    }
    return input_tile[i - 256u];
}
