// Direct 2-D convolution with fused epilogue. Each lane computes 4 output pixels of
// one row (a "segment") for the 32 output channels of the dispatch; the weights of
// those channels come from a 64 KiB uniform-buffer window laid out [ci][tap][32]
// (see `group_weights` in src/kernels/conv2d.rs).
//
// Why this shape: on CPU drivers a storage-buffer load costs as much as ~50 FMAs
// while uniform-buffer loads are nearly free, so every input load (a vec4 of four
// pixels) feeds 128 FMAs. On GPUs the weights are a broadcast constant read.
//
// Interior segments (mode 0) read whole runs of the input row, never crossing the
// left or right edge: one or two vec4 loads (three at stride 2). Border segments
// (mode 1) map every pixel through the padding (zeros, circular, reflect) with
// scalar loads; they are a few columns per row, dispatched separately so the two
// paths never diverge inside a SIMD group. Rows are padded by index arithmetic in
// both modes. Input channels beyond one window are reduced in several passes that
// accumulate into dst; only the last pass applies the epilogue.

struct Params {
    in_base: u32,    // element offset of this pass's first input channel in `src`
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    cin: u32,        // input channels reduced by this pass
    out_base: u32,   // element offset of this dispatch's first output channel in `dst`
    out_w: u32,
    out_plane: u32,
    cout: u32,       // channels [co_first, cout) of the 32 are written
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
    border: u32,     // 0: interior segments, 1: border segments
    // Columns covered: segments of 4 from col_a (seg_a of them), then from col_b
    // (seg_b of them); a border pixel at or past `col_end` of its range is skipped.
    col_a: u32,
    seg_a: u32,
    end_a: u32,
    col_b: u32,
    seg_b: u32,
    end_b: u32,
    rows: u32,       // output rows
    w_base: u32,     // vec4 offset of this pass's weights in `w`
    ch_base: u32,    // index of this dispatch's first output channel in `channel`
    alpha_base: u32, // offset of the PReLU slopes in `channel` (0 without them)
    res_base: u32,   // element offset of the residual's first channel in `residual`
    flags: u32,
    act: u32,
    elu_alpha: f32,
    co_first: u32,   // first of the 32 channels written (large planes split a group)
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const ACCUMULATE: u32 = 1u;   // add what dst holds (split-K passes after the first)
const EPILOGUE: u32 = 2u;     // bias, residual, activation (last pass only)
const RESIDUAL: u32 = 4u;     // add `residual` before the activation (ResNet blocks)

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> w: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> channel: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

// acc[j] holds output channel j for the lane's four pixels.
fn mac(acc: ptr<function, array<vec4<f32>, 32>>, x: vec4<f32>, wi: u32) {
    let w0 = w[wi];
    let w1 = w[wi + 1u];
    let w2 = w[wi + 2u];
    let w3 = w[wi + 3u];
    let w4 = w[wi + 4u];
    let w5 = w[wi + 5u];
    let w6 = w[wi + 6u];
    let w7 = w[wi + 7u];
    (*acc)[0] = fma(x, vec4<f32>(w0.x), (*acc)[0]);
    (*acc)[1] = fma(x, vec4<f32>(w0.y), (*acc)[1]);
    (*acc)[2] = fma(x, vec4<f32>(w0.z), (*acc)[2]);
    (*acc)[3] = fma(x, vec4<f32>(w0.w), (*acc)[3]);
    (*acc)[4] = fma(x, vec4<f32>(w1.x), (*acc)[4]);
    (*acc)[5] = fma(x, vec4<f32>(w1.y), (*acc)[5]);
    (*acc)[6] = fma(x, vec4<f32>(w1.z), (*acc)[6]);
    (*acc)[7] = fma(x, vec4<f32>(w1.w), (*acc)[7]);
    (*acc)[8] = fma(x, vec4<f32>(w2.x), (*acc)[8]);
    (*acc)[9] = fma(x, vec4<f32>(w2.y), (*acc)[9]);
    (*acc)[10] = fma(x, vec4<f32>(w2.z), (*acc)[10]);
    (*acc)[11] = fma(x, vec4<f32>(w2.w), (*acc)[11]);
    (*acc)[12] = fma(x, vec4<f32>(w3.x), (*acc)[12]);
    (*acc)[13] = fma(x, vec4<f32>(w3.y), (*acc)[13]);
    (*acc)[14] = fma(x, vec4<f32>(w3.z), (*acc)[14]);
    (*acc)[15] = fma(x, vec4<f32>(w3.w), (*acc)[15]);
    (*acc)[16] = fma(x, vec4<f32>(w4.x), (*acc)[16]);
    (*acc)[17] = fma(x, vec4<f32>(w4.y), (*acc)[17]);
    (*acc)[18] = fma(x, vec4<f32>(w4.z), (*acc)[18]);
    (*acc)[19] = fma(x, vec4<f32>(w4.w), (*acc)[19]);
    (*acc)[20] = fma(x, vec4<f32>(w5.x), (*acc)[20]);
    (*acc)[21] = fma(x, vec4<f32>(w5.y), (*acc)[21]);
    (*acc)[22] = fma(x, vec4<f32>(w5.z), (*acc)[22]);
    (*acc)[23] = fma(x, vec4<f32>(w5.w), (*acc)[23]);
    (*acc)[24] = fma(x, vec4<f32>(w6.x), (*acc)[24]);
    (*acc)[25] = fma(x, vec4<f32>(w6.y), (*acc)[25]);
    (*acc)[26] = fma(x, vec4<f32>(w6.z), (*acc)[26]);
    (*acc)[27] = fma(x, vec4<f32>(w6.w), (*acc)[27]);
    (*acc)[28] = fma(x, vec4<f32>(w7.x), (*acc)[28]);
    (*acc)[29] = fma(x, vec4<f32>(w7.y), (*acc)[29]);
    (*acc)[30] = fma(x, vec4<f32>(w7.z), (*acc)[30]);
    (*acc)[31] = fma(x, vec4<f32>(w7.w), (*acc)[31]);
}

// The four padded columns `ix` of a row; invalid ones read as zero.
fn border_run(row_base: u32, ix: vec4<i32>, valid: vec4<bool>) -> vec4<f32> {
    var v = vec4<f32>(0.0);
    if (valid.x) { v.x = load_one(row_base + u32(ix.x)); }
    if (valid.y) { v.y = load_one(row_base + u32(ix.y)); }
    if (valid.z) { v.z = load_one(row_base + u32(ix.z)); }
    if (valid.w) { v.w = load_one(row_base + u32(ix.w)); }
    return v;
}

fn store(co: u32, v: vec4<f32>, q: vec4<u32>, live: vec4<bool>) {
    if (co < p.co_first || co >= p.cout) {
        return;
    }
    let c = p.ch_base + co;
    let plane_offset = (co - p.co_first) * p.out_plane;
    let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
    for (var i = 0u; i < 4u; i++) {
        if (!live[i]) {
            continue;
        }
        let o = p.out_base + plane_offset + q[i];
        var y = v[i];
        if ((p.flags & ACCUMULATE) != 0u) {
            y += dst[o];
        }
        if ((p.flags & EPILOGUE) != 0u) {
            y += channel[c];
            if ((p.flags & RESIDUAL) != 0u) {
                y += residual[p.res_base + plane_offset + q[i]];
            }
            y = activate(y, p.act, alpha);
        }
        dst[o] = y;
    }
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let segs = p.seg_a + p.seg_b;
    let g = flat_workgroup(wg, nwg) * 64u + lane;
    if (g >= segs * p.rows) {
        return;
    }
    let oy = g / segs;
    let s = g % segs;
    let in_a = s < p.seg_a;
    let ox0 = select(p.col_b + (s - p.seg_a) * 4u, p.col_a + s * 4u, in_a);
    let col_end = select(p.end_b, p.end_a, in_a);
    let ox = vec4<u32>(ox0) + vec4<u32>(0u, 1u, 2u, 3u);
    let live = ox < vec4<u32>(col_end);
    let ix0 = vec4<i32>(ox * p.stride_w) - vec4<i32>(p.pad_w);
    var acc: array<vec4<f32>, 32>;
    // Per kernel row, one flat loop over (ci, kx) with incremental addresses: loops
    // and branches cost mask bookkeeping per iteration on SIMD-on-CPU drivers, so the
    // three column paths are separate straight-line loops.
    let steps = p.cin * p.k_w;
    // Address steps when kx wraps to the next input channel.
    let e_wrap = p.in_plane - (p.k_w - 1u);
    let w_wrap = 8u * (p.k_h - 1u) * p.k_w + 8u;
    for (var ky = 0u; ky < p.k_h; ky++) {
        let iy = pad_index(i32(oy * p.stride_h + ky) - p.pad_h, i32(p.in_h), p.mode_h);
        if (iy < 0) {
            continue;
        }
        var e = p.in_base + u32(iy) * p.in_w;
        var wi = p.w_base + 8u * ky * p.k_w;
        var kx = 0u;
        if (p.border == 0u && p.stride_w == 1u) {
            e += u32(ix0.x);
            for (var t = 0u; t < steps; t++) {
                mac(&acc, load_run(e), wi);
                kx += 1u;
                let wrap = kx == p.k_w;
                e += select(1u, e_wrap, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        } else if (p.border == 0u) {
            e += u32(ix0.x);
            for (var t = 0u; t < steps; t++) {
                mac(&acc, load_run_stride2(e), wi);
                kx += 1u;
                let wrap = kx == p.k_w;
                e += select(1u, e_wrap, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        } else {
            let n = i32(p.in_w);
            for (var t = 0u; t < steps; t++) {
                let raw = ix0 + vec4<i32>(i32(kx));
                let ix = vec4<i32>(
                    pad_index(raw.x, n, p.mode_w),
                    pad_index(raw.y, n, p.mode_w),
                    pad_index(raw.z, n, p.mode_w),
                    pad_index(raw.w, n, p.mode_w),
                );
                mac(&acc, border_run(e, ix, (ix >= vec4<i32>(0)) & live), wi);
                kx += 1u;
                let wrap = kx == p.k_w;
                e += select(0u, p.in_plane, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        }
    }
    let q = vec4<u32>(oy * p.out_w) + ox;
    store(0u, acc[0], q, live);
    store(1u, acc[1], q, live);
    store(2u, acc[2], q, live);
    store(3u, acc[3], q, live);
    store(4u, acc[4], q, live);
    store(5u, acc[5], q, live);
    store(6u, acc[6], q, live);
    store(7u, acc[7], q, live);
    store(8u, acc[8], q, live);
    store(9u, acc[9], q, live);
    store(10u, acc[10], q, live);
    store(11u, acc[11], q, live);
    store(12u, acc[12], q, live);
    store(13u, acc[13], q, live);
    store(14u, acc[14], q, live);
    store(15u, acc[15], q, live);
    store(16u, acc[16], q, live);
    store(17u, acc[17], q, live);
    store(18u, acc[18], q, live);
    store(19u, acc[19], q, live);
    store(20u, acc[20], q, live);
    store(21u, acc[21], q, live);
    store(22u, acc[22], q, live);
    store(23u, acc[23], q, live);
    store(24u, acc[24], q, live);
    store(25u, acc[25], q, live);
    store(26u, acc[26], q, live);
    store(27u, acc[27], q, live);
    store(28u, acc[28], q, live);
    store(29u, acc[29], q, live);
    store(30u, acc[30], q, live);
    store(31u, acc[31], q, live);
}
