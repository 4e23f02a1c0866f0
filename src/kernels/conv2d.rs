//! `shaders/conv2d.wgsl`: direct convolution with fused epilogue, and linear layers
//! as 1x1 convolutions over rows. `depthwise_conv2d.wgsl` handles groups == channels.

use bytemuck::{Pod, Zeroable};

use super::{
    Activation, Buf, DUMMY, Kernel, Limits, PadMode, Pass, dispatch, items_per_window,
    plane_windows, spread, whole,
};
use crate::error::Result;

/// Output channels per workgroup (16 lanes x vec4); the weight layout's block size.
pub(crate) const CO_BLOCK: usize = 64;
/// Output pixels per workgroup (`PX` in the shader).
const PX: u64 = 16;

const ACCUMULATE: u32 = 1;
const EPILOGUE: u32 = 2;
const RESIDUAL: u32 = 4;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct Conv2dParams {
    in_base: u32,
    in_h: u32,
    in_w: u32,
    cin: u32,
    in_sc: u32,
    in_sy: u32,
    in_sx: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    cout: u32,
    out_sc: u32,
    out_sq: u32,
    w_base: u32,
    w_cin: u32,
    ci_offset: u32,
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
    ch_base: u32,
    alpha_base: u32,
    res_base: u32,
    flags: u32,
    act: u32,
    elu_alpha: f32,
    tiles: u32,
    _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct DepthwiseConv2dParams {
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    out_plane: u32,
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
    ch_base: u32,
    alpha_base: u32,
    act: u32,
    elu_alpha: f32,
    res_base: u32,
    flags: u32,
    groups: u32,
    _pad: u32,
}

/// Geometry of one convolution over a batch of NCHW tensors.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvGeometry {
    pub batch: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub groups: usize,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub pad: [usize; 2],
    pub mode: [PadMode; 2],
    pub out_h: usize,
    pub out_w: usize,
}

impl ConvGeometry {
    pub fn is_depthwise(&self) -> bool {
        self.groups > 1 && self.groups == self.cin && self.groups == self.cout
    }

    pub fn flops(&self) -> u64 {
        2 * (self.batch * self.cout * self.out_h * self.out_w) as u64
            * (self.cin / self.groups * self.kernel[0] * self.kernel[1]) as u64
    }
}

/// Memory layout of the convolved tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Layout {
    /// NCHW activations.
    Planar,
    /// A linear layer: rows of features, `[rows, features]` in and out; `w` = rows.
    Rows,
}

/// The buffers a convolution reads and writes.
pub(crate) struct ConvBuffers {
    pub input: Buf,
    pub weights: Buf,
    /// Bias of every output channel, then the PReLU slopes when the activation has them.
    pub channel: Buf,
    pub residual: Option<Buf>,
    pub output: Buf,
}

/// Re-lays PyTorch weights `(Cout, Cin/groups, kH, kW)` as
/// `[group][co_block][tap][ci][CO_BLOCK]` (zero-filled past Cout), the layout in which
/// each lane's four output channels are one contiguous vec4 and any range of channel
/// blocks is contiguous (so weights larger than a binding split by blocks).
pub(crate) fn block_weights(
    w: &[f32],
    cout: usize,
    cin_g: usize,
    taps: usize,
    groups: usize,
) -> Vec<f32> {
    let cout_g = cout / groups;
    let blocks = cout_g.div_ceil(CO_BLOCK);
    let mut out = vec![0.0; groups * blocks * taps * cin_g * CO_BLOCK];
    for co in 0..cout {
        let (g, c) = (co / cout_g, co % cout_g);
        let (block, lane) = (c / CO_BLOCK, c % CO_BLOCK);
        for ci in 0..cin_g {
            for tap in 0..taps {
                let dst = (((g * blocks + block) * taps + tap) * cin_g + ci) * CO_BLOCK + lane;
                out[dst] = w[(co * cin_g + ci) * taps + tap];
            }
        }
    }
    out
}

/// The channel buffer: bias (zeros when absent), then PReLU slopes if any.
pub(crate) fn channel_values(bias: Option<&[f32]>, cout: usize, slopes: &[f32]) -> Vec<f32> {
    let mut v = bias.map_or_else(|| vec![0.0; cout], <[f32]>::to_vec);
    v.extend_from_slice(slopes);
    v
}

/// Plans the passes of a dense or grouped (not depthwise) convolution.
pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &ConvGeometry,
    layout: Layout,
    bufs: &ConvBuffers,
    act: &Activation,
) -> Result<Vec<Pass>> {
    let cin_g = g.cin / g.groups;
    let cout_g = g.cout / g.groups;
    let taps = g.kernel[0] * g.kernel[1];
    let blocks = cout_g.div_ceil(CO_BLOCK);
    let block_len = (taps * cin_g * CO_BLOCK) as u64;
    let (in_plane, out_plane) = ((g.h * g.w) as u64, (g.out_h * g.out_w) as u64);
    // Channel and pixel strides of each layout; per-channel window sizes.
    let (in_sc, in_sy, in_sx, out_sc, out_sq, in_per_ch, out_per_ch) = match layout {
        Layout::Planar => (in_plane, g.w as u64, 1, out_plane, 1, in_plane, out_plane),
        // Rows are interleaved: a window holds every channel of every row.
        Layout::Rows => (1, 0, g.cin as u64, 1, g.cout as u64, 0, 0),
    };
    let (ci_step, co_blocks_step) = match layout {
        Layout::Planar => (
            items_per_window(
                limits,
                in_per_ch,
                node,
                "one input channel plane must fit a binding",
            )?,
            items_per_window(
                limits,
                block_len.max(CO_BLOCK as u64 * out_per_ch),
                node,
                "one block of 64 output channels must fit a binding",
            )?,
        ),
        Layout::Rows => {
            for (n, what) in [
                (
                    in_plane * g.cin as u64,
                    "a linear layer's input must fit one binding",
                ),
                (
                    out_plane * g.cout as u64,
                    "a linear layer's output must fit one binding",
                ),
            ] {
                items_per_window(limits, n, node, what)?;
            }
            (
                g.cin as u64,
                items_per_window(
                    limits,
                    block_len,
                    node,
                    "one block of 64 weight rows must fit a binding",
                )?,
            )
        }
    };
    let slopes = !act.slopes(g.cout, node)?.is_empty();
    let channel = whole(bufs.channel, g.cout * if slopes { 2 } else { 1 });
    let ci_windows: Vec<(u64, u64)> = (0..cin_g as u64)
        .step_by(ci_step as usize)
        .map(|c0| (c0, ci_step.min(cin_g as u64 - c0)))
        .collect();
    let tiles = out_plane.div_ceil(PX);
    let [wx, wy] = spread(tiles, node)?;
    let mut passes = Vec::new();
    for b in 0..g.batch as u64 {
        let in_item = b * (g.cin as u64) * in_plane;
        let out_item = b * (g.cout as u64) * out_plane;
        for grp in 0..g.groups {
            for bl0 in (0..blocks as u64).step_by(co_blocks_step as usize) {
                let nb = co_blocks_step.min(blocks as u64 - bl0);
                let co0 = bl0 * CO_BLOCK as u64;
                let nco = (nb * CO_BLOCK as u64).min(cout_g as u64 - co0);
                let co_global = (grp * cout_g) as u64 + co0;
                let (out_bind, out_base, res_bind, res_base) = match layout {
                    Layout::Planar => {
                        let start = out_item + co_global * out_plane;
                        let (ob, base) = limits.window(bufs.output, start, nco * out_plane);
                        let (rb, rbase) = bufs
                            .residual
                            .map_or((DUMMY, 0), |r| limits.window(r, start, nco * out_plane));
                        (ob, base, rb, rbase)
                    }
                    Layout::Rows => {
                        let n = out_plane * g.cout as u64;
                        let (ob, _) = limits.window(bufs.output, 0, n);
                        let rb = bufs.residual.map_or(DUMMY, |r| limits.window(r, 0, n).0);
                        (ob, co_global as u32, rb, co_global as u32)
                    }
                };
                let w_start = ((grp * blocks) as u64 + bl0) * block_len;
                let (w_bind, w_base) = limits.window(bufs.weights, w_start, nb * block_len);
                for (i, &(ci0, nci)) in ci_windows.iter().enumerate() {
                    let ci_global = (grp * cin_g) as u64 + ci0;
                    let (in_bind, in_base) = match layout {
                        Layout::Planar => limits.window(
                            bufs.input,
                            in_item + ci_global * in_plane,
                            nci * in_plane,
                        ),
                        Layout::Rows => {
                            let (ib, _) = limits.window(bufs.input, 0, in_plane * g.cin as u64);
                            (ib, ci_global as u32)
                        }
                    };
                    let last = i + 1 == ci_windows.len();
                    let mut flags = if i > 0 { ACCUMULATE } else { 0 };
                    if last {
                        flags |= EPILOGUE;
                        if bufs.residual.is_some() {
                            flags |= RESIDUAL;
                        }
                    }
                    let params = Conv2dParams {
                        in_base,
                        in_h: g.h as u32,
                        in_w: g.w as u32,
                        cin: nci as u32,
                        in_sc: in_sc as u32,
                        in_sy: in_sy as u32,
                        in_sx: in_sx as u32,
                        out_base,
                        out_w: g.out_w as u32,
                        npix: out_plane as u32,
                        cout: nco as u32,
                        out_sc: out_sc as u32,
                        out_sq: out_sq as u32,
                        w_base: w_base / 4,
                        w_cin: cin_g as u32,
                        ci_offset: ci0 as u32,
                        k_h: g.kernel[0] as u32,
                        k_w: g.kernel[1] as u32,
                        stride_h: g.stride[0] as u32,
                        stride_w: g.stride[1] as u32,
                        pad_h: g.pad[0] as i32,
                        pad_w: g.pad[1] as i32,
                        mode_h: g.mode[0].code(),
                        mode_w: g.mode[1].code(),
                        ch_base: co_global as u32,
                        alpha_base: if slopes { g.cout as u32 } else { 0 },
                        res_base,
                        flags,
                        act: act.code(),
                        elu_alpha: act.elu_alpha(),
                        tiles: tiles as u32,
                        _pad: 0,
                    };
                    passes.push(dispatch(
                        Kernel::Conv2d,
                        &params,
                        vec![in_bind, w_bind, channel, res_bind, out_bind],
                        [wx, wy, nb as u32],
                    ));
                }
            }
        }
    }
    Ok(passes)
}

/// Plans a depthwise convolution: weights `(C, 1, kH, kW)` as given by PyTorch.
pub(crate) fn plan_depthwise(
    limits: &Limits,
    node: &str,
    g: &ConvGeometry,
    bufs: &ConvBuffers,
    act: &Activation,
) -> Result<Vec<Pass>> {
    let out_plane = (g.out_h * g.out_w) as u64;
    let slopes = !act.slopes(g.cout, node)?.is_empty();
    let channel = whole(bufs.channel, g.cout * if slopes { 2 } else { 1 });
    let weights = whole(bufs.weights, g.cout * g.kernel[0] * g.kernel[1]);
    let groups = out_plane.div_ceil(64);
    let [wx, wy] = spread(groups, node)?;
    let windows = plane_windows(
        limits,
        node,
        (bufs.input, bufs.output, bufs.residual),
        g.batch,
        g.cin,
        g.h * g.w,
        g.out_h * g.out_w,
    )?;
    let mut passes = Vec::new();
    for win in windows {
        let (res_bind, res_base) = win.like_output.unwrap_or((DUMMY, 0));
        let params = DepthwiseConv2dParams {
            in_base: win.in_base,
            in_h: g.h as u32,
            in_w: g.w as u32,
            in_plane: (g.h * g.w) as u32,
            out_base: win.out_base,
            out_w: g.out_w as u32,
            npix: out_plane as u32,
            out_plane: out_plane as u32,
            k_h: g.kernel[0] as u32,
            k_w: g.kernel[1] as u32,
            stride_h: g.stride[0] as u32,
            stride_w: g.stride[1] as u32,
            pad_h: g.pad[0] as i32,
            pad_w: g.pad[1] as i32,
            mode_h: g.mode[0].code(),
            mode_w: g.mode[1].code(),
            ch_base: win.first as u32,
            alpha_base: if slopes { g.cout as u32 } else { 0 },
            act: act.code(),
            elu_alpha: act.elu_alpha(),
            res_base,
            flags: if bufs.residual.is_some() { RESIDUAL } else { 0 },
            groups: groups as u32,
            _pad: 0,
        };
        passes.push(dispatch(
            Kernel::DepthwiseConv2d,
            &params,
            vec![win.input, weights, channel, res_bind, win.output],
            [wx, wy, win.channels as u32],
        ));
    }
    Ok(passes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_layout_places_each_weight_once() {
        let (cout, cin, taps) = (70, 3, 2);
        let w: Vec<f32> = (0..cout * cin * taps).map(|i| i as f32 + 1.0).collect();
        let b = block_weights(&w, cout, cin, taps, 1);
        assert_eq!(b.len(), 2 * taps * cin * CO_BLOCK);
        // co 65 (block 1, lane 1), ci 2, tap 1
        let want = w[(65 * cin + 2) * taps + 1];
        assert_eq!(b[((taps + 1) * cin + 2) * CO_BLOCK + 1], want);
        assert_eq!(b.iter().filter(|&&v| v != 0.0).count(), w.len());
    }

    #[test]
    fn window_is_aligned_and_covers_the_range() {
        let l = Limits {
            max_binding: 1 << 20,
            alignment: 256,
        };
        let (b, base) = l.window(Buf::Dummy, 1000, 77);
        assert_eq!(b.offset % 256, 0);
        assert_eq!(b.offset / 4 + u64::from(base), 1000);
        assert!(b.offset + b.size >= (1000 + 77) * 4);
    }
}
