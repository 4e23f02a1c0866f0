// One time step of a bidirectional LSTM layer (nn.LSTM): lane g updates hidden unit
// j = g % H of direction g / H. The input projections of every step (W_ih x_t + b_ih
// + b_hh) come precomputed as one GEMM; this kernel adds W_hh h_{t-1}, applies the
// gates (i, f, g, o) and writes h_t into the output sequence, from which the next
// step reads it back. The cell state ping-pongs between two halves by step parity.
// A run records all T steps into one submission.

struct Params {
    step: u32,       // 0 .. T-1; the reverse direction processes t = T-1-step
    steps: u32,      // T
    hidden: u32,     // H
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gates_x: array<f32>;      // [T][2][4H]
@group(0) @binding(2) var<storage, read> w_hh: array<vec4<f32>>;   // [2][4H][H/4]
@group(0) @binding(3) var<storage, read_write> cell: array<f32>;   // [2 parity][2][H]
@group(0) @binding(4) var<storage, read_write> seq: array<vec4<f32>>; // [T][2H], H % 4 == 0

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let h = p.hidden;
    let g = gid.x;
    if (g >= 2u * h) {
        return;
    }
    let dir = g / h;
    let j = g % h;
    let t = select(p.step, p.steps - 1u - p.step, dir == 1u);
    let gx = (t * 2u + dir) * 4u * h;
    var s = vec4<f32>(gates_x[gx + j], gates_x[gx + h + j], gates_x[gx + 2u * h + j], gates_x[gx + 3u * h + j]);
    if (p.step > 0u) {
        // h_{t-1} of this direction: the previous step's row of the output sequence.
        let t_prev = select(t - 1u, t + 1u, dir == 1u);
        let hp = (t_prev * 2u * h + dir * h) / 4u;
        let h4 = h / 4u;
        let row = (dir * 4u * h + j) * h4;
        for (var m = 0u; m < h4; m++) {
            let x = seq[hp + m];
            s += vec4<f32>(
                dot(w_hh[row + m], x),
                dot(w_hh[row + h * h4 + m], x),
                dot(w_hh[row + 2u * h * h4 + m], x),
                dot(w_hh[row + 3u * h * h4 + m], x),
            );
        }
    }
    let c_prev = select(0.0, cell[((p.step + 1u) % 2u * 2u + dir) * h + j], p.step > 0u);
    let c = stable_sigmoid(s.y) * c_prev + stable_sigmoid(s.x) * stable_tanh(s.z);
    cell[(p.step % 2u * 2u + dir) * h + j] = c;
    let o = t * 2u * h + dir * h + j;
    seq[o / 4u][o % 4u] = stable_sigmoid(s.w) * stable_tanh(c);
}
