//! The convolution kernels' parameters, weight layouts and dispatch planning: output
//! blocks of [`CO_GROUP`] channels, windows of input channels, interior and border
//! column sweeps.

use bytemuck::{Pod, Zeroable};

use super::{CONV2D, CONV2D_SPLIT_SUM, CONV2D_TILED, DEPTHWISE_CONV2D, DEPTHWISE_CONV2D_TILED};
use crate::error::Result;
use crate::gpu::Tier;
use crate::graph::passes::{
    Binding, Buf, DUMMY, Limits, Pass, UNBOUND, dispatch, items_per_window, plane_windows, spread,
    whole,
};
use crate::kernels::{Activation, Window2d, WindowParams};

/// Output channels per dispatch (`acc` in the shader); the weight layout's group size.
pub(crate) const CO_GROUP: usize = 32;
/// Output pixels per lane (two vec4s).
const SEGMENT: usize = 8;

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

const ACCUMULATE: u32 = 1;
const EPILOGUE: u32 = 2;
const RESIDUAL: u32 = 4;
const GATE: u32 = 8;
/// conv2d_tiled.wgsl: a lane's 4 pixels are one aligned vec4 of the input (1x1 kernels).
const INPUT_QUADS: u32 = 16;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct Conv2dParams {
    win: WindowParams,
    cols: Segments,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    cin: u32,
    out_base: u32,
    out_w: u32,
    out_sc: u32,
    out_sq: u32,
    rows: u32,
    w_base: u32,
    ch_base: u32,
    alpha_base: u32,
    res_base: u32,
    flags: u32,
    act: u32,
    elu_alpha: f32,
    co_first: u32,
    cout: u32,
    w_group_stride: u32,
    k_part: u32,
    part_stride: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct DepthwiseConv2dParams {
    win: WindowParams,
    cols: Segments,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_w: u32,
    out_plane: u32,
    rows: u32,
    ch_base: u32,
    alpha_base: u32,
    act: u32,
    elu_alpha: f32,
    res_base: u32,
    flags: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct DepthwiseTiledParams {
    win: WindowParams,
    in_base: u32,
    in_h: u32,
    in_w: u32,
    in_plane: u32,
    out_base: u32,
    out_h: u32,
    out_w: u32,
    out_plane: u32,
    tile_rows: u32,
    tile_h: u32,
    tile_w: u32,
    ch_base: u32,
    alpha_base: u32,
    act: u32,
    elu_alpha: f32,
    res_base: u32,
    flags: u32,
}

/// Output columns of a gpu-tier depthwise tile, and the input elements its workgroup
/// memory holds (depthwise_conv2d_tiled.wgsl).
const DW_TILE_COLS: usize = 64;
const DW_TILE_ELEMS: usize = 2048;

/// Geometry of one convolution over a batch of NCHW tensors.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvGeometry {
    pub batch: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub groups: usize,
    pub window: Window2d,
    pub out_h: usize,
    pub out_w: usize,
    pub out_layout: OutLayout,
    /// The input is read as if upsampled x2 along H (nearest): `window` is then one
    /// output row parity's folded kernel ([`upsampled_rows_phase`]) and `out_h = 2 h`.
    pub upsample_rows: bool,
}

/// Layout of a convolution's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum OutLayout {
    /// NCHW.
    Planar,
    /// `[pixel, channel]`: a linear layer's `[rows, features]` (batch 1, height 1).
    Rows,
}

impl ConvGeometry {
    /// A 1x1 convolution over `rows` rows of `k` features per batch item, written
    /// row-major: how linear layers and products of two activations run.
    pub fn rows(batch: usize, k: usize, rows: usize, out: usize) -> Self {
        Self {
            batch,
            cin: k,
            h: 1,
            w: rows,
            cout: out,
            groups: 1,
            window: Window2d {
                kernel: [1, 1],
                stride: [1, 1],
                pad: [0, 0],
                mode: [crate::kernels::PadMode::Zeros; 2],
            },
            out_h: 1,
            out_w: rows,
            out_layout: OutLayout::Rows,
            upsample_rows: false,
        }
    }

    pub fn is_depthwise(&self) -> bool {
        self.groups > 1 && self.groups == self.cin && self.groups == self.cout
    }

    pub fn flops(&self) -> u64 {
        2 * (self.batch * self.cout * self.out_h * self.out_w) as u64
            * (self.cin / self.groups * self.window.taps()) as u64
    }
}

/// The buffers a convolution reads and writes.
pub(crate) struct ConvBuffers {
    pub input: Buf,
    pub weights: Buf,
    /// Elements between the weights of consecutive batch items: 0 for a layer's
    /// weights, the per-item size for products of two activations.
    pub weights_batch: u64,
    /// Bias of every output channel, then the PReLU slopes when the activation has them.
    pub channel: Buf,
    pub combine: Option<Combine>,
    pub output: Buf,
    /// The working memory: partial sums of a split reduction ([`Split`]).
    pub scratch: Buf,
}

/// A tensor shaped like the output that the epilogue combines with it.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Combine {
    /// Added before the activation (ResNet's identity).
    Residual(Buf),
    /// Multiplied after the activation (gated convolutions: `act(conv(x)) * gate`).
    Gate(Buf),
}

impl Combine {
    pub fn buf(self) -> Buf {
        match self {
            Combine::Residual(b) | Combine::Gate(b) => b,
        }
    }

    /// The kernels' epilogue flag.
    fn flag(combine: Option<Combine>) -> u32 {
        match combine {
            None => 0,
            Some(Combine::Residual(_)) => RESIDUAL,
            Some(Combine::Gate(_)) => GATE,
        }
    }
}

/// Re-lays PyTorch weights `(Cout, Cin/groups, kH, kW)` as
/// `[group][co_group][ci][tap][CO_GROUP]` (zero-filled past Cout): the channels of one
/// dispatch are contiguous, and so is any range of input channels of them, which is
/// what one pass's window holds.
pub(crate) fn group_weights(
    w: &[f32],
    cout: usize,
    cin_g: usize,
    taps: usize,
    groups: usize,
) -> Vec<f32> {
    let cout_g = cout / groups;
    let co_groups = cout_g.div_ceil(CO_GROUP);
    let len = groups * co_groups * cin_g * taps * CO_GROUP;
    let mut out = vec![0.0; len];
    for co in 0..cout {
        let (g, c) = (co / cout_g, co % cout_g);
        let (grp, lane) = (c / CO_GROUP, c % CO_GROUP);
        for ci in 0..cin_g {
            for tap in 0..taps {
                let dst = (((g * co_groups + grp) * cin_g + ci) * taps + tap) * CO_GROUP + lane;
                out[dst] = w[(co * cin_g + ci) * taps + tap];
            }
        }
    }
    out
}

/// Nearest x2 upsampling along H followed by a convolution that keeps the height
/// (odd kH, zero padding kH/2, stride 1): output row `2i + phase` reads input rows
/// `i - pad ..` only, `(kH + 1) / 2` of them, so each phase runs the kernel with its
/// rows summed onto the input rows they land on (for kH = 3: 2 of every 3
/// multiply-adds) and the upsampled map is never written. Returns the phase's top
/// padding and the folded row each kernel row joins.
pub(crate) fn upsampled_rows_phase(kh: usize, phase: usize) -> (usize, Vec<usize>) {
    let pad = (kh / 2) as isize;
    // The input row, relative to i, that kernel row ky reads.
    let row = |ky: usize| (phase as isize + ky as isize - pad).div_euclid(2);
    let top = row(0);
    let folded = (0..kh).map(|ky| (row(ky) - top) as usize).collect();
    ((-top) as usize, folded)
}

/// PyTorch weights `(Cout, Cin_g, kH, kW)` folded for both phases of
/// [`upsampled_rows_phase`]: `(Cout, Cin_g, (kH + 1) / 2, kW)` each.
pub(crate) fn fold_upsampled_rows(w: &[f32], [cout, cin_g, kh, kw]: [usize; 4]) -> [Vec<f32>; 2] {
    let kh_run = kh.div_ceil(2);
    [0, 1].map(|phase| {
        let (_, folded) = upsampled_rows_phase(kh, phase);
        let mut sum = vec![0.0f64; cout * cin_g * kh_run * kw];
        for (filter, out) in w
            .chunks_exact(kh * kw)
            .zip(sum.chunks_exact_mut(kh_run * kw))
        {
            for (ky, &r) in folded.iter().enumerate() {
                for kx in 0..kw {
                    out[r * kw + kx] += f64::from(filter[ky * kw + kx]);
                }
            }
        }
        sum.into_iter().map(|v| v as f32).collect()
    })
}

/// The channel buffer: bias (zeros when absent), then PReLU slopes if any.
pub(crate) fn channel_values(bias: Option<&[f32]>, cout: usize, slopes: &[f32]) -> Vec<f32> {
    let mut v = bias.map_or_else(|| vec![0.0; cout], <[f32]>::to_vec);
    v.extend_from_slice(slopes);
    v
}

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
struct OutputBlock {
    batch: u64,
    group: usize,
    co_group: usize,
    groups: usize,
    co0: u64,
    n: u64,
}

impl ConvGeometry {
    /// Blocks of at most `step` channels: whole channel groups when `step >= 32`,
    /// else slices of one group (output planes too large for 32 in one binding).
    fn output_blocks(&self, step: u64) -> Vec<OutputBlock> {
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

/// One dispatch's sweep over the output columns (mirror of `Segments` in
/// shaders/vec4_loads.wgsl): border path or not, ranges a and b as first column,
/// segments of 8 and end, and the pixels of range b's segments that range a covers.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Segments {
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
    fn new(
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
    fn workgroups(&self, rows: usize, node: &str) -> Result<[u32; 2]> {
        let lanes = rows as u64 * u64::from(self.seg_a + self.seg_b);
        spread(lanes.div_ceil(64), node)
    }
}

/// The interior sweep (if any) and the border sweep (if any) of a row. The interior
/// is whole segments from its first column plus, when its width is not a multiple
/// of 8, one tail segment ending at its last column that skips what it overlaps.
fn sweeps(g: &ConvGeometry) -> Vec<Segments> {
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
struct Steps {
    ci_step: u64,
    co_step: u64,
}

fn steps(limits: &Limits, node: &str, g: &ConvGeometry) -> Result<Steps> {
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
    fn passes(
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

/// Plans the passes of a dense or grouped (not depthwise) convolution: for each
/// output block and window of input channels, on the cpu tier one dispatch over the
/// interior columns and one over the border columns, on the gpu tier one over all.
pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &ConvGeometry,
    bufs: &ConvBuffers,
    act: &Activation,
) -> Result<Vec<Pass>> {
    let cin_g = g.cin / g.groups;
    let cout_g = g.cout / g.groups;
    let co_groups = cout_g.div_ceil(CO_GROUP);
    let (in_plane, out_plane) = ((g.h * g.w) as u64, (g.out_h * g.out_w) as u64);
    let per_ci_weights = (g.window.taps() * CO_GROUP) as u64;
    let group_weights = cin_g as u64 * per_ci_weights;
    let Steps { ci_step, co_step } = steps(limits, node, g)?;
    let (out_sc, out_sq) = match g.out_layout {
        OutLayout::Planar => (out_plane, 1),
        OutLayout::Rows => (1, g.cout as u64),
    };
    let slopes = !act.slopes(g.cout, node)?.is_empty();
    let channel = whole(bufs.channel, g.cout * if slopes { 2 } else { 1 });
    let geometry = Conv2dParams {
        in_h: g.h as u32,
        in_w: g.w as u32,
        in_plane: in_plane as u32,
        out_w: g.out_w as u32,
        out_sc: out_sc as u32,
        out_sq: out_sq as u32,
        win: g.window.params(),
        rows: g.out_h as u32,
        alpha_base: if slopes { g.cout as u32 } else { 0 },
        act: act.code(),
        elu_alpha: act.elu_alpha(),
        w_group_stride: (group_weights / 4) as u32,
        ..Default::default()
    };
    // Upsampled rows: one sweep per output row parity, each writing every other row
    // (row pitch 2 out_w) with its own folded weights, after the other's.
    let phases: Vec<(Conv2dParams, u64, u64)> = if g.upsample_rows {
        let phase_weights = (g.groups * co_groups) as u64 * group_weights;
        (0..2)
            .map(|phase| {
                let (pad, _) = upsampled_rows_phase(2 * g.window.kernel[0] - 1, phase);
                let mut win = g.window;
                win.pad[0] = pad;
                let params = Conv2dParams {
                    win: win.params(),
                    rows: g.h as u32,
                    out_w: 2 * g.out_w as u32,
                    ..geometry
                };
                (
                    params,
                    (phase * g.out_w) as u64,
                    phase as u64 * phase_weights,
                )
            })
            .collect()
    } else {
        vec![(geometry, 0, 0)]
    };
    // The gpu tier sweeps every column of a row in tiles of 64 pixels x 64 channels.
    let (sweeps, shader) = match limits.tier {
        Tier::Cpu => (sweeps(g), &CONV2D),
        Tier::Gpu => {
            let all = Segments::new(0, [0, 0, g.out_w], [0, 0, 0], 0);
            (vec![all], &CONV2D_TILED)
        }
    };
    // A 1x1 kernel at stride 1 without padding reads input element `plane + q` for
    // output pixel q: the gpu tier loads a lane's 4 pixels as one vec4 where planes
    // and the window's base are multiples of 4 elements.
    let quads = limits.tier == Tier::Gpu
        && g.window.kernel == [1, 1]
        && g.window.stride == [1, 1]
        && g.window.pad == [0, 0]
        && !g.upsample_rows
        && in_plane % 4 == 0;
    let ci_windows: Vec<u64> = (0..cin_g as u64).step_by(ci_step as usize).collect();
    let split = Split::of(limits, g);
    let mut passes = Vec::new();
    for blk in g.output_blocks(co_step) {
        // Global index of the pass's first channel group's lane 0.
        let ch_base = (blk.group * cout_g + blk.co_group * CO_GROUP) as u64;
        let first = ch_base + blk.co0;
        let (out_start, out_len) = match g.out_layout {
            OutLayout::Planar => (
                (blk.batch * g.cout as u64 + first) * out_plane,
                blk.n * out_plane,
            ),
            OutLayout::Rows => (
                blk.batch * out_plane * g.cout as u64,
                out_plane * g.cout as u64,
            ),
        };
        let (out_bind, mut out_base) = limits.window(bufs.output, out_start, out_len);
        let (res_bind, mut res_base) = bufs
            .combine
            .map(Combine::buf)
            .map_or((DUMMY, 0), |r| limits.window(r, out_start, out_len));
        if g.out_layout == OutLayout::Rows {
            // The block's first channel is an offset within each row.
            out_base += first as u32;
            res_base += first as u32;
        }
        for &(phase, out_offset, w_offset) in &phases {
            for (i, &ci0) in ci_windows.iter().enumerate() {
                let nci = ci_step.min(cin_g as u64 - ci0);
                let in_start =
                    (blk.batch * g.cin as u64 + (blk.group * cin_g) as u64 + ci0) * in_plane;
                let (in_bind, in_base) = limits.window(bufs.input, in_start, nci * in_plane + 12);
                // From the first group's window of input channels to the last group's.
                let w_start = blk.batch * bufs.weights_batch
                    + w_offset
                    + (((blk.group * co_groups + blk.co_group) * cin_g) as u64 + ci0)
                        * per_ci_weights;
                let w_len = (blk.groups as u64 - 1) * group_weights + nci * per_ci_weights;
                let (w_bind, w_base) = limits.window(bufs.weights, w_start, w_len);
                let mut flags = if i > 0 { ACCUMULATE } else { 0 };
                if quads && in_base % 4 == 0 {
                    flags |= INPUT_QUADS;
                }
                if i + 1 == ci_windows.len() {
                    flags |= EPILOGUE;
                    flags |= Combine::flag(bufs.combine);
                }
                // The gpu tier's workgroups take two channel groups each.
                let workgroups_z = match limits.tier {
                    Tier::Cpu => blk.groups,
                    Tier::Gpu => blk.groups.div_ceil(2),
                } as u32;
                for &cols in &sweeps {
                    let [wx, wy] = match limits.tier {
                        Tier::Cpu => cols.workgroups(phase.rows as usize, node)?,
                        Tier::Gpu => {
                            spread((phase.rows as u64 * g.out_w as u64).div_ceil(64), node)?
                        }
                    };
                    let params = Conv2dParams {
                        cols,
                        in_base,
                        cin: nci as u32,
                        out_base: out_base + out_offset as u32,
                        w_base: w_base / 4,
                        ch_base: ch_base as u32,
                        res_base: res_base + out_offset as u32,
                        flags,
                        co_first: blk.co0 as u32,
                        cout: (blk.co0 + blk.n) as u32,
                        k_part: nci as u32 * g.window.taps() as u32,
                        ..phase
                    };
                    let bindings = [in_bind, w_bind, channel, res_bind, out_bind];
                    let workgroups = [wx, wy, workgroups_z];
                    match split {
                        None => {
                            passes.push(dispatch(shader, &params, bindings.to_vec(), workgroups))
                        }
                        Some(split) => passes.extend(split.passes(
                            limits,
                            node,
                            g,
                            params,
                            bindings,
                            workgroups,
                            bufs.scratch,
                        )?),
                    }
                }
            }
        }
    }
    Ok(passes)
}

/// The gpu tier's depthwise tile for `g`: output rows per workgroup (8, 4 or 2, the
/// most whose input footprint fits workgroup memory) and the footprint's rows and
/// columns; `None` where even 2 rows do not fit.
fn depthwise_tile(g: &ConvGeometry) -> Option<[usize; 3]> {
    let ([kh, kw], [sh, sw]) = (g.window.kernel, g.window.stride);
    let tile_w = (DW_TILE_COLS - 1) * sw + kw;
    [8, 4, 2]
        .into_iter()
        .map(|rows| [rows, (rows - 1) * sh + kh, tile_w])
        .find(|&[_, h, w]| h * w <= DW_TILE_ELEMS)
}

/// Plans a depthwise convolution: weights `(C, 1, kH, kW)` as given by PyTorch.
pub(crate) fn plan_depthwise(
    limits: &Limits,
    node: &str,
    g: &ConvGeometry,
    bufs: &ConvBuffers,
    act: &Activation,
) -> Result<Vec<Pass>> {
    let out_plane = (g.out_h * g.out_w) as u64;
    let slopes = !act.slopes(g.cout, node)?.is_empty();
    let channel = whole(bufs.channel, g.cout * if slopes { 2 } else { 1 });
    let weights = whole(bufs.weights, g.cout * g.window.taps());
    // Tiles are workgroups x (columns) and y (rows): at most 65535 each, else the
    // shared kernel, which spreads its lanes over both.
    let tile = depthwise_tile(g).filter(|&[rows, ..]| {
        limits.tier == Tier::Gpu
            && g.out_w.div_ceil(DW_TILE_COLS) <= 65535
            && g.out_h.div_ceil(rows) <= 65535
    });
    let windows = plane_windows(
        limits,
        node,
        (bufs.input, bufs.output, bufs.combine.map(Combine::buf)),
        g.batch,
        g.cin,
        g.h * g.w,
        g.out_h * g.out_w,
    )?;
    let sweeps = sweeps(g);
    let mut passes = Vec::new();
    for win in windows {
        let (res_bind, res_base) = win.like_output.unwrap_or((DUMMY, 0));
        let bindings = vec![win.input, weights, channel, res_bind, win.output];
        if let Some([tile_rows, tile_h, tile_w]) = tile {
            let params = DepthwiseTiledParams {
                win: g.window.params(),
                in_base: win.in_base,
                in_h: g.h as u32,
                in_w: g.w as u32,
                in_plane: (g.h * g.w) as u32,
                out_base: win.out_base,
                out_h: g.out_h as u32,
                out_w: g.out_w as u32,
                out_plane: out_plane as u32,
                tile_rows: tile_rows as u32,
                tile_h: tile_h as u32,
                tile_w: tile_w as u32,
                ch_base: win.first as u32,
                alpha_base: if slopes { g.cout as u32 } else { 0 },
                act: act.code(),
                elu_alpha: act.elu_alpha(),
                res_base,
                flags: Combine::flag(bufs.combine),
            };
            let tiles = [g.out_w.div_ceil(DW_TILE_COLS), g.out_h.div_ceil(tile_rows)];
            passes.push(dispatch(
                &DEPTHWISE_CONV2D_TILED,
                &params,
                bindings,
                [tiles[0] as u32, tiles[1] as u32, win.channels as u32],
            ));
            continue;
        }
        for &cols in &sweeps {
            let [wx, wy] = cols.workgroups(g.out_h, node)?;
            let params = DepthwiseConv2dParams {
                win: g.window.params(),
                cols,
                in_base: win.in_base,
                in_h: g.h as u32,
                in_w: g.w as u32,
                in_plane: (g.h * g.w) as u32,
                out_base: win.out_base,
                out_w: g.out_w as u32,
                out_plane: out_plane as u32,
                rows: g.out_h as u32,
                ch_base: win.first as u32,
                alpha_base: if slopes { g.cout as u32 } else { 0 },
                act: act.code(),
                elu_alpha: act.elu_alpha(),
                res_base,
                flags: Combine::flag(bufs.combine),
            };
            passes.push(dispatch(
                &DEPTHWISE_CONV2D,
                &params,
                bindings.clone(),
                [wx, wy, win.channels as u32],
            ));
        }
    }
    Ok(passes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_layout_places_each_weight_once() {
        let (cout, cin, taps) = (40, 3, 2);
        let w: Vec<f32> = (0..cout * cin * taps).map(|i| i as f32 + 1.0).collect();
        let b = group_weights(&w, cout, cin, taps, 1);
        assert_eq!(b.len(), 2 * cin * taps * CO_GROUP);
        // co 33 (group 1, lane 1), ci 2, tap 1
        let want = w[(33 * cin + 2) * taps + 1];
        assert_eq!(b[((cin + 2) * taps + 1) * CO_GROUP + 1], want);
        assert_eq!(b.iter().filter(|&&v| v != 0.0).count(), w.len());
    }

    #[test]
    fn depthwise_tiles_fit_workgroup_memory() {
        let geometry = |k: usize, stride: [usize; 2]| ConvGeometry {
            groups: 8,
            cin: 8,
            cout: 8,
            window: Window2d {
                kernel: [k, k],
                stride,
                pad: [k / 2; 2],
                mode: [crate::kernels::PadMode::Zeros; 2],
            },
            ..ConvGeometry::rows(1, 8, 64, 8)
        };
        // 3x3: 8 rows of 64 read 10 x 66 inputs; at stride (2, 1), 17 x 66.
        assert_eq!(depthwise_tile(&geometry(3, [1, 1])), Some([8, 10, 66]));
        assert_eq!(depthwise_tile(&geometry(3, [2, 1])), Some([8, 17, 66]));
        // 7x7 stride 2: 8 rows would read 21 x 133 > 2048, 4 rows read 13 x 133.
        assert_eq!(depthwise_tile(&geometry(7, [2, 2])), Some([4, 13, 133]));
        assert_eq!(depthwise_tile(&geometry(12, [2, 2])), Some([2, 14, 138]));
        assert_eq!(depthwise_tile(&geometry(13, [2, 2])), None);
        assert_eq!(depthwise_tile(&geometry(22, [1, 1])), Some([2, 23, 85]));
        assert_eq!(depthwise_tile(&geometry(23, [1, 1])), None);
    }

    /// Each pass's shader name and, for convolutions, its flags.
    fn planned(passes: &[Pass]) -> Vec<(&'static str, u32)> {
        passes
            .iter()
            .filter_map(|p| match p {
                Pass::Dispatch { shader, params, .. } => {
                    let flags = if shader.name.starts_with("conv2d") {
                        bytemuck::pod_read_unaligned::<Conv2dParams>(params).flags
                    } else {
                        0
                    };
                    Some((shader.name, flags))
                }
                Pass::Copy { .. } => None,
            })
            .collect()
    }

    #[test]
    fn the_gpu_tier_plans_its_own_kernels() {
        let bufs = ConvBuffers {
            input: Buf::Tensor(0),
            weights: Buf::Const(0),
            weights_batch: 0,
            channel: Buf::Const(1),
            combine: None,
            output: Buf::Tensor(1),
            scratch: Buf::Scratch,
        };
        let limits = |tier| Limits {
            max_binding: 128 << 20,
            alignment: 256,
            tier,
        };
        let act = Activation::Identity;
        let window = |k: usize| Window2d {
            kernel: [k, k],
            stride: [1, 1],
            pad: [k / 2; 2],
            mode: [crate::kernels::PadMode::Zeros; 2],
        };
        let depthwise = ConvGeometry {
            groups: 8,
            h: 16,
            w: 32,
            out_h: 16,
            out_w: 32,
            window: window(3),
            out_layout: OutLayout::Planar,
            ..ConvGeometry::rows(1, 8, 1, 8)
        };
        let plan_dw =
            |tier| planned(&plan_depthwise(&limits(tier), "dw", &depthwise, &bufs, &act).unwrap());
        assert_eq!(plan_dw(Tier::Gpu), [("depthwise_conv2d_tiled", 0)]);
        assert!(plan_dw(Tier::Cpu).iter().all(|p| p.0 == "depthwise_conv2d"));
        // A 1x1 kernel over 64 rows (planes of 64 elements) reads vec4s on the gpu
        // tier; over 63 rows, or with a 3x3 kernel, pixel by pixel.
        let flags =
            |tier, g: &ConvGeometry| planned(&plan(&limits(tier), "c", g, &bufs, &act).unwrap());
        let linear = ConvGeometry::rows(1, 16, 64, 16);
        assert_eq!(
            flags(Tier::Gpu, &linear),
            [("conv2d_tiled", EPILOGUE | INPUT_QUADS)]
        );
        assert!(
            flags(Tier::Cpu, &linear)
                .iter()
                .all(|p| p.1 & INPUT_QUADS == 0)
        );
        let odd = ConvGeometry::rows(1, 16, 63, 16);
        assert_eq!(flags(Tier::Gpu, &odd), [("conv2d_tiled", EPILOGUE)]);
        let conv3 = ConvGeometry {
            groups: 1,
            ..depthwise
        };
        assert_eq!(flags(Tier::Gpu, &conv3), [("conv2d_tiled", EPILOGUE)]);
    }

    #[test]
    fn window_is_aligned_and_covers_the_range() {
        let l = Limits {
            max_binding: 1 << 20,
            alignment: 256,
            tier: crate::gpu::Tier::Cpu,
        };
        let (b, base) = l.window(Buf::Dummy, 1000, 77);
        assert_eq!(b.offset % 256, 0);
        assert_eq!(b.offset / 4 + u64::from(base), 1000);
        assert!(b.offset + b.size >= (1000 + 77) * 4);
    }
}
