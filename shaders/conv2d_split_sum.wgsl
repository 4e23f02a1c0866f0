// The gpu tier's sum of a split reduction (split.rs, `Split`): conv2d_tiled.wgsl wrote
// each part's partial sums of the output block, channel-major, `part_stride` apart,
// into the working memory bound as `src`; a thread adds one output element's parts in
// order and applies the epilogue (conv2d_params.wgsl) into `dst`. It reads no weights:
// binding `w` is unused, so its pipeline's layout lacks it and its pass binds nothing there.

@compute @workgroup_size(128)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) t: u32) {
    let width = p.cols.end_a;
    let pixels = p.rows * width;
    let e = flat_workgroup(wg, nwg) * 128u + t;
    if (e >= (p.cout - p.co_first) * pixels) {
        return;
    }
    let parts = (p.cin * p.win.k_h * p.win.k_w + p.k_part - 1u) / p.k_part;
    var y = 0.0;
    for (var part = 0u; part < parts; part++) {
        y += load_one(p.in_base + part * p.part_stride + e);
    }
    let co = p.co_first + e / pixels;
    let q = e % pixels;
    let c = p.ch_base + co;
    let alpha = select(p.elu_alpha, channel[p.alpha_base + c], p.act == ACT_PRELU);
    store_one(co, c, alpha, y, (q / width) * p.out_w + q % width);
}
