// Sparse row sums: dst[i, :] = base[i, :] + sum over k in row i of the table of
// weight[k] * src[index[k], :]. Graph convolution (neighbour sums of w1(h), base
// w0(h)) and mesh subdivision (each new vertex the mean of an edge's ends). A lane
// computes one `Row` element: a float, or where rows are whole vec4s four columns
// (the prelude's alias), whose lanes then read the table and the weights a quarter
// as often and the sources as vec4s.

struct Params {
    rows: u32,
    cols: u32,       // Row elements a row
    has_base: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<Row>;
@group(0) @binding(2) var<storage, read> base: array<Row>;
// rows + 1 offsets, then the source row of each entry.
@group(0) @binding(3) var<storage, read> table: array<u32>;
@group(0) @binding(4) var<storage, read> weight: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<Row>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let e = flat_workgroup(wg, nwg) * 64u + lane;
    if (e >= p.rows * p.cols) {
        return;
    }
    let i = e / p.cols;
    let c = e % p.cols;
    var acc = select(Row(0.0), base[e], p.has_base != 0u);
    let entries = p.rows + 1u;
    for (var k = table[i]; k < table[i + 1u]; k++) {
        acc += weight[k] * src[table[entries + k] * p.cols + c];
    }
    dst[e] = acc;
}
