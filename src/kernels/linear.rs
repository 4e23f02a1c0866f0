//! `shaders/linear.wgsl`: `nn.Linear` over rows of features.

use bytemuck::{Pod, Zeroable};

use super::{
    Activation, Buf, Kernel, Limits, Pass, UNIFORM_WINDOW, dispatch, items_per_window, spread,
    whole,
};
use crate::error::Result;

/// Output features per dispatch (`acc` in the shader).
const OUT_GROUP: usize = 32;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct LinearParams {
    x_base: u32,
    x_stride: u32,
    k: u32,
    rows: u32,
    out_base: u32,
    out_stride: u32,
    cout: u32,
    w_base: u32,
    ch_base: u32,
    alpha_base: u32,
    flags: u32,
    act: u32,
    elu_alpha: f32,
    _pad: [u32; 3],
}

/// Shape of `y[rows, n] = x[rows, k] W^T + b`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LinearGeometry {
    pub rows: usize,
    pub k: usize,
    pub n: usize,
}

impl LinearGeometry {
    pub fn flops(&self) -> u64 {
        2 * (self.rows * self.k * self.n) as u64
    }
}

/// Re-lays `W (n, k)` as `[n_group][k/4][OUT_GROUP]` vec4s along k (k padded to a
/// multiple of 4 with zeros), then a uniform window's worth of zeros.
pub(crate) fn linear_weights(w: &[f32], n: usize, k: usize) -> Vec<f32> {
    let k4 = k.div_ceil(4);
    let groups = n.div_ceil(OUT_GROUP);
    let mut out = vec![0.0; groups * k4 * OUT_GROUP * 4 + UNIFORM_WINDOW as usize / 4];
    for o in 0..n {
        let (grp, lane) = (o / OUT_GROUP, o % OUT_GROUP);
        for j in 0..k {
            out[((grp * k4 + j / 4) * OUT_GROUP + lane) * 4 + j % 4] = w[o * k + j];
        }
    }
    out
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &LinearGeometry,
    (input, weights, channel, output): (Buf, Buf, Buf, Buf),
    act: &Activation,
) -> Result<Vec<Pass>> {
    let (rows, k, n) = (g.rows as u64, g.k as u64, g.n as u64);
    items_per_window(
        limits,
        rows * k + 8,
        node,
        "a linear layer's input must fit one binding",
    )?;
    items_per_window(
        limits,
        rows * n,
        node,
        "a linear layer's output must fit one binding",
    )?;
    let k4 = k.div_ceil(4);
    // Features per pass: whole vec4s of all 32 outputs in one uniform window.
    let k_step = 4 * (limits.uniform_window_elems() / (4 * OUT_GROUP as u64));
    let slopes = !act.slopes(g.n, node)?.is_empty();
    let channel = whole(channel, g.n * if slopes { 2 } else { 1 });
    let (x_bind, x_base) = limits.window(input, 0, rows * k + 8);
    let (out_bind, out_base) = limits.window(output, 0, rows * n);
    let [wx, wy] = spread(rows.div_ceil(64), node)?;
    let mut passes = Vec::new();
    for grp in 0..n.div_ceil(OUT_GROUP as u64) {
        let n0 = grp * OUT_GROUP as u64;
        let windows: Vec<u64> = (0..k).step_by(k_step as usize).collect();
        for (i, &k0) in windows.iter().enumerate() {
            let (w_bind, w_base) =
                limits.uniform_window(weights, (grp * k4 + k0 / 4) * OUT_GROUP as u64 * 4);
            let mut flags = if i > 0 { 1 } else { 0 };
            if i + 1 == windows.len() {
                flags |= 2;
            }
            let params = LinearParams {
                x_base: x_base + k0 as u32,
                x_stride: k as u32,
                k: k_step.min(k - k0) as u32,
                rows: rows as u32,
                out_base: out_base + n0 as u32,
                out_stride: n as u32,
                cout: (OUT_GROUP as u64).min(n - n0) as u32,
                w_base,
                ch_base: n0 as u32,
                alpha_base: if slopes { g.n as u32 } else { 0 },
                flags,
                act: act.code(),
                elu_alpha: act.elu_alpha(),
                _pad: [0; 3],
            };
            passes.push(dispatch(
                Kernel::Linear,
                &params,
                vec![x_bind, w_bind, channel, out_bind],
                [wx, wy, 1],
            ));
        }
    }
    Ok(passes)
}
