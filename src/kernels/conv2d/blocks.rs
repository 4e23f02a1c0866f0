//! How a convolution is cut into passes that its bindings hold: blocks of output
//! channels, windows of input channels, and the interior and border sweeps over a
//! row's columns. Shared by the dense and depthwise plans and the gpu tier's split.

use super::geometry::{ConvGeometry, OutLayout};
use super::params::Segments;
use super::weights::CO_GROUP;
use crate::error::Result;
use crate::graph::passes::{Limits, items_per_window};

/// Output pixels per lane (two vec4s).
const SEGMENT: usize = 8;

/// Output columns `first .. end` whose reads never cross the left or right edge
/// (stride 1 or 2); the other columns go through the border path.
fn interior_columns(g: &ConvGeometry) -> (usize, usize) {
    let (sw, pw, kw) = (g.window.stride[1], g.window.pad[1], g.window.kernel[1]);
    if sw > 2 || g.w + pw < kw {
        return (0, 0);
    }
    let first = pw.div_ceil(sw).min(g.out_w);
    let end = ((g.w + pw - kw) / sw + 1).min(g.out_w);
    (first, end.max(first))
}

/// One pass's slice of the output: batch item, group, the channel groups of 32
/// `co_group .. co_group + groups` (one per workgroup z), and the channels
/// `co0 .. co0 + n` of them written (counted from the first group's lane 0).
pub(super) struct OutputBlock {
    pub(super) batch: u64,
    pub(super) group: usize,
    pub(super) co_group: usize,
    pub(super) groups: usize,
    pub(super) co0: u64,
    pub(super) n: u64,
}

impl ConvGeometry {
    /// Blocks of at most `step` channels: whole channel groups when `step >= 32`,
    /// else slices of one group (output planes too large for 32 in one binding).
    pub(super) fn output_blocks(&self, step: u64) -> Vec<OutputBlock> {
        let cout_g = (self.cout / self.groups) as u64;
        let co_groups = cout_g.div_ceil(CO_GROUP as u64) as usize;
        let mut blocks = Vec::new();
        for batch in 0..self.batch as u64 {
            for group in 0..self.groups {
                if step >= CO_GROUP as u64 {
                    let per_pass = (step / CO_GROUP as u64) as usize;
                    for co_group in (0..co_groups).step_by(per_pass) {
                        let groups = per_pass.min(co_groups - co_group);
                        let first = (co_group * CO_GROUP) as u64;
                        let n = (groups as u64 * CO_GROUP as u64).min(cout_g - first);
                        blocks.push(OutputBlock {
                            batch,
                            group,
                            co_group,
                            groups,
                            co0: 0,
                            n,
                        });
                    }
                } else {
                    for co_group in 0..co_groups {
                        let first = (co_group * CO_GROUP) as u64;
                        for co0 in (0..CO_GROUP as u64)
                            .step_by(step as usize)
                            .take_while(|c| first + c < cout_g)
                        {
                            let n = step.min(cout_g - first - co0);
                            blocks.push(OutputBlock {
                                batch,
                                group,
                                co_group,
                                groups: 1,
                                co0,
                                n,
                            });
                        }
                    }
                }
            }
        }
        blocks
    }
}

/// The interior sweep (if any) and the border sweep (if any) of a row. The interior
/// is whole segments from its first column plus, when its width is not a multiple
/// of 8, one tail segment ending at its last column that skips what it overlaps.
pub(super) fn sweeps(g: &ConvGeometry) -> Vec<Segments> {
    let (first, end) = interior_columns(g);
    let mut sweeps = Vec::new();
    let (interior_first, interior_end) = if end - first >= SEGMENT {
        let segs = (end - first) / SEGMENT;
        let rest = (end - first) % SEGMENT;
        let tail = usize::from(rest > 0);
        sweeps.push(Segments::new(
            0,
            [first, segs, first + SEGMENT * segs],
            [end - SEGMENT, tail, end],
            SEGMENT - rest,
        ));
        (first, end)
    } else {
        (0, 0)
    };
    let left = interior_first.div_ceil(SEGMENT);
    let right = (g.out_w - interior_end).div_ceil(SEGMENT);
    if left + right > 0 {
        sweeps.push(Segments::new(
            1,
            [0, left, interior_first],
            [interior_end, right, g.out_w],
            0,
        ));
    }
    sweeps
}

/// Input channels reduced and output channels written per pass of a dense or grouped
/// convolution.
pub(super) struct Steps {
    pub(super) ci_step: u64,
    pub(super) co_step: u64,
}

pub(super) fn steps(limits: &Limits, node: &str, g: &ConvGeometry) -> Result<Steps> {
    let cin_g = (g.cin / g.groups) as u64;
    let (in_plane, out_plane) = ((g.h * g.w) as u64, (g.out_h * g.out_w) as u64);
    // Input windows (+12: a run of 8 may read 3 vec4s past its start).
    let ci_max = items_per_window(
        limits,
        in_plane + 12,
        node,
        "one input channel plane must fit a binding",
    )?;
    // Equal windows: a last window of a few channels would cost a whole pass.
    let ci_step = cin_g.div_ceil(cin_g.div_ceil(ci_max));
    // Output channels per pass: as many planes as one binding holds (planar), or all
    // rows (linear); whole channel groups as far as their weights fit one binding.
    let weight_groups = items_per_window(
        limits,
        cin_g * (g.window.taps() * CO_GROUP) as u64,
        node,
        "one channel group's weights must fit a binding",
    )?;
    let co_step = match g.out_layout {
        OutLayout::Planar => items_per_window(
            limits,
            out_plane,
            node,
            "one output channel plane must fit a binding",
        )?,
        OutLayout::Rows => {
            let n = out_plane * g.cout as u64;
            items_per_window(
                limits,
                n,
                node,
                "a linear layer's output must fit one binding",
            )?;
            u64::MAX
        }
    };
    Ok(Steps {
        ci_step,
        co_step: co_step.min(weight_groups * CO_GROUP as u64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::passes::Buf;

    #[test]
    fn window_is_aligned_and_covers_the_range() {
        let l = Limits {
            max_binding: 1 << 20,
            alignment: 256,
            max_texture_rows: 2048,
            tier: crate::gpu::Tier::Cpu,
            halves: false,
        };
        let (b, base) = l.window(Buf::Dummy, 1000, 77);
        assert_eq!(b.offset % 256, 0);
        assert_eq!(b.offset / 4 + u64::from(base), 1000);
        assert!(b.offset + b.size >= (1000 + 77) * 4);
    }
}
