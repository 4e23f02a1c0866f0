//! The gpu tier's split reduction: a convolution with too few output tiles to fill a
//! large GPU reduces its input channels in parts side by side, then sums them through
//! the epilogue.

use super::blocks::{Steps, steps};
use super::geometry::ConvGeometry;
use super::params::{Conv2dParams, INPUT_QUADS};
use super::shaders::{CONV2D_SPLIT_SUM, CONV2D_TILED};
use crate::error::Result;
use crate::gpu::Tier;
use crate::graph::passes::{Binding, Buf, DUMMY, Limits, Pass, UNBOUND, dispatch, spread};

/// The gpu tier splits the reduction of a convolution with fewer output tiles than
/// fill a large GPU (an H100 has 132 SMs, each running several workgroups) into parts
/// run side by side, each writing partial sums into the working memory; one more pass
/// adds them in order and applies the epilogue.
const FILL_WORKGROUPS: u64 = 512;
/// The least reduction length (input channels x taps) of one part, and the most parts.
const PART_MIN_K: u64 = 256;
const MAX_PARTS: u64 = 16;
/// Output pixels and channels of a gpu-tier workgroup's tile (conv2d_tiled.wgsl).
const TILE_PX: u64 = 64;
const TILE_CO: u64 = 64;

/// A gpu-tier convolution's reduction split into `parts` of `k_part` indices each, run
/// side by side ([`FILL_WORKGROUPS`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Split {
    pub parts: u64,
    pub k_part: u64,
}

impl Split {
    /// How the gpu tier splits `g`'s reduction, if it does: where one window of input
    /// channels and one block of output channels per batch item and group leave too
    /// few tiles for a large GPU, the reduction is long enough to share, and the
    /// partial sums fit one binding.
    pub fn of(limits: &Limits, g: &ConvGeometry) -> Option<Split> {
        if limits.tier != Tier::Gpu || g.is_depthwise() || g.upsample_rows {
            return None;
        }
        let (cin_g, cout_g) = ((g.cin / g.groups) as u64, (g.cout / g.groups) as u64);
        let Steps { ci_step, co_step } = steps(limits, "", g).ok()?;
        if ci_step < cin_g || co_step < cout_g {
            return None;
        }
        let out_plane = (g.out_h * g.out_w) as u64;
        let workgroups = out_plane.div_ceil(TILE_PX) * cout_g.div_ceil(TILE_CO);
        let k_total = cin_g * g.window.taps() as u64;
        let parts = FILL_WORKGROUPS
            .div_ceil(workgroups)
            .min(k_total / PART_MIN_K)
            .min(MAX_PARTS)
            .min(limits.window_elems() / (cout_g * out_plane));
        if parts < 2 {
            return None;
        }
        // Whole steps of the kernel's reduction (8) per part.
        let k_part = k_total.div_ceil(parts).next_multiple_of(8);
        Some(Split {
            parts: k_total.div_ceil(k_part),
            k_part,
        })
    }

    /// Floats of partial sums of one output block: every part's, channel-major.
    pub fn scratch(&self, g: &ConvGeometry) -> u64 {
        self.parts * (g.cout / g.groups * g.out_h * g.out_w) as u64
    }

    /// The two passes that replace an output block's pass `params` (bound to `input,
    /// weights, channel, residual, output`, dispatched over `workgroups`): every part's
    /// partial sums into the working memory side by side, then their sum through the
    /// epilogue into the output.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn passes(
        &self,
        limits: &Limits,
        node: &str,
        g: &ConvGeometry,
        params: Conv2dParams,
        [input, weights, channel, residual, output]: [Binding; 5],
        [wx, wy, wz]: [u32; 3],
        scratch: Buf,
    ) -> Result<[Pass; 2]> {
        let sums = self.scratch(g);
        let per_part = sums / self.parts;
        let (partials, _) = limits.window(scratch, 0, sums);
        let common = Conv2dParams {
            k_part: self.k_part as u32,
            part_stride: per_part as u32,
            ..params
        };
        let partial = Conv2dParams {
            out_base: 0,
            out_w: g.out_w as u32,
            out_sc: (g.out_h * g.out_w) as u32,
            out_sq: 1,
            res_base: 0,
            flags: params.flags & INPUT_QUADS,
            ..common
        };
        let sum = Conv2dParams {
            in_base: 0,
            ..common
        };
        let [sx, sy] = spread(per_part.div_ceil(128), node)?;
        Ok([
            dispatch(
                &CONV2D_TILED,
                &partial,
                vec![input, weights, channel, DUMMY, partials],
                [wx, wy, wz * self.parts as u32],
            ),
            dispatch(
                &CONV2D_SPLIT_SUM,
                &sum,
                vec![partials, UNBOUND, channel, residual, output],
                [sx, sy, 1],
            ),
        ])
    }
}
