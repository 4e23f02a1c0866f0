//! `shaders/maxpool2d.wgsl`: max pooling with -inf (zeros mode), circular or reflect padding.

use bytemuck::{Pod, Zeroable};

use super::{PadMode, Window2d, WindowParams, slide, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Limits, Pass, plane_passes};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static MAXPOOL2D: Shader = Shader {
    name: "maxpool2d",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/maxpool2d.wgsl")),
};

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

impl Graph {
    /// `nn.MaxPool2d` with per-axis padding mode (zeros = PyTorch's -inf padding).
    pub fn max_pool2d(
        &mut self,
        label: &str,
        x: TensorId,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        pad_mode: [PadMode; 2],
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        if padding[0] * 2 > kernel[0] || padding[1] * 2 > kernel[1] {
            return Err(Error::shape(
                label,
                "max-pool padding must be at most half the kernel",
            ));
        }
        let window = Window2d {
            kernel,
            stride: stride.map(|s| s.max(1)),
            pad: padding,
            pad_end: padding,
            mode: pad_mode,
        };
        let [out_h, out_w] = slide(label, [h, w], &window)?;
        let g = PoolGeometry {
            batch: n,
            channels: c,
            h,
            w,
            window,
            out_h,
            out_w,
        };
        self.add_node(label, g, vec![x], vec![n, c, out_h, out_w], 0)
    }
}

impl Op for PoolGeometry {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let g = self;
        let out_plane = g.out_h * g.out_w;
        plane_passes(
            limits,
            node,
            &MAXPOOL2D,
            (io.input, io.output),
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
}
