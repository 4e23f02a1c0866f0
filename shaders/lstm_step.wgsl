// The cpu tier's LSTM step (the recurrence: lstm_params.wgsl): lane j of a workgroup
// row updates hidden unit j. Each lane streams its four rows of W_hh (one per gate);
// h_{t-1} is the same for every lane of a direction, so it is read eight vec4s at a time
// through `load_h` (the variant prelude: one load per lane and subgroup broadcasts where
// subgroups exist). Rows are padded with zeros to whole runs of eight vec4s. W_hh is
// read as texels (texels.wgsl), two vec4s at a time through `w_pair` (the weights
// prelude: two rgba32float texels, or one holding eight halves where every weight is
// a half): streaming it is the step's cost, and llvmpipe fetches texels for eight
// lanes at once where it loads a storage buffer lane by lane.

@group(0) @binding(2) var w_hh: texture_2d<f32>;

// W_hh x for the four gate rows from pair `at` (vec4s 2 at, 2 at + 1), `stride` pairs
// apart: x against the pair's first vec4, y against its second.
fn gate_pair_dots(at: u32, stride: u32, x: vec4<f32>, y: vec4<f32>) -> vec4<f32> {
    let i = w_pair(at);
    let f = w_pair(at + stride);
    let g = w_pair(at + 2u * stride);
    let o = w_pair(at + 3u * stride);
    return vec4<f32>(dot(i[0], x) + dot(i[1], y), dot(f[0], x) + dot(f[1], y),
                     dot(g[0], x) + dot(g[1], y), dot(o[0], x) + dot(o[1], y));
}

// The body of the entry point, which the variant prelude declares. Lanes past H
// compute unit H-1 again (every lane takes part in the broadcasts) and write nothing.
fn lstm_step(dir: u32, lane_unit: u32, sid: u32) {
    let h = p.hidden;
    let j = min(lane_unit, h - 1u);
    let t = step_time(dir);
    var s = gate_inputs(t, dir, j);
    if (p.step > 0u) {
        let hp = previous_h(t, dir);
        let h4 = h / 4u;
        // In pairs of vec4s: rows and the gate stride hold whole pairs.
        let stride = gate_stride() / 2u;
        let row = w_row(dir, j) / 2u;
        for (var m = 0u; m < h4; m += 8u) {
            // Past the end of h, x is zero (the padded weights are zero too).
            let x = load_h(hp + m, hp + h4 - 1u, sid);
            let n = h4 - m;
            let at = row + m / 2u;
            let zero = vec4<f32>(0.0);
            s += gate_pair_dots(at, stride, x[0], select(zero, x[1], n > 1u));
            s += gate_pair_dots(at + 1u, stride, select(zero, x[2], n > 2u), select(zero, x[3], n > 3u));
            s += gate_pair_dots(at + 2u, stride, select(zero, x[4], n > 4u), select(zero, x[5], n > 5u));
            s += gate_pair_dots(at + 3u, stride, select(zero, x[6], n > 6u), select(zero, x[7], n > 7u));
        }
    }
    update_unit(dir, t, j, s, lane_unit < h);
}
