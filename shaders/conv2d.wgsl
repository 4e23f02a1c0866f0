// Direct 2-D convolution with fused epilogue; also linear layers (a 1x1 convolution
// over rows, output written with row strides). Each lane computes 8 consecutive
// output pixels of one row (a "segment", two vec4s) for the 32 output channels of
// each of GROUPS_PER_LANE (1, 2 or 4: a prelude's constant) consecutive channel
// groups from its workgroup's z; their weights are laid out [group][ci][tap][32] (see
// `group_weights` in src/kernels/conv2d/weights.rs). Where LANE_CHANNELS (the other
// prelude constant) is 8, a lane computes only its group's first 8 channels: blocks
// of 1-8 channels (DPC's head, 8 -> 1) then skip 24 channels' FMAs.
//
// Why this shape: on CPU drivers (llvmpipe) a storage-buffer load costs as much as
// dozens of FMAs, whatever its width, and loops and branches cost mask bookkeeping
// per iteration. So each run of 8 input pixels (2-3 vec4 loads) feeds 256 FMAs per
// channel group, the 32 weights of a step are loaded once per subgroup and broadcast
// (where subgroups exist), and each column path is one straight-line loop. Four groups
// a lane feed each input load to 1024 FMAs: on llvmpipe their accumulators spill to
// the stack, which costs little beside the loads (a 3x3 convolution over 256
// channels: 1412 ms with one group, 742 with two, 467 with four, 635 with eight; see
// docs/kernels.md). On GPUs the weights are the same address for every lane: a
// broadcast read.
//
// Interior segments (border == 0) read whole runs of the input row, never crossing
// the left or right edge: for 3-wide kernels at stride 1, four vec4 loads per input
// channel and kernel row serve all three taps, and at stride 2 six serve up to seven
// taps (a 7x7 stem: 345 -> 220 ms).
// Border segments (border == 1) map every pixel through the padding (zeros, circular,
// reflect) with scalar loads; they are a few columns per row, dispatched separately
// so the two paths never diverge inside a SIMD group.
// Rows are padded by index arithmetic in both. Input channels beyond one window are
// reduced in passes that accumulate into dst; only the last applies the epilogue.

// Params, the flags, the bindings and the epilogue (`store_one`): conv2d_params.wgsl.

// lo[j] and hi[j] hold output channel j for pixels 0-3 and 4-7 of the segment.
fn mac(lo: ptr<function, array<vec4<f32>, 32>>, hi: ptr<function, array<vec4<f32>, 32>>,
       a: vec4<f32>, b: vec4<f32>, ws: array<vec4<f32>, 8>) {
    let w0 = ws[0];
    let w1 = ws[1];
    let w2 = ws[2];
    let w3 = ws[3];
    let w4 = ws[4];
    let w5 = ws[5];
    let w6 = ws[6];
    let w7 = ws[7];
    (*lo)[0] = fma(a, vec4<f32>(w0.x), (*lo)[0]);
    (*hi)[0] = fma(b, vec4<f32>(w0.x), (*hi)[0]);
    (*lo)[1] = fma(a, vec4<f32>(w0.y), (*lo)[1]);
    (*hi)[1] = fma(b, vec4<f32>(w0.y), (*hi)[1]);
    (*lo)[2] = fma(a, vec4<f32>(w0.z), (*lo)[2]);
    (*hi)[2] = fma(b, vec4<f32>(w0.z), (*hi)[2]);
    (*lo)[3] = fma(a, vec4<f32>(w0.w), (*lo)[3]);
    (*hi)[3] = fma(b, vec4<f32>(w0.w), (*hi)[3]);
    (*lo)[4] = fma(a, vec4<f32>(w1.x), (*lo)[4]);
    (*hi)[4] = fma(b, vec4<f32>(w1.x), (*hi)[4]);
    (*lo)[5] = fma(a, vec4<f32>(w1.y), (*lo)[5]);
    (*hi)[5] = fma(b, vec4<f32>(w1.y), (*hi)[5]);
    (*lo)[6] = fma(a, vec4<f32>(w1.z), (*lo)[6]);
    (*hi)[6] = fma(b, vec4<f32>(w1.z), (*hi)[6]);
    (*lo)[7] = fma(a, vec4<f32>(w1.w), (*lo)[7]);
    (*hi)[7] = fma(b, vec4<f32>(w1.w), (*hi)[7]);
    if (LANE_CHANNELS == 8u) {
        return;
    }
    (*lo)[8] = fma(a, vec4<f32>(w2.x), (*lo)[8]);
    (*hi)[8] = fma(b, vec4<f32>(w2.x), (*hi)[8]);
    (*lo)[9] = fma(a, vec4<f32>(w2.y), (*lo)[9]);
    (*hi)[9] = fma(b, vec4<f32>(w2.y), (*hi)[9]);
    (*lo)[10] = fma(a, vec4<f32>(w2.z), (*lo)[10]);
    (*hi)[10] = fma(b, vec4<f32>(w2.z), (*hi)[10]);
    (*lo)[11] = fma(a, vec4<f32>(w2.w), (*lo)[11]);
    (*hi)[11] = fma(b, vec4<f32>(w2.w), (*hi)[11]);
    (*lo)[12] = fma(a, vec4<f32>(w3.x), (*lo)[12]);
    (*hi)[12] = fma(b, vec4<f32>(w3.x), (*hi)[12]);
    (*lo)[13] = fma(a, vec4<f32>(w3.y), (*lo)[13]);
    (*hi)[13] = fma(b, vec4<f32>(w3.y), (*hi)[13]);
    (*lo)[14] = fma(a, vec4<f32>(w3.z), (*lo)[14]);
    (*hi)[14] = fma(b, vec4<f32>(w3.z), (*hi)[14]);
    (*lo)[15] = fma(a, vec4<f32>(w3.w), (*lo)[15]);
    (*hi)[15] = fma(b, vec4<f32>(w3.w), (*hi)[15]);
    (*lo)[16] = fma(a, vec4<f32>(w4.x), (*lo)[16]);
    (*hi)[16] = fma(b, vec4<f32>(w4.x), (*hi)[16]);
    (*lo)[17] = fma(a, vec4<f32>(w4.y), (*lo)[17]);
    (*hi)[17] = fma(b, vec4<f32>(w4.y), (*hi)[17]);
    (*lo)[18] = fma(a, vec4<f32>(w4.z), (*lo)[18]);
    (*hi)[18] = fma(b, vec4<f32>(w4.z), (*hi)[18]);
    (*lo)[19] = fma(a, vec4<f32>(w4.w), (*lo)[19]);
    (*hi)[19] = fma(b, vec4<f32>(w4.w), (*hi)[19]);
    (*lo)[20] = fma(a, vec4<f32>(w5.x), (*lo)[20]);
    (*hi)[20] = fma(b, vec4<f32>(w5.x), (*hi)[20]);
    (*lo)[21] = fma(a, vec4<f32>(w5.y), (*lo)[21]);
    (*hi)[21] = fma(b, vec4<f32>(w5.y), (*hi)[21]);
    (*lo)[22] = fma(a, vec4<f32>(w5.z), (*lo)[22]);
    (*hi)[22] = fma(b, vec4<f32>(w5.z), (*hi)[22]);
    (*lo)[23] = fma(a, vec4<f32>(w5.w), (*lo)[23]);
    (*hi)[23] = fma(b, vec4<f32>(w5.w), (*hi)[23]);
    (*lo)[24] = fma(a, vec4<f32>(w6.x), (*lo)[24]);
    (*hi)[24] = fma(b, vec4<f32>(w6.x), (*hi)[24]);
    (*lo)[25] = fma(a, vec4<f32>(w6.y), (*lo)[25]);
    (*hi)[25] = fma(b, vec4<f32>(w6.y), (*hi)[25]);
    (*lo)[26] = fma(a, vec4<f32>(w6.z), (*lo)[26]);
    (*hi)[26] = fma(b, vec4<f32>(w6.z), (*hi)[26]);
    (*lo)[27] = fma(a, vec4<f32>(w6.w), (*lo)[27]);
    (*hi)[27] = fma(b, vec4<f32>(w6.w), (*hi)[27]);
    (*lo)[28] = fma(a, vec4<f32>(w7.x), (*lo)[28]);
    (*hi)[28] = fma(b, vec4<f32>(w7.x), (*hi)[28]);
    (*lo)[29] = fma(a, vec4<f32>(w7.y), (*lo)[29]);
    (*hi)[29] = fma(b, vec4<f32>(w7.y), (*hi)[29]);
    (*lo)[30] = fma(a, vec4<f32>(w7.z), (*lo)[30]);
    (*hi)[30] = fma(b, vec4<f32>(w7.z), (*hi)[30]);
    (*lo)[31] = fma(a, vec4<f32>(w7.w), (*lo)[31]);
    (*hi)[31] = fma(b, vec4<f32>(w7.w), (*hi)[31]);
}

// One step for each of the lane's channel groups (group k's weights are w_group_stride
// vec4s after group k-1's).
fn mac_groups(lo0: ptr<function, array<vec4<f32>, 32>>, hi0: ptr<function, array<vec4<f32>, 32>>,
              lo1: ptr<function, array<vec4<f32>, 32>>, hi1: ptr<function, array<vec4<f32>, 32>>,
              lo2: ptr<function, array<vec4<f32>, 32>>, hi2: ptr<function, array<vec4<f32>, 32>>,
              lo3: ptr<function, array<vec4<f32>, 32>>, hi3: ptr<function, array<vec4<f32>, 32>>,
              a: vec4<f32>, b: vec4<f32>, wi: u32, sid: u32) {
    mac(lo0, hi0, a, b, load_weights(wi, sid));
    if (GROUPS_PER_LANE >= 2u) {
        mac(lo1, hi1, a, b, load_weights(wi + p.w_group_stride, sid));
    }
    if (GROUPS_PER_LANE == 4u) {
        mac(lo2, hi2, a, b, load_weights(wi + 2u * p.w_group_stride, sid));
        mac(lo3, hi3, a, b, load_weights(wi + 3u * p.w_group_stride, sid));
    }
}

fn zero_unless(v: vec4<f32>, keep: bool) -> vec4<f32> {
    return select(vec4<f32>(0.0), v, keep);
}

fn store(co: u32, lo: vec4<f32>, hi: vec4<f32>, q: u32, live_from: u32, live: u32) {
    if (co < p.co_first || co >= p.cout) {
        return;
    }
    let c = p.ch_base + co;
    let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
    for (var i = live_from; i < live; i++) {
        store_one(co, c, alpha, select(lo[i % 4u], hi[i % 4u], i >= 4u), q + i);
    }
}

// The 32 channels of one group, from co_off on.
fn store_group(co_off: u32, lo: ptr<function, array<vec4<f32>, 32>>,
               hi: ptr<function, array<vec4<f32>, 32>>, q: u32, live_from: u32, live: u32) {
    store(co_off + 0u, (*lo)[0], (*hi)[0], q, live_from, live);
    store(co_off + 1u, (*lo)[1], (*hi)[1], q, live_from, live);
    store(co_off + 2u, (*lo)[2], (*hi)[2], q, live_from, live);
    store(co_off + 3u, (*lo)[3], (*hi)[3], q, live_from, live);
    store(co_off + 4u, (*lo)[4], (*hi)[4], q, live_from, live);
    store(co_off + 5u, (*lo)[5], (*hi)[5], q, live_from, live);
    store(co_off + 6u, (*lo)[6], (*hi)[6], q, live_from, live);
    store(co_off + 7u, (*lo)[7], (*hi)[7], q, live_from, live);
    if (LANE_CHANNELS == 8u) {
        return;
    }
    store(co_off + 8u, (*lo)[8], (*hi)[8], q, live_from, live);
    store(co_off + 9u, (*lo)[9], (*hi)[9], q, live_from, live);
    store(co_off + 10u, (*lo)[10], (*hi)[10], q, live_from, live);
    store(co_off + 11u, (*lo)[11], (*hi)[11], q, live_from, live);
    store(co_off + 12u, (*lo)[12], (*hi)[12], q, live_from, live);
    store(co_off + 13u, (*lo)[13], (*hi)[13], q, live_from, live);
    store(co_off + 14u, (*lo)[14], (*hi)[14], q, live_from, live);
    store(co_off + 15u, (*lo)[15], (*hi)[15], q, live_from, live);
    store(co_off + 16u, (*lo)[16], (*hi)[16], q, live_from, live);
    store(co_off + 17u, (*lo)[17], (*hi)[17], q, live_from, live);
    store(co_off + 18u, (*lo)[18], (*hi)[18], q, live_from, live);
    store(co_off + 19u, (*lo)[19], (*hi)[19], q, live_from, live);
    store(co_off + 20u, (*lo)[20], (*hi)[20], q, live_from, live);
    store(co_off + 21u, (*lo)[21], (*hi)[21], q, live_from, live);
    store(co_off + 22u, (*lo)[22], (*hi)[22], q, live_from, live);
    store(co_off + 23u, (*lo)[23], (*hi)[23], q, live_from, live);
    store(co_off + 24u, (*lo)[24], (*hi)[24], q, live_from, live);
    store(co_off + 25u, (*lo)[25], (*hi)[25], q, live_from, live);
    store(co_off + 26u, (*lo)[26], (*hi)[26], q, live_from, live);
    store(co_off + 27u, (*lo)[27], (*hi)[27], q, live_from, live);
    store(co_off + 28u, (*lo)[28], (*hi)[28], q, live_from, live);
    store(co_off + 29u, (*lo)[29], (*hi)[29], q, live_from, live);
    store(co_off + 30u, (*lo)[30], (*hi)[30], q, live_from, live);
    store(co_off + 31u, (*lo)[31], (*hi)[31], q, live_from, live);
}

// The body of the entry point, which the variant prelude declares (conv2d_subgroup.wgsl
// or conv2d_without_subgroups.wgsl). Lanes past the last segment leave, and rows of
// zero padding are skipped, only when their whole subgroup's are (`whole_subgroup`);
// otherwise every lane runs every loop iteration: subgroup broadcasts need the whole
// subgroup.
fn convolve(wg: vec3<u32>, nwg: vec3<u32>, lane: u32, sid: u32) {
    let segs = p.cols.seg_a + p.cols.seg_b;
    let total = segs * p.rows;
    let g_raw = flat_workgroup(wg, nwg) * 64u + lane;
    if (whole_subgroup(g_raw >= total)) {
        return;
    }
    let g = min(g_raw, total - 1u);
    let oy = g / segs;
    let s = g % segs;
    let seg = segment(s);
    let ox0 = seg.x;
    let live_from = seg.y;
    let live = select(0u, seg.z, g_raw < total);
    let ox_lo = vec4<u32>(ox0) + vec4<u32>(0u, 1u, 2u, 3u);
    let ox_hi = ox_lo + vec4<u32>(4u);
    let ix_lo = vec4<i32>(ox_lo * p.win.stride_w) - vec4<i32>(p.win.pad_w);
    let ix_hi = vec4<i32>(ox_hi * p.win.stride_w) - vec4<i32>(p.win.pad_w);
    // Channel group k of the lane: pixels 0-3 in lo{k}, 4-7 in hi{k} (`mac`).
    var lo0: array<vec4<f32>, 32>;
    var hi0: array<vec4<f32>, 32>;
    var lo1: array<vec4<f32>, 32>;
    var hi1: array<vec4<f32>, 32>;
    var lo2: array<vec4<f32>, 32>;
    var hi2: array<vec4<f32>, 32>;
    var lo3: array<vec4<f32>, 32>;
    var hi3: array<vec4<f32>, 32>;
    // Per kernel row, one flat loop over (ci, kx) with incremental addresses.
    let steps = p.cin * p.win.k_w;
    // Address steps when kx wraps to the next input channel.
    let e_wrap = p.in_plane - (p.win.k_w - 1u);
    let w_wrap = 8u * (p.win.k_h - 1u) * p.win.k_w + 8u;
    for (var ky = 0u; ky < p.win.k_h; ky++) {
        let iy = pad_index(i32(oy * p.win.stride_h + ky) - p.win.pad_h, i32(p.in_h), p.win.mode_h);
        // A zero-padding row reads row 0 and discards it, unless the whole subgroup
        // is on padding rows (the first rows of the decoder's small maps).
        let row = iy >= 0;
        if (whole_subgroup(!row)) {
            continue;
        }
        var e = p.in_base + u32(max(iy, 0)) * p.in_w;
        var wi = p.w_base + wg.z * GROUPS_PER_LANE * p.w_group_stride + 8u * ky * p.win.k_w;
        var kx = 0u;
        if (p.cols.border == 0u && p.win.stride_w == 1u && p.win.k_w == 3u) {
            // A 3-wide row: its three taps' runs from four loads per input channel.
            e += u32(ix_lo.x);
            for (var ci = 0u; ci < p.cin; ci++) {
                let v = load_vec4s4(e);
                let s = e % 4u;
                let r0 = run8_in(v, s);
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           zero_unless(r0[0], row), zero_unless(r0[1], row), wi, sid);
                let r1 = run8_in(v, s + 1u);
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           zero_unless(r1[0], row), zero_unless(r1[1], row), wi + 8u, sid);
                let r2 = run8_in(v, s + 2u);
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           zero_unless(r2[0], row), zero_unless(r2[1], row), wi + 16u, sid);
                e += p.in_plane;
                wi += 8u * p.win.k_h * 3u;
            }
        } else if (p.cols.border == 0u && p.win.stride_w == 1u) {
            e += u32(ix_lo.x);
            for (var t = 0u; t < steps; t++) {
                let run = load_run8(e);
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           zero_unless(run[0], row), zero_unless(run[1], row), wi, sid);
                kx += 1u;
                let wrap = kx == p.win.k_w;
                e += select(1u, e_wrap, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        } else if (p.cols.border == 0u && p.win.k_w <= 7u) {
            // Stride 2: a row's taps' runs from six loads per input channel.
            e += u32(ix_lo.x);
            for (var ci = 0u; ci < p.cin; ci++) {
                let v = load_vec4s6(e);
                let s = e % 4u;
                for (var tap = 0u; tap < p.win.k_w; tap++) {
                    let r = stride2_in(v, s + tap);
                    mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                               zero_unless(r[0], row), zero_unless(r[1], row), wi, sid);
                    wi += 8u;
                }
                e += p.in_plane;
                wi += 8u * (p.win.k_h - 1u) * p.win.k_w;
            }
        } else if (p.cols.border == 0u) {
            e += u32(ix_lo.x);
            for (var t = 0u; t < steps; t++) {
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           zero_unless(load_run_stride2(e), row),
                           zero_unless(load_run_stride2(e + 8u), row), wi, sid);
                kx += 1u;
                let wrap = kx == p.win.k_w;
                e += select(1u, e_wrap, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        } else {
            let live_lo = vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(live);
            let live_hi = vec4<u32>(4u, 5u, 6u, 7u) < vec4<u32>(live);
            for (var t = 0u; t < steps; t++) {
                let a = pad_columns(ix_lo + vec4<i32>(i32(kx)));
                let b = pad_columns(ix_hi + vec4<i32>(i32(kx)));
                mac_groups(&lo0, &hi0, &lo1, &hi1, &lo2, &hi2, &lo3, &hi3,
                           border_run(e, a, (a >= vec4<i32>(0)) & live_lo & vec4<bool>(row)),
                           border_run(e, b, (b >= vec4<i32>(0)) & live_hi & vec4<bool>(row)),
                           wi, sid);
                kx += 1u;
                let wrap = kx == p.win.k_w;
                e += select(0u, p.in_plane, wrap);
                wi += select(8u, w_wrap, wrap);
                kx = select(kx, 0u, wrap);
            }
        }
    }
    let q = oy * p.out_w + ox0;
    let co_off = wg.z * GROUPS_PER_LANE * 32u;
    store_group(co_off, &lo0, &hi0, q, live_from, live);
    if (GROUPS_PER_LANE >= 2u) {
        store_group(co_off + 32u, &lo1, &hi1, q, live_from, live);
    }
    if (GROUPS_PER_LANE == 4u) {
        store_group(co_off + 64u, &lo2, &hi2, q, live_from, live);
        store_group(co_off + 96u, &lo3, &hi3, q, live_from, live);
    }
}
