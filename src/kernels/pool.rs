//! `shaders/maxpool2d.wgsl`: max pooling with -inf (zeros mode), circular or reflect padding.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, PadMode, Pass, dispatch, plane_windows, spread};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct MaxPool2dParams {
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
}

/// Geometry of a pooling window over NCHW.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PoolGeometry {
    pub batch: usize,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub pad: [usize; 2],
    pub mode: [PadMode; 2],
    pub out_h: usize,
    pub out_w: usize,
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &PoolGeometry,
    input: Buf,
    output: Buf,
) -> Result<Vec<Pass>> {
    let out_plane = g.out_h * g.out_w;
    let [wx, wy] = spread((out_plane as u64).div_ceil(64), node)?;
    let windows = plane_windows(
        limits,
        node,
        (input, output, None),
        g.batch,
        g.channels,
        g.h * g.w,
        out_plane,
    )?;
    Ok(windows
        .into_iter()
        .map(|win| {
            let params = MaxPool2dParams {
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
            };
            dispatch(
                Kernel::MaxPool2d,
                &params,
                vec![win.input, win.output],
                [wx, wy, win.channels as u32],
            )
        })
        .collect())
}
