//! `shaders/rotate_equirect.wgsl`: an equirectangular map resampled under a rotation
//! (gravity alignment).

use bytemuck::{Pod, Zeroable};

use super::wgsl;
use crate::error::Result;
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Limits, Pass, plane_passes};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static ROTATE_EQUIRECT: Shader = Shader {
    name: "rotate_equirect",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/rotate_equirect.wgsl")),
};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct RotateParams {
    m: [[f32; 4]; 3],
    in_base: u32,
    out_base: u32,
    h: u32,
    w: u32,
    plane: u32,
    nearest: u32,
    _pad: [u32; 2],
}

/// Geometry of one rotation over NCHW maps.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RotateGeometry {
    pub batch: usize,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    /// Row-major: output ray r samples the input along `m * r`.
    pub m: [[f32; 3]; 3],
    pub nearest: bool,
}

impl Graph {
    /// An equirectangular `[N, C, H, W]` map under a rotation: output ray `r` shows the
    /// input along `m * r` (`m` row-major, in the frame of [`crate::geometry`]);
    /// bilinear with the seam wrapped, or `nearest` (depth maps).
    pub fn rotate_equirect(
        &mut self,
        label: &str,
        x: TensorId,
        m: [[f32; 3]; 3],
        nearest: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let g = RotateGeometry {
            batch: n,
            channels: c,
            h,
            w,
            m,
            nearest,
        };
        self.add_node(label, g, vec![x], vec![n, c, h, w], 0)
    }
}

impl Op for RotateGeometry {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let g = self;
        let plane = g.h * g.w;
        plane_passes(
            limits,
            node,
            &ROTATE_EQUIRECT,
            (io.input, io.output),
            g.batch,
            g.channels,
            (plane, plane),
            plane,
            |win| RotateParams {
                m: g.m.map(|[a, b, c]| [a, b, c, 0.0]),
                in_base: win.in_base,
                out_base: win.out_base,
                h: g.h as u32,
                w: g.w as u32,
                plane: plane as u32,
                nearest: u32::from(g.nearest),
                _pad: [0; 2],
            },
        )
    }
}
