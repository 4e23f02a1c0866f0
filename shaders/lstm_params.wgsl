// The LSTM step kernels' shared prelude (lstm_step.wgsl, the cpu tier;
// lstm_step_tiled.wgsl, the gpu tier): Params (mirrored by `LstmStepParams` in
// src/kernels/lstm.rs), the bindings, and the gate arithmetic of one hidden unit.
//
// One dispatch is one time step of a bidirectional LSTM layer (nn.LSTM), both
// directions (workgroup row y is the direction). The input projections of every step
// (W_ih x_t + b_ih + b_hh) come precomputed as one GEMM; a step adds W_hh h_{t-1},
// applies the gates (i, f, g, o) and writes h_t into the output sequence, from which
// the next step reads it back. The cell state ping-pongs between two halves by step
// parity. A run records all T steps into one submission.

struct Params {
    step: u32,       // 0 .. T-1; the reverse direction processes t = T-1-step
    steps: u32,      // T
    hidden: u32,     // H
    row_vec4s: u32,  // vec4s per padded row of W_hh: H/4 rounded up to a multiple of 8
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gates_x: array<f32>;      // [T][2][4H]
// Binding 2, the recurrent weights W_hh [2][4H][row_vec4s] as vec4s, is each tier's
// own.
@group(0) @binding(3) var<storage, read_write> cell: array<f32>;   // [2 parity][2][H]
// Scalars, so that the lanes writing neighbouring units never write one vector (WGSL
// lets a component's write touch the whole vector); read as vec4s through `seq4`.
@group(0) @binding(4) var<storage, read_write> seq: array<f32>; // [T][2H], H % 4 == 0

// Elements 4i .. 4i+3 of `seq`.
fn seq4(i: u32) -> vec4<f32> {
    return vec4<f32>(seq[4u * i], seq[4u * i + 1u], seq[4u * i + 2u], seq[4u * i + 3u]);
}

// The time step direction `dir` processes in this dispatch.
fn step_time(dir: u32) -> u32 {
    return select(p.step, p.steps - 1u - p.step, dir == 1u);
}

// The vec4 offset in `seq` of h_{t-1} of direction `dir` (the previous step's row).
fn previous_h(t: u32, dir: u32) -> u32 {
    let t_prev = select(t - 1u, t + 1u, dir == 1u);
    return (t_prev * 2u * p.hidden + dir * p.hidden) / 4u;
}

// The first vec4 of unit j's row of W_hh for the input gate; the other gates' rows
// follow `gate_stride()` vec4s apart.
fn w_row(dir: u32, j: u32) -> u32 {
    return (dir * 4u * p.hidden + j) * p.row_vec4s;
}

fn gate_stride() -> u32 {
    return p.hidden * p.row_vec4s;
}

// The input projections of unit j's four gates at step t.
fn gate_inputs(t: u32, dir: u32, j: u32) -> vec4<f32> {
    let h = p.hidden;
    let gx = (t * 2u + dir) * 4u * h;
    return vec4<f32>(gates_x[gx + j], gates_x[gx + h + j], gates_x[gx + 2u * h + j], gates_x[gx + 3u * h + j]);
}

// Applies the gates `s` (i, f, g, o pre-activations) of unit j: updates its cell and,
// where `write`, stores c_t and h_t.
fn update_unit(dir: u32, t: u32, j: u32, s: vec4<f32>, write: bool) {
    let h = p.hidden;
    let c_prev = select(0.0, cell[((p.step + 1u) % 2u * 2u + dir) * h + j], p.step > 0u);
    let c = stable_sigmoid(s.y) * c_prev + stable_sigmoid(s.x) * stable_tanh(s.z);
    if (write) {
        cell[(p.step % 2u * 2u + dir) * h + j] = c;
        let o = t * 2u * h + dir * h + j;
        seq[o] = stable_sigmoid(s.w) * stable_tanh(c);
    }
}
