//! `shaders/rotate_equirect.wgsl`: an equirectangular map resampled under a rotation
//! (gravity alignment).

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, plane_passes};
use crate::error::Result;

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

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &RotateGeometry,
    input: Buf,
    output: Buf,
) -> Result<Vec<Pass>> {
    let plane = g.h * g.w;
    plane_passes(
        limits,
        node,
        Kernel::RotateEquirect,
        (input, output),
        g.batch,
        g.channels,
        (plane, plane),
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
