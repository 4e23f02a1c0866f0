//! `shaders/resize.wgsl`: `F.interpolate` in nearest and bilinear modes.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, plane_passes};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct ResizeParams {
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    npix: u32,
    out_plane: u32,
    scale_h: f32,
    scale_w: f32,
    mode: u32,
    align_corners: u32,
}

/// Interpolation mode of [`crate::graph::Graph::resize`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    Nearest,
    Bilinear { align_corners: bool },
}

/// Geometry of one resize over NCHW.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ResizeGeometry {
    pub batch: usize,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub out_h: usize,
    pub out_w: usize,
    pub mode: ResizeMode,
    /// `scale_factor` as given to PyTorch, if the call gave one instead of a size.
    pub scale_factor: Option<[f64; 2]>,
}

/// PyTorch's per-axis source scale (`area_pixel_compute_scale`), in f32 as it uses.
fn source_scale(input: usize, output: usize, align_corners: bool, factor: Option<f64>) -> f32 {
    if align_corners {
        if output > 1 {
            (input as f32 - 1.0) / (output as f32 - 1.0)
        } else {
            0.0
        }
    } else {
        match factor {
            Some(f) => (1.0 / f) as f32,
            None => input as f32 / output as f32,
        }
    }
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &ResizeGeometry,
    input: Buf,
    output: Buf,
) -> Result<Vec<Pass>> {
    let out_plane = g.out_h * g.out_w;
    let (mode, align) = match g.mode {
        ResizeMode::Nearest => (0, false),
        ResizeMode::Bilinear { align_corners } => (1, align_corners),
    };
    let factor = |axis: usize| g.scale_factor.map(|f| f[axis]);
    let scale_h = source_scale(g.h, g.out_h, align, factor(0));
    let scale_w = source_scale(g.w, g.out_w, align, factor(1));
    plane_passes(
        limits,
        node,
        Kernel::Resize,
        (input, output),
        g.batch,
        g.channels,
        (g.h * g.w, out_plane),
        |win| ResizeParams {
            in_base: win.in_base,
            in_h: g.h as u32,
            in_w: g.w as u32,
            in_plane: (g.h * g.w) as u32,
            out_base: win.out_base,
            out_w: g.out_w as u32,
            npix: out_plane as u32,
            out_plane: out_plane as u32,
            scale_h,
            scale_w,
            mode,
            align_corners: u32::from(align),
        },
    )
}
