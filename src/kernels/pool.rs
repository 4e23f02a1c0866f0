//! `shaders/maxpool2d.wgsl`: max pooling with -inf (zeros mode), circular or reflect padding.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, Window2d, WindowParams, plane_passes};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct MaxPool2dParams {
    win: WindowParams,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    out_plane: u32,
}

/// Geometry of a pooling window over NCHW.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PoolGeometry {
    pub batch: usize,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub window: Window2d,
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
    plane_passes(
        limits,
        node,
        Kernel::MaxPool2d,
        (input, output),
        g.batch,
        g.channels,
        (g.h * g.w, out_plane),
        |win| MaxPool2dParams {
            in_base: win.in_base,
            in_h: g.h as u32,
            in_w: g.w as u32,
            in_plane: (g.h * g.w) as u32,
            out_base: win.out_base,
            out_w: g.out_w as u32,
            npix: out_plane as u32,
            out_plane: out_plane as u32,
            win: g.window.params(),
        },
    )
}
