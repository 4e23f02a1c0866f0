//! `shaders/resize.wgsl`: `F.interpolate` in nearest and bilinear modes.

use bytemuck::{Pod, Zeroable};

use super::wgsl;
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Limits, Pass, plane_passes};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static RESIZE: Shader = Shader {
    name: "resize",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/resize.wgsl")),
};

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
    /// PyTorch's `nearest`: output pixel `o` takes source pixel `floor(o * scale)`,
    /// `scale` being in / out (or 1 / `scale_factor`).
    Nearest,
    /// PyTorch's `bilinear`.
    Bilinear {
        /// PyTorch's `align_corners`: corner pixels' centres map onto each other
        /// (`true`), or the pixels' outer edges do (`false`, the default).
        align_corners: bool,
    },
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

impl Graph {
    /// `F.interpolate(x, size=(out_h, out_w))` or, with `scale_factor`, the size
    /// PyTorch derives from it (`floor(in * factor)`), using the factor for coordinates.
    pub fn resize(
        &mut self,
        label: &str,
        x: TensorId,
        size: [usize; 2],
        scale_factor: Option<[f64; 2]>,
        mode: ResizeMode,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let [out_h, out_w] = match scale_factor {
            Some([fh, fw]) => [
                (h as f64 * fh).floor() as usize,
                (w as f64 * fw).floor() as usize,
            ],
            None => size,
        };
        if out_h == 0 || out_w == 0 {
            return Err(Error::shape(
                label,
                format!("resize of {h}x{w} to {out_h}x{out_w}"),
            ));
        }
        let g = ResizeGeometry {
            batch: n,
            channels: c,
            h,
            w,
            out_h,
            out_w,
            mode,
            scale_factor,
        };
        self.add_node(label, g, vec![x], vec![n, c, out_h, out_w], 0)
    }
}

impl Op for ResizeGeometry {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let (g, input, output) = (self, io.input, io.output);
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
            &RESIZE,
            (input, output),
            g.batch,
            g.channels,
            (g.h * g.w, out_plane),
            out_plane,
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
}
