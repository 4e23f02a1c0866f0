// The cpu tier's LSTM step (the recurrence: lstm_params.wgsl): lane j of a workgroup
// row updates hidden unit j. Each lane streams its four rows of W_hh (one per gate);
// h_{t-1} is the same for every lane of a direction, so it is read eight vec4s at a time
// through `load_h` (the variant prelude: one load per lane and subgroup broadcasts where
// subgroups exist). Rows are padded with zeros to whole runs of eight vec4s. W_hh is
// read as texels (texels.wgsl): streaming it is the step's cost, and llvmpipe fetches
// texels for eight lanes at once where it loads a storage buffer lane by lane.

@group(0) @binding(2) var w_hh: texture_2d<f32>;

fn w_hh_at(i: u32) -> vec4<f32> {
    return texel(w_hh, i);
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
        let stride = gate_stride();
        let row = w_row(dir, j);
        for (var m = 0u; m < h4; m += 8u) {
            // Past the end of h, x is zero (the padded weights are zero too).
            let x = load_h(hp + m, hp + h4 - 1u, sid);
            let n = h4 - m;
            s += gate_dots(row + m, stride, x[0]);
            s += gate_dots(row + m + 1u, stride, select(vec4<f32>(0.0), x[1], n > 1u));
            s += gate_dots(row + m + 2u, stride, select(vec4<f32>(0.0), x[2], n > 2u));
            s += gate_dots(row + m + 3u, stride, select(vec4<f32>(0.0), x[3], n > 3u));
            s += gate_dots(row + m + 4u, stride, select(vec4<f32>(0.0), x[4], n > 4u));
            s += gate_dots(row + m + 5u, stride, select(vec4<f32>(0.0), x[5], n > 5u));
            s += gate_dots(row + m + 6u, stride, select(vec4<f32>(0.0), x[6], n > 6u));
            s += gate_dots(row + m + 7u, stride, select(vec4<f32>(0.0), x[7], n > 7u));
        }
    }
    update_unit(dir, t, j, s, lane_unit < h);
}
