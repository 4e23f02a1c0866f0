// The cpu tier's depthwise 2-D convolution (groups == Cin == Cout) with fused epilogue,
// for kernels up to 8x8 whose 8 output columns read at most 29 input columns
// (7 * stride_w + k_w <= 29). Each lane computes a strip of 8 consecutive output
// columns x `tile_rows` output rows of one channel (workgroup z), walking down it with
// the last 8 input rows held in a private ring: each input row segment is loaded from
// memory once (a few vec4 loads) and reused by every output row and tap that needs it.
// llvmpipe runs a loop over the SIMD lanes for every storage-buffer load, so loads, not
// FMAs, bound a depthwise convolution there: the shared kernel's loads per tap ran it at
// 5% of a copy's bandwidth. Columns past the borders go through the padding one by one
// (a few strips per row). The reduction runs in the order (kernel row, kernel column)
// with padded taps reading zero, as the gpu tier's: the tiers give the same bits.
// Interior strips of 3x3 kernels at stride_w 1, stride_h 1 or 2 (most of DPC's gates)
// take a path with the three rows and the nine taps in registers (`strip_3x3`), where
// the ring is indexed at every tap; the planner dispatches them apart from the border
// strips, so that no SIMD group runs both paths.

@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;

const COLS: u32 = 8u;
// Floats of one input row segment in the ring: 29 columns and up to 3 before them
// where the first does not start a vec4.
const SPAN: u32 = 32u;
const RING: u32 = 8u;

var<private> ring: array<f32, 256>;   // RING rows x SPAN
var<private> shift: array<u32, 8>;    // where each ring row's first column sits
var<private> taps: array<f32, 64>;    // the channel's k_h x k_w weights

// Input row `iy` (before padding) from column `ix0` (before padding), `span` columns,
// into ring row `slot`.
fn load_row(plane: u32, iy_raw: i32, ix0: i32, span: u32, slot: u32) {
    let at = slot * SPAN;
    let iy = pad_index(iy_raw, i32(p.in_h), p.win.mode_h);
    if (iy < 0) {
        for (var j = 0u; j < span; j++) {
            ring[at + j] = 0.0;
        }
        shift[slot] = 0u;
        return;
    }
    let row = plane + u32(iy) * p.in_w;
    if (ix0 >= 0 && ix0 + i32(span) <= i32(p.in_w)) {
        // Interior: whole aligned vec4s.
        let e = row + u32(ix0);
        let s = e % 4u;
        let first = e / 4u;
        for (var k = 0u; k * 4u < s + span; k++) {
            let v = src[first + k];
            ring[at + 4u * k] = v.x;
            ring[at + 4u * k + 1u] = v.y;
            ring[at + 4u * k + 2u] = v.z;
            ring[at + 4u * k + 3u] = v.w;
        }
        shift[slot] = s;
        return;
    }
    for (var j = 0u; j < span; j++) {
        let ix = pad_index(ix0 + i32(j), i32(p.in_w), p.win.mode_w);
        var v = 0.0;
        if (ix >= 0) {
            let e = row + u32(ix);
            v = src[e / 4u][e % 4u];
        }
        ring[at + j] = v;
    }
    shift[slot] = 0u;
}

// Four outputs' inputs of one tap: ring row `slot` from column `c`, `step` apart.
fn four(slot: u32, c: u32, step: u32) -> vec4<f32> {
    let b = slot * SPAN + shift[slot] + c;
    return vec4<f32>(ring[b], ring[b + step], ring[b + 2u * step], ring[b + 3u * step]);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    // Strip columns tile_h .. tile_h + tile_w - 1 of every row block.
    let strips = p.tile_w;
    let blocks = (p.out_h + p.tile_rows - 1u) / p.tile_rows;
    let g = flat_workgroup(wg, nwg) * 64u + lane;
    if (g >= strips * blocks) {
        return;
    }
    let c = wg.z;
    let ox0 = (p.tile_h + g % strips) * COLS;
    let oy0 = g / strips * p.tile_rows;
    let sh = p.win.stride_h;
    let sw = p.win.stride_w;
    let span = (COLS - 1u) * sw + p.win.k_w;
    let ix0 = i32(ox0 * sw) - p.win.pad_w;
    let iy0 = i32(oy0 * sh) - p.win.pad_h;
    let plane = p.in_base + c * p.in_plane;
    let bias = channel_bias(c);
    let alpha = channel_alpha(c);
    let live = min(p.out_w - ox0, COLS);
    if (p.win.k_h == 3u && p.win.k_w == 3u && sw == 1u && sh <= 2u && ix0 >= 0
        && ix0 + 10 <= i32(p.in_w)) {
        strip_3x3(c, plane, ox0, oy0, u32(ix0), iy0, live, bias, alpha);
        return;
    }
    let taps_n = p.win.k_h * p.win.k_w;
    for (var t = 0u; t < taps_n; t++) {
        taps[t] = weights[(p.ch_base + c) * taps_n + t];
    }
    var loaded = 0u;   // input rows iy0 .. iy0 + loaded - 1 are in the ring
    for (var i = 0u; i < p.tile_rows; i++) {
        let oy = oy0 + i;
        if (oy >= p.out_h) {
            break;
        }
        for (; loaded < i * sh + p.win.k_h; loaded++) {
            load_row(plane, iy0 + i32(loaded), ix0, span, loaded % RING);
        }
        var lo = vec4<f32>(0.0);
        var hi = vec4<f32>(0.0);
        for (var ky = 0u; ky < p.win.k_h; ky++) {
            let slot = (i * sh + ky) % RING;
            for (var kx = 0u; kx < p.win.k_w; kx++) {
                let w = vec4<f32>(taps[ky * p.win.k_w + kx]);
                lo = fma(four(slot, kx, sw), w, lo);
                hi = fma(four(slot, kx + 4u * sw, sw), w, hi);
            }
        }
        store_strip(c, oy, ox0, live, lo, hi, bias, alpha);
    }
}

// Output row `oy`'s strip from column `ox0` (`live` of its 8 columns inside the map)
// finished and stored: one call per column with its component named, where a loop
// indexing the vectors cost llvmpipe a private copy.
fn store_strip(c: u32, oy: u32, ox0: u32, live: u32, lo: vec4<f32>, hi: vec4<f32>,
               bias: f32, alpha: f32) {
    let o = c * p.out_plane + oy * p.out_w + ox0;
    let sums = array<f32, 8>(lo.x, lo.y, lo.z, lo.w, hi.x, hi.y, hi.z, hi.w);
    if (live == COLS) {
        finish_output(o, sums[0], bias, alpha);
        finish_output(o + 1u, sums[1], bias, alpha);
        finish_output(o + 2u, sums[2], bias, alpha);
        finish_output(o + 3u, sums[3], bias, alpha);
        finish_output(o + 4u, sums[4], bias, alpha);
        finish_output(o + 5u, sums[5], bias, alpha);
        finish_output(o + 6u, sums[6], bias, alpha);
        finish_output(o + 7u, sums[7], bias, alpha);
        return;
    }
    for (var k = 0u; k < live; k++) {
        finish_output(o + k, sums[k], bias, alpha);
    }
}

// Input columns ix0 .. ix0 + 9 of one row: x0..x3, x4..x7, x8, x9 (then zeros).
struct Row10 {
    a: vec4<f32>,
    b: vec4<f32>,
    c: vec4<f32>,
}

// Row `iy_raw` (before padding) from column `ix0`, which with the 9 after it lies inside
// the map; the four alignments of its first element as four branches of whole vec4
// loads (the same for every strip of a channel where the row width is a multiple of 4).
fn row10(plane: u32, iy_raw: i32, ix0: u32) -> Row10 {
    let iy = pad_index(iy_raw, i32(p.in_h), p.win.mode_h);
    if (iy < 0) {
        return Row10(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    let e = plane + u32(iy) * p.in_w + ix0;
    let q = e / 4u;
    let v0 = src[q];
    let v1 = src[q + 1u];
    let v2 = src[q + 2u];
    let s = e % 4u;
    if (s == 0u) {
        return Row10(v0, v1, vec4<f32>(v2.xy, 0.0, 0.0));
    }
    if (s == 1u) {
        return Row10(vec4<f32>(v0.yzw, v1.x), vec4<f32>(v1.yzw, v2.x), vec4<f32>(v2.yz, 0.0, 0.0));
    }
    if (s == 2u) {
        return Row10(vec4<f32>(v0.zw, v1.xy), vec4<f32>(v1.zw, v2.xy), vec4<f32>(v2.zw, 0.0, 0.0));
    }
    let v3 = src[q + 3u];
    return Row10(vec4<f32>(v0.w, v1.xyz), vec4<f32>(v1.w, v2.xyz), vec4<f32>(v2.w, v3.x, 0.0, 0.0));
}

// One kernel row's three taps over a row of inputs, in the generic path's order.
fn taps3(r: Row10, w0: f32, w1: f32, w2: f32, acc: array<vec4<f32>, 2>) -> array<vec4<f32>, 2> {
    var lo = fma(r.a, vec4<f32>(w0), acc[0]);
    var hi = fma(r.b, vec4<f32>(w0), acc[1]);
    lo = fma(vec4<f32>(r.a.yzw, r.b.x), vec4<f32>(w1), lo);
    hi = fma(vec4<f32>(r.b.yzw, r.c.x), vec4<f32>(w1), hi);
    lo = fma(vec4<f32>(r.a.zw, r.b.xy), vec4<f32>(w2), lo);
    hi = fma(vec4<f32>(r.b.zw, r.c.xy), vec4<f32>(w2), hi);
    return array<vec4<f32>, 2>(lo, hi);
}

// The strip of a 3x3 kernel at stride 1 away from the columns' borders: the last three
// input rows in registers (stride_h 1 or 2 loads one or two rows a step).
fn strip_3x3(c: u32, plane: u32, ox0: u32, oy0: u32, ix0: u32, iy0: i32, live: u32,
             bias: f32, alpha: f32) {
    let t = c * 9u + p.ch_base * 9u;
    let w = array<f32, 9>(weights[t], weights[t + 1u], weights[t + 2u], weights[t + 3u],
                          weights[t + 4u], weights[t + 5u], weights[t + 6u], weights[t + 7u],
                          weights[t + 8u]);
    let sh = i32(p.win.stride_h);
    var r0 = row10(plane, iy0, ix0);
    var r1 = row10(plane, iy0 + 1, ix0);
    var r2 = row10(plane, iy0 + 2, ix0);
    for (var i = 0u; i < p.tile_rows; i++) {
        let oy = oy0 + i;
        if (oy >= p.out_h) {
            break;
        }
        if (i > 0u) {
            let top = iy0 + i32(i) * sh;
            if (sh == 1) {
                r0 = r1;
                r1 = r2;
            } else {
                r0 = r2;
                r1 = row10(plane, top + 1, ix0);
            }
            r2 = row10(plane, top + 2, ix0);
        }
        var acc = array<vec4<f32>, 2>(vec4<f32>(0.0), vec4<f32>(0.0));
        acc = taps3(r0, w[0], w[1], w[2], acc);
        acc = taps3(r1, w[3], w[4], w[5], acc);
        acc = taps3(r2, w[6], w[7], w[8], acc);
        store_strip(c, oy, ox0, live, acc[0], acc[1], bias, alpha);
    }
}
