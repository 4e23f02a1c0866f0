// Row-wise reductions over the last dimension: layer norm and softmax. One workgroup
// per row; 64 lanes stride over the row and combine through workgroup memory. Rows
// of up to 256 x HELD elements (Deep3DLayout's 2562 tokens, its 960 features) are
// read once: each lane holds its runs of four in registers, read through
// vec4_loads.wgsl (rows need not start on a vec4), and a softmax takes each
// exponential once. Longer rows are read element by element, once per pass.

struct Params {
    in_base: u32,
    out_base: u32,
    rows: u32,
    len: u32,      // row length (the normalised dimension)
    op: u32,       // 0 layer norm, 1 softmax
    eps: f32,
    has_affine: u32,
    scale: f32,    // softmax of the row times scale
    item_rows: u32, // 0: the output as the input; else each item of this many rows
                    // transposed, [item][len][row] (a softmax feeding a product)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(2) var<storage, read> affine: array<f32>;   // weight[len], bias[len]
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

var<workgroup> partial: array<f32, 64>;

fn workgroup_sum(v: f32, lane: u32) -> f32 {
    partial[lane] = v;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lane < s) {
            partial[lane] += partial[lane + s];
        }
        workgroupBarrier();
    }
    let total = partial[0];
    workgroupBarrier();
    return total;
}

fn workgroup_max(v: f32, lane: u32) -> f32 {
    partial[lane] = v;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lane < s) {
            partial[lane] = max(partial[lane], partial[lane + s]);
        }
        workgroupBarrier();
    }
    let total = partial[0];
    workgroupBarrier();
    return total;
}

const HELD: u32 = 16u;

// Runs k < runs of the row: lane l's k-th is the four elements from 4 (l + 64 k).
var<private> held: array<vec4<f32>, HELD>;

fn run_start(k: u32, lane: u32) -> u32 {
    return 4u * (lane + 64u * k);
}

fn run_inside(k: u32, lane: u32) -> vec4<bool> {
    return vec4<u32>(run_start(k, lane)) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(p.len);
}

// The lane's runs of the row at `base_in`, times `scale`; elements past its end read
// `outside`.
fn hold_row(base_in: u32, lane: u32, runs: u32, scale: f32, outside: f32) {
    for (var k = 0u; k < runs; k++) {
        let v = load_run(base_in + run_start(k, lane)) * scale;
        held[k] = select(vec4<f32>(outside), v, run_inside(k, lane));
    }
}

// Where the window's row `row` goes: its element i at x + i * y (once per row, not
// per store).
fn row_out(row: u32) -> vec2<u32> {
    if (p.item_rows == 0u) {
        return vec2<u32>(p.out_base + row * p.len, 1u);
    }
    let item = row / p.item_rows;
    return vec2<u32>(p.out_base + item * p.len * p.item_rows + row % p.item_rows, p.item_rows);
}

// Run `v` of the row going to `out` (`row_out`) from element i, but its elements past
// the row's end.
fn store_run(out: vec2<u32>, i: u32, v: vec4<f32>) {
    let d = out.y;
    let o = out.x + i * d;
    if (i + 3u < p.len) {
        dst[o] = v.x;
        dst[o + d] = v.y;
        dst[o + 2u * d] = v.z;
        dst[o + 3u * d] = v.w;
        return;
    }
    for (var c = 0u; c < 4u; c++) {
        if (i + c < p.len) {
            dst[o + c * d] = v[c];
        }
    }
}

// Two passes over the held row (mean, then the biased variance about it) for accuracy.
fn layer_norm_held(base_in: u32, out: vec2<u32>, lane: u32) {
    let runs = (p.len + 255u) / 256u;
    hold_row(base_in, lane, runs, 1.0, 0.0);
    var s = 0.0;
    for (var k = 0u; k < runs; k++) {
        let v = held[k];
        s += (v.x + v.y) + (v.z + v.w);
    }
    let mean = workgroup_sum(s, lane) / f32(p.len);
    var s2 = 0.0;
    for (var k = 0u; k < runs; k++) {
        let d = select(vec4<f32>(0.0), held[k] - mean, run_inside(k, lane));
        s2 += (d.x * d.x + d.y * d.y) + (d.z * d.z + d.w * d.w);
    }
    let inv_std = inverseSqrt(workgroup_sum(s2, lane) / f32(p.len) + p.eps);
    for (var k = 0u; k < runs; k++) {
        let i = run_start(k, lane);
        var v = (held[k] - mean) * inv_std;
        if (p.has_affine != 0u) {
            // Reads past the row's end are discarded (and clamped to the binding).
            let w = vec4<f32>(affine[i], affine[i + 1u], affine[i + 2u], affine[i + 3u]);
            let j = p.len + i;
            let b = vec4<f32>(affine[j], affine[j + 1u], affine[j + 2u], affine[j + 3u]);
            v = fma(v, w, b);
        }
        store_run(out, i, v);
    }
}

fn softmax_held(base_in: u32, out: vec2<u32>, lane: u32) {
    let runs = (p.len + 255u) / 256u;
    hold_row(base_in, lane, runs, p.scale, minus_infinity());
    var m = minus_infinity();
    for (var k = 0u; k < runs; k++) {
        let v = held[k];
        m = max(m, max(max(v.x, v.y), max(v.z, v.w)));
    }
    let row_max = workgroup_max(m, lane);
    var s = 0.0;
    for (var k = 0u; k < runs; k++) {
        let e = exp(held[k] - row_max);
        held[k] = e;
        s += (e.x + e.y) + (e.z + e.w);
    }
    let inv_sum = 1.0 / workgroup_sum(s, lane);
    for (var k = 0u; k < runs; k++) {
        store_run(out, run_start(k, lane), held[k] * inv_sum);
    }
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let row = flat_workgroup(wg, nwg);
    if (row >= p.rows) {
        return;
    }
    let base_in = p.in_base + row * p.len;
    let out = row_out(row);
    if (p.len <= 256u * HELD) {
        if (p.op == 0u) {
            layer_norm_held(base_in, out, lane);
        } else {
            softmax_held(base_in, out, lane);
        }
        return;
    }
    let n = f32(p.len);
    if (p.op == 0u) {
        var s = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            s += load_one(base_in + i);
        }
        let mean = workgroup_sum(s, lane) / n;
        var s2 = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            let d = load_one(base_in + i) - mean;
            s2 += d * d;
        }
        let inv_std = inverseSqrt(workgroup_sum(s2, lane) / n + p.eps);
        for (var i = lane; i < p.len; i += 64u) {
            var v = (load_one(base_in + i) - mean) * inv_std;
            if (p.has_affine != 0u) {
                v = fma(v, affine[i], affine[p.len + i]);
            }
            dst[out.x + i * out.y] = v;
        }
    } else {
        var m = minus_infinity();
        for (var i = lane; i < p.len; i += 64u) {
            m = max(m, load_one(base_in + i) * p.scale);
        }
        let row_max = workgroup_max(m, lane);
        var s = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            s += exp(load_one(base_in + i) * p.scale - row_max);
        }
        let inv_sum = 1.0 / workgroup_sum(s, lane);
        for (var i = lane; i < p.len; i += 64u) {
            dst[out.x + i * out.y] = exp(load_one(base_in + i) * p.scale - row_max) * inv_sum;
        }
    }
}
