//! Max pooling with -inf (zeros mode), circular or reflect padding:
//! `shaders/maxpool2d_runs.wgsl` on the cpu tier (a lane per run of 8 outputs),
//! `maxpool2d.wgsl` on the gpu tier (a lane per output).

use bytemuck::{Pod, Zeroable};

use super::{INPUT_BUFFER, PadMode, VEC4_LOADS, Window2d, WindowParams, slide, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Limits, Pass, plane_passes};
use crate::graph::{Graph, NodeIo, Op, TensorId};

const PARAMS: &str = include_str!("../../shaders/maxpool2d_params.wgsl");

pub(crate) static MAXPOOL2D: Shader = Shader {
    name: "maxpool2d",
    tiers: &[Tier::Gpu],
    source: |_| wgsl(&[PARAMS], include_str!("../../shaders/maxpool2d.wgsl")),
};

pub(crate) static MAXPOOL2D_RUNS: Shader = Shader {
    name: "maxpool2d_runs",
    tiers: &[Tier::Cpu],
    source: |_| {
        wgsl(
            &[PARAMS, INPUT_BUFFER, VEC4_LOADS],
            include_str!("../../shaders/maxpool2d_runs.wgsl"),
        )
    },
};

/// Outputs per lane of the cpu tier's kernel.
const RUN: usize = 8;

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
    lanes: u32,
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
        let (shader, lanes) = match limits.tier {
            Tier::Cpu => (&MAXPOOL2D_RUNS, g.out_h * g.out_w.div_ceil(RUN)),
            Tier::Gpu => (&MAXPOOL2D, out_plane),
        };
        plane_passes(
            limits,
            node,
            shader,
            (io.input, io.output),
            g.batch,
            g.channels,
            (g.h * g.w, out_plane),
            lanes,
            |win| MaxPool2dParams {
                in_base: win.in_base,
                in_h: g.h as u32,
                in_w: g.w as u32,
                in_plane: (g.h * g.w) as u32,
                out_base: win.out_base,
                out_w: g.out_w as u32,
                lanes: lanes as u32,
                out_plane: out_plane as u32,
                win: g.window.params(),
            },
        )
    }
}
