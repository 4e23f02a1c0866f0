//! The plan of a dense or grouped convolution: per block of output channels and window
//! of input channels, the cpu tier's interior and border sweeps or the gpu tier's
//! tiles over every column, split where the gpu tier would be left idle.

use super::blocks::{Steps, steps, sweeps};
use super::geometry::{Combine, ConvBuffers, ConvGeometry, OutLayout};
use super::params::{ACCUMULATE, Conv2dParams, EPILOGUE, INPUT_QUADS, Segments};
use super::shaders::{CONV2D_TILED, cpu_conv2d_shader};
use super::split::Split;
use super::weights::{CO_GROUP, upsampled_rows_phase};
use crate::error::Result;
use crate::gpu::Tier;
use crate::graph::passes::{
    Buf, DUMMY, Limits, Pass, TexelScratch, dispatch, spread, texel_rows, texels, whole,
};
use crate::kernels::Activation;
use crate::kernels::copy::to_texels;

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
    let sweeps = match limits.tier {
        Tier::Cpu => sweeps(g),
        Tier::Gpu => vec![Segments::new(0, [0, 0, g.out_w], [0, 0, 0], 0)],
    };
    // The cpu tier reads the weights and the input as texels where the device's
    // textures hold them: constant weights as uploaded (one texture serves every
    // pass), weights computed at run time copied into the node's texel scratch first,
    // and each window of input channels copied before the passes that read it.
    let all_weights = match bufs.weights_batch {
        0 => (g.groups * co_groups) as u64 * group_weights * if g.upsample_rows { 2 } else { 1 },
        per_item => g.batch as u64 * per_item,
    };
    // A window's reads reach up to 12 elements past its last plane (runs of 8 from the
    // last columns), clamped to the buffer.
    let input_window = |nci: u64| (nci * in_plane + 12).next_multiple_of(4);
    let input_fits = texel_rows(input_window(ci_step.min(cin_g as u64))) <= limits.max_texture_rows;
    let mut passes = Vec::new();
    let texture = match bufs.weights {
        _ if limits.tier == Tier::Gpu || !input_fits => None,
        Buf::Const(_) if texel_rows(all_weights) <= limits.max_texture_rows => {
            Some(texels(limits, bufs.weights, all_weights, node)?)
        }
        Buf::Tensor(_) => {
            let all = (0, all_weights);
            to_texels(limits, node, bufs.weights, all, TexelScratch::Weights)?.map(
                |(copies, texture)| {
                    passes.extend(copies);
                    texture
                },
            )
        }
        _ => None,
    };
    let texel_path = texture.is_some();
    let mut copied_input = None;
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
                let window = (in_start, input_window(nci));
                let (in_bind, in_base) = if texel_path {
                    // Output blocks after the first read the window copied for it.
                    if copied_input.map(|(copied, _)| copied) != Some(window) {
                        let role = TexelScratch::Input;
                        let (copies, texels) = to_texels(limits, node, bufs.input, window, role)?
                            .expect("the largest window fits the textures");
                        passes.extend(copies);
                        copied_input = Some((window, texels));
                    }
                    let (_, texels) = copied_input.expect("copied above");
                    (texels, 0)
                } else {
                    limits.window(bufs.input, window.0, window.1)
                };
                // From the first group's window of input channels to the last group's.
                let w_start = blk.batch * bufs.weights_batch
                    + w_offset
                    + (((blk.group * co_groups + blk.co_group) * cin_g) as u64 + ci0)
                        * per_ci_weights;
                let w_len = (blk.groups as u64 - 1) * group_weights + nci * per_ci_weights;
                let (w_bind, w_base) = match texture {
                    Some(texture) => (texture, w_start as u32),
                    None => limits.window(bufs.weights, w_start, w_len),
                };
                let mut flags = if i > 0 { ACCUMULATE } else { 0 };
                if quads && in_base % 4 == 0 {
                    flags |= INPUT_QUADS;
                }
                if i + 1 == ci_windows.len() {
                    flags |= EPILOGUE;
                    flags |= Combine::flag(bufs.combine);
                }
                // The gpu tier's workgroups take two channel groups each, the cpu
                // tier's lanes one, two or four.
                let (shader, per_workgroup) = match limits.tier {
                    Tier::Cpu => cpu_conv2d_shader(blk.groups, blk.co0 + blk.n, texel_path),
                    Tier::Gpu => (&CONV2D_TILED, 2),
                };
                let workgroups_z = blk.groups.div_ceil(per_workgroup) as u32;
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
