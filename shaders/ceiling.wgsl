// The driver's ceilings for `bench --kernels`, each lane reading and writing the vec4s
// `lanes` apart from its first (four of them: llvmpipe pays about a microsecond per
// workgroup, which one vec4 a lane measured instead of the memory): with `iterations`
// 0 a plain copy, the least work per byte a kernel can do, so that
// its GB/s bounds every memory-bound kernel's; else four independent vec4 FMA chains
// of that length on registers between the load and the store, whose GFLOP/s bounds
// every compute-bound kernel's.

struct Params {
    vec4s: u32,
    iterations: u32,
    lanes: u32,      // lanes in the dispatch
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    for (var i = flat_workgroup(wg, nwg) * 64u + lane; i < p.vec4s; i += p.lanes) {
        if (p.iterations == 0u) {
            dst[i] = src[i];
            continue;
        }
        var a = src[i];
        var b = a + 1.0;
        var c = a + 2.0;
        var d = a + 3.0;
        let m = vec4<f32>(0.999);
        let k = vec4<f32>(0.001);
        for (var n = 0u; n < p.iterations; n++) {
            a = fma(a, m, k);
            b = fma(b, m, k);
            c = fma(c, m, k);
            d = fma(d, m, k);
        }
        dst[i] = a + b + c + d;
    }
}
