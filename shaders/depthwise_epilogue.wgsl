// The depthwise kernels' epilogue (depthwise_conv2d.wgsl, depthwise_conv2d_tiled.wgsl,
// depthwise_conv2d_strips.wgsl; `p`, `channel`, `residual` and `dst` are the shared
// kernel's own and the tiled kernels' from depthwise_tiles.wgsl, with the same fields):
// the channel's bias and activation parameter, and output element `o` of the channel's
// reduction `sum` finished and stored.

// The bias and the activation's parameter (PReLU's slope, else ELU's alpha) of channel c.
fn channel_bias(c: u32) -> f32 {
    return channel[p.ch_base + c];
}

fn channel_alpha(c: u32) -> f32 {
    return select(p.elu_alpha, channel[p.alpha_base + p.ch_base + c], p.act == ACT_PRELU);
}

// Bias, the residual added before the activation (flag 4) or multiplied after it (8).
fn finish_output(o: u32, sum: f32, bias: f32, alpha: f32) {
    var v = sum + bias;
    if ((p.flags & 4u) != 0u) {
        v += residual[p.res_base + o];
    }
    v = activate(v, p.act, alpha);
    if ((p.flags & 8u) != 0u) {
        v *= residual[p.res_base + o];
    }
    dst[p.out_base + o] = v;
}
