//! The dense kernels' parameters as `shaders/conv2d_params.wgsl` declares them, their
//! flags, and the column sweep (`Segments` of `shaders/conv_columns.wgsl`) that the cpu
//! tier's dense and depthwise kernels share. Apart because they mirror the shaders
//! field for field.

use bytemuck::{Pod, Zeroable};

use crate::error::Result;
use crate::graph::passes::spread;
use crate::kernels::WindowParams;

pub(super) const ACCUMULATE: u32 = 1;
pub(super) const EPILOGUE: u32 = 2;
pub(super) const RESIDUAL: u32 = 4;
pub(super) const GATE: u32 = 8;
/// conv2d_tiled.wgsl: a lane's 4 pixels are one aligned vec4 of the input (1x1 kernels).
pub(super) const INPUT_QUADS: u32 = 16;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct Conv2dParams {
    pub(super) win: WindowParams,
    pub(super) cols: Segments,
    pub(super) in_base: u32,
    pub(super) in_h: u32,
    pub(super) in_w: u32,
    pub(super) in_plane: u32,
    pub(super) cin: u32,
    pub(super) out_base: u32,
    pub(super) out_w: u32,
    pub(super) out_sc: u32,
    pub(super) out_sq: u32,
    pub(super) rows: u32,
    pub(super) w_base: u32,
    pub(super) ch_base: u32,
    pub(super) alpha_base: u32,
    pub(super) res_base: u32,
    pub(super) flags: u32,
    pub(super) act: u32,
    pub(super) elu_alpha: f32,
    pub(super) co_first: u32,
    pub(super) cout: u32,
    pub(super) w_group_stride: u32,
    pub(super) k_part: u32,
    pub(super) part_stride: u32,
}

/// One dispatch's sweep over the output columns (mirror of `Segments` in
/// shaders/conv_columns.wgsl): border path or not, ranges a and b as first column,
/// segments of 8 and end, and the pixels of range b's segments that range a covers.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(super) struct Segments {
    border: u32,
    col_a: u32,
    seg_a: u32,
    end_a: u32,
    col_b: u32,
    seg_b: u32,
    end_b: u32,
    skip_b: u32,
}

impl Segments {
    pub(super) fn new(
        border: u32,
        [col_a, seg_a, end_a]: [usize; 3],
        [col_b, seg_b, end_b]: [usize; 3],
        skip_b: usize,
    ) -> Self {
        let u = |v: usize| v as u32;
        Segments {
            border,
            col_a: u(col_a),
            seg_a: u(seg_a),
            end_a: u(end_a),
            col_b: u(col_b),
            seg_b: u(seg_b),
            end_b: u(end_b),
            skip_b: u(skip_b),
        }
    }

    /// Workgroups of 64 lanes for `rows` output rows, spread over x and y.
    pub(super) fn workgroups(&self, rows: usize, node: &str) -> Result<[u32; 2]> {
        let lanes = rows as u64 * u64::from(self.seg_a + self.seg_b);
        spread(lanes.div_ceil(64), node)
    }
}
