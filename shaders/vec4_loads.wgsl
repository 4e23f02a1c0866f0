// Prelude of kernels that read their main input four consecutive floats at a time,
// vec4 i as `src_vec4(i)` (input_buffer.wgsl or input_texels.wgsl). CPU drivers
// (llvmpipe) pay per load, not per float, so one vec4 load feeds four pixels; a
// misaligned run of four is assembled from the two aligned vec4s it straddles.

// The four elements starting `s` (0-3) into the aligned pair lo, hi.
fn shift_run(lo: vec4<f32>, hi: vec4<f32>, s: u32) -> vec4<f32> {
    let v = select(lo, vec4<f32>(lo.yzw, hi.x), s == 1u);
    let v2 = select(v, vec4<f32>(lo.zw, hi.xy), s == 2u);
    return select(v2, vec4<f32>(lo.w, hi.xyz), s == 3u);
}

// Elements e .. e+3. Branch-free but for skipping a load when aligned: on SIMD-on-CPU
// drivers every branch costs mask bookkeeping.
fn load_run(e: u32) -> vec4<f32> {
    let lo = src_vec4(e / 4u);
    let s = e % 4u;
    var hi = lo;
    if (s != 0u) {
        hi = src_vec4(e / 4u + 1u);
    }
    return shift_run(lo, hi, s);
}

// Elements e .. e+7 as two vec4s (two loads when aligned, three otherwise).
fn load_run8(e: u32) -> array<vec4<f32>, 2> {
    let a = src_vec4(e / 4u);
    let b = src_vec4(e / 4u + 1u);
    let s = e % 4u;
    var c = b;
    if (s != 0u) {
        c = src_vec4(e / 4u + 2u);
    }
    return array<vec4<f32>, 2>(shift_run(a, b, s), shift_run(b, c, s));
}

// The four aligned vec4s from the one holding element e: the runs of 8 at e .. e+5
// lie in them (`run8_in`), so a row's three taps share four loads (3-wide kernels).
fn load_vec4s4(e: u32) -> array<vec4<f32>, 4> {
    let i = e / 4u;
    return array<vec4<f32>, 4>(src_vec4(i), src_vec4(i + 1u), src_vec4(i + 2u), src_vec4(i + 3u));
}

// Elements j .. j+7 (j < 8) of the 16 in `v`, as two vec4s.
fn run8_in(v: array<vec4<f32>, 4>, j: u32) -> array<vec4<f32>, 2> {
    let up = j >= 4u;
    let a = select(v[0], v[1], up);
    let b = select(v[1], v[2], up);
    let c = select(v[2], v[3], up);
    let s = j % 4u;
    return array<vec4<f32>, 2>(shift_run(a, b, s), shift_run(b, c, s));
}

// Elements s, s+2, s+4, s+6 (s < 4) of the 12 in a, b, c.
fn stride2_shift(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, s: u32) -> vec4<f32> {
    let v = select(vec4<f32>(a.xz, b.xz), vec4<f32>(a.yw, b.yw), s == 1u);
    let v2 = select(v, vec4<f32>(a.z, b.x, b.z, c.x), s == 2u);
    return select(v2, vec4<f32>(a.w, b.y, b.w, c.y), s == 3u);
}

// Elements e, e+2, e+4, e+6 (stride-2 convolutions).
fn load_run_stride2(e: u32) -> vec4<f32> {
    let a = src_vec4(e / 4u);
    let b = src_vec4(e / 4u + 1u);
    let s = e % 4u;
    var c = b;
    if (s >= 2u) {
        c = src_vec4(e / 4u + 2u);
    }
    return stride2_shift(a, b, c, s);
}

// The six aligned vec4s from the one holding element e: the stride-2 runs of 8 from
// e .. e+9 lie in them (`stride2_in`), so a row's taps (up to 7 wide) share six loads.
fn load_vec4s6(e: u32) -> array<vec4<f32>, 6> {
    let i = e / 4u;
    return array<vec4<f32>, 6>(src_vec4(i), src_vec4(i + 1u), src_vec4(i + 2u), src_vec4(i + 3u), src_vec4(i + 4u),
                               src_vec4(i + 5u));
}

// Elements j, j+2, .., j+14 (j < 10) of the 24 in `v`, as two vec4s.
fn stride2_in(v: array<vec4<f32>, 6>, j: u32) -> array<vec4<f32>, 2> {
    let q = j / 4u;
    let one = q >= 1u;
    let two = q == 2u;
    let a = select(select(v[0], v[1], one), v[2], two);
    let b = select(select(v[1], v[2], one), v[3], two);
    let c = select(select(v[2], v[3], one), v[4], two);
    let d = select(select(v[3], v[4], one), v[5], two);
    // Where q is 2, j is 8 or 9 and the runs need no third vector.
    let f = select(v[4], v[5], one);
    let s = j % 4u;
    return array<vec4<f32>, 2>(stride2_shift(a, b, c, s), stride2_shift(c, d, f, s));
}

// Element e alone.
fn load_one(e: u32) -> f32 {
    let v = src_vec4(e / 4u);
    switch e % 4u {
        case 0u: { return v.x; }
        case 1u: { return v.y; }
        case 2u: { return v.z; }
        default: { return v.w; }
    }
}
