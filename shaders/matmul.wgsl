// Batched strided matrix product C = alpha * A B (+ C when accumulating), for products
// of two activations (attention scores and their weighted sum). Each workgroup owns
// ROWS rows of C and 64 consecutive columns, one column per lane: A is read as
// uniform scalars, B once per lane and k.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    alpha: f32,
    a_base: u32,
    a_sm: u32,
    a_sk: u32,
    a_batch: u32,
    b_base: u32,
    b_sk: u32,
    b_sn: u32,
    b_batch: u32,
    c_base: u32,
    c_sm: u32,
    c_batch: u32,
    row_tiles: u32,
}

const ROWS: u32 = 8u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let col = wg.x * 64u + lane;
    let row0 = wg.y * ROWS;
    let batch = wg.z;
    let n = min(col, p.n - 1u);
    var acc: array<f32, ROWS>;
    var ai: array<u32, ROWS>;
    for (var r = 0u; r < ROWS; r++) {
        ai[r] = p.a_base + batch * p.a_batch + min(row0 + r, p.m - 1u) * p.a_sm;
    }
    var bi = p.b_base + batch * p.b_batch + n * p.b_sn;
    for (var kk = 0u; kk < p.k; kk++) {
        let bv = b[bi];
        for (var r = 0u; r < ROWS; r++) {
            acc[r] = fma(a[ai[r]], bv, acc[r]);
            ai[r] += p.a_sk;
        }
        bi += p.b_sk;
    }
    if (col >= p.n) {
        return;
    }
    for (var r = 0u; r < ROWS; r++) {
        let row = row0 + r;
        if (row < p.m) {
            c[p.c_base + batch * p.c_batch + row * p.c_sm + col] = p.alpha * acc[r];
        }
    }
}
