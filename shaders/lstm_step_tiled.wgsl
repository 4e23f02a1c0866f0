// The gpu tier's LSTM step (the recurrence: lstm_params.wgsl): a workgroup of 128
// threads updates 8 hidden units of one direction, 16 lanes per unit. The lanes of a
// unit split each of its four W_hh rows into interleaved vec4s, so that they read 256
// contiguous bytes at a time (the cpu tier's lane per unit reads rows kilobytes apart),
// and the many more workgroups fill a GPU: H = 512 gives 128 per step. Their partial
// sums meet in workgroup memory.
//
// A step is still one dispatch: a persistent kernel would need a barrier across
// workgroups, which WGSL lacks, and one workgroup per direction would stream all of
// W_hh (4 MiB at H = 512) through one compute unit at every step.

@group(0) @binding(2) var<storage, read> w_hh: array<vec4<f32>>;

fn w_hh_at(i: u32) -> vec4<f32> {
    return w_hh[i];
}

// W_hh x for the four gate rows starting at vec4 `at`, `stride` vec4s apart.
fn gate_dots(at: u32, stride: u32, x: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(dot(w_hh_at(at), x), dot(w_hh_at(at + stride), x),
                     dot(w_hh_at(at + 2u * stride), x), dot(w_hh_at(at + 3u * stride), x));
}

const UNITS: u32 = 8u;
const LANES: u32 = 16u;

var<workgroup> partial: array<vec4<f32>, 128>; // [unit][lane] gate sums

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let dir = wg.y;
    let h = p.hidden;
    // Units past H compute unit H-1 again (their reads stay in range) and write nothing.
    let unit = wg.x * UNITS + t / LANES;
    let j = min(unit, h - 1u);
    let lane = t % LANES;
    let time = step_time(dir);
    var s = vec4<f32>(0.0);
    if (p.step > 0u) {
        let hp = previous_h(time, dir);
        let stride = gate_stride();
        let row = w_row(dir, j);
        for (var m = lane; m < h / 4u; m += LANES) {
            s += gate_dots(row + m, stride, seq4(hp + m));
        }
    }
    partial[t] = s;
    workgroupBarrier();
    if (lane == 0u) {
        var sum = gate_inputs(time, dir, j);
        for (var i = 0u; i < LANES; i++) {
            sum += partial[t + i];
        }
        update_unit(dir, time, j, sum, unit < h);
    }
}
