// One time step of a bidirectional LSTM layer (nn.LSTM): workgroup row y is the
// direction, lane j of it updates hidden unit j. The input projections of every step
// (W_ih x_t + b_ih + b_hh) come precomputed as one GEMM; this kernel adds W_hh h_{t-1},
// applies the gates (i, f, g, o) and writes h_t into the output sequence, from which
// the next step reads it back. The cell state ping-pongs between two halves by step
// parity. A run records all T steps into one submission.
//
// Each lane streams its four rows of W_hh (one per gate); h_{t-1} is the same for
// every lane of a direction, so it is read eight vec4s at a time through `load_h`
// (the variant prelude: one load per lane and subgroup broadcasts where subgroups
// exist). Rows are padded with zeros to whole runs of eight vec4s.

struct Params {
    step: u32,       // 0 .. T-1; the reverse direction processes t = T-1-step
    steps: u32,      // T
    hidden: u32,     // H
    row_vec4s: u32,  // vec4s per padded row of W_hh: H/4 rounded up to a multiple of 8
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gates_x: array<f32>;      // [T][2][4H]
@group(0) @binding(2) var<storage, read> w_hh: array<vec4<f32>>;   // [2][4H][row_vec4s]
@group(0) @binding(3) var<storage, read_write> cell: array<f32>;   // [2 parity][2][H]
@group(0) @binding(4) var<storage, read_write> seq: array<vec4<f32>>; // [T][2H], H % 4 == 0

// W_hh x for the four gate rows starting at vec4 `at`, `stride` vec4s apart.
fn gate_dots(at: u32, stride: u32, x: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(dot(w_hh[at], x), dot(w_hh[at + stride], x),
                     dot(w_hh[at + 2u * stride], x), dot(w_hh[at + 3u * stride], x));
}

// The body of the entry point, which the variant prelude declares. Lanes past H
// compute unit H-1 again (every lane takes part in the broadcasts) and write nothing.
fn lstm_step(dir: u32, lane_unit: u32, sid: u32) {
    let h = p.hidden;
    let j = min(lane_unit, h - 1u);
    let t = select(p.step, p.steps - 1u - p.step, dir == 1u);
    let gx = (t * 2u + dir) * 4u * h;
    var s = vec4<f32>(gates_x[gx + j], gates_x[gx + h + j], gates_x[gx + 2u * h + j], gates_x[gx + 3u * h + j]);
    if (p.step > 0u) {
        // h_{t-1} of this direction: the previous step's row of the output sequence.
        let t_prev = select(t - 1u, t + 1u, dir == 1u);
        let hp = (t_prev * 2u * h + dir * h) / 4u;
        let h4 = h / 4u;
        let stride = h * p.row_vec4s;
        let row = (dir * 4u * h + j) * p.row_vec4s;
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
    let c_prev = select(0.0, cell[((p.step + 1u) % 2u * 2u + dir) * h + j], p.step > 0u);
    let c = stable_sigmoid(s.y) * c_prev + stable_sigmoid(s.x) * stable_tanh(s.z);
    if (lane_unit < h) {
        cell[(p.step % 2u * 2u + dir) * h + j] = c;
        let o = t * 2u * h + dir * h + j;
        seq[o / 4u][o % 4u] = stable_sigmoid(s.w) * stable_tanh(c);
    }
}
