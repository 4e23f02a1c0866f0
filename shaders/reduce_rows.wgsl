// Row-wise reductions over the last dimension: layer norm and softmax. One workgroup
// per row; 64 lanes stride over the row and combine through workgroup memory.

struct Params {
    in_base: u32,
    out_base: u32,
    rows: u32,
    len: u32,      // row length (the normalised dimension)
    op: u32,       // 0 layer norm, 1 softmax
    eps: f32,
    has_affine: u32,
    scale: f32,    // softmax of the row times scale
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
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

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let row = flat_workgroup(wg, nwg);
    if (row >= p.rows) {
        return;
    }
    let base_in = p.in_base + row * p.len;
    let base_out = p.out_base + row * p.len;
    let n = f32(p.len);
    if (p.op == 0u) {
        // Two passes (mean, then the biased variance about it) for accuracy.
        var s = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            s += src[base_in + i];
        }
        let mean = workgroup_sum(s, lane) / n;
        var s2 = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            let d = src[base_in + i] - mean;
            s2 += d * d;
        }
        let inv_std = inverseSqrt(workgroup_sum(s2, lane) / n + p.eps);
        for (var i = lane; i < p.len; i += 64u) {
            var v = (src[base_in + i] - mean) * inv_std;
            if (p.has_affine != 0u) {
                v = fma(v, affine[i], affine[p.len + i]);
            }
            dst[base_out + i] = v;
        }
    } else {
        var m = -bitcast<f32>(0x7f800000u);
        for (var i = lane; i < p.len; i += 64u) {
            m = max(m, src[base_in + i] * p.scale);
        }
        let row_max = workgroup_max(m, lane);
        var s = 0.0;
        for (var i = lane; i < p.len; i += 64u) {
            s += exp(src[base_in + i] * p.scale - row_max);
        }
        let inv_sum = 1.0 / workgroup_sum(s, lane);
        for (var i = lane; i < p.len; i += 64u) {
            dst[base_out + i] = exp(src[base_in + i] * p.scale - row_max) * inv_sum;
        }
    }
}
