// Prelude of the convolution kernels that sweep a row's output columns in segments
// of 8 pixels (with vec4_loads.wgsl, whose `load_one` the border path uses).

// The output columns one dispatch covers, in segments of 8 pixels of a row (mirrors
// `Segments` in src/kernels/conv2d/params.rs; member `cols` of the kernel's Params, at
// a 16-byte offset). Interior dispatches (border == 0) read whole runs of input rows;
// border dispatches map every pixel through the padding. seg_a segments from col_a,
// then seg_b from col_b; pixels at or past end_a / end_b, and the first skip_b of
// range b (an interior tail segment overlapping the one before), are not written.
struct Segments {
    border: u32,
    col_a: u32,
    seg_a: u32,
    end_a: u32,
    col_b: u32,
    seg_b: u32,
    end_b: u32,
    skip_b: u32,
}

// Segment s of a row: its first output column and the pixels [x, y) of it to write.
fn segment(s: u32) -> vec3<u32> {
    let in_a = s < p.cols.seg_a;
    let ox0 = select(p.cols.col_b + (s - p.cols.seg_a) * 8u, p.cols.col_a + s * 8u, in_a);
    let first = select(p.cols.skip_b, 0u, in_a);
    return vec3<u32>(ox0, first, min(select(p.cols.end_b, p.cols.end_a, in_a) - ox0, 8u));
}

// Border columns (needs `p.in_w` and `p.win` in the kernel's Params).
// The four padded columns `ix` of a row; invalid ones read as zero.
fn border_run(row_base: u32, ix: vec4<i32>, valid: vec4<bool>) -> vec4<f32> {
    var v = vec4<f32>(0.0);
    if (!any(valid)) {
        return v;
    }
    if (valid.x) { v.x = load_one(row_base + u32(ix.x)); }
    if (valid.y) { v.y = load_one(row_base + u32(ix.y)); }
    if (valid.z) { v.z = load_one(row_base + u32(ix.z)); }
    if (valid.w) { v.w = load_one(row_base + u32(ix.w)); }
    return v;
}

fn pad_columns(raw: vec4<i32>) -> vec4<i32> {
    let n = i32(p.in_w);
    return vec4<i32>(
        pad_index(raw.x, n, p.win.mode_w),
        pad_index(raw.y, n, p.win.mode_w),
        pad_index(raw.z, n, p.win.mode_w),
        pad_index(raw.w, n, p.win.mode_w),
    );
}
