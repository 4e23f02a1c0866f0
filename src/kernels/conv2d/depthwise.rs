//! The plan of a depthwise convolution (groups == channels): the gpu tier's tiles
//! staged in workgroup memory where their input fits it, the cpu tier's strips where
//! the kernel is at most 8x8, else the shared kernel's interior and border sweeps.

use bytemuck::{Pod, Zeroable};

use super::blocks::sweeps;
use super::geometry::{Combine, ConvBuffers, ConvGeometry};
use super::params::Segments;
use super::shaders::{DEPTHWISE_CONV2D, DEPTHWISE_CONV2D_STRIPS, DEPTHWISE_CONV2D_TILED};
use crate::error::Result;
use crate::gpu::Tier;
use crate::graph::passes::{DUMMY, Limits, Pass, dispatch, plane_windows, spread, whole};
use crate::kernels::{Activation, WindowParams};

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

/// The params of the gpu tier's tiles and of the cpu tier's strips (`tile_rows`: output
/// rows per workgroup or per lane; `tile_h`, `tile_w`: the tile's input footprint, or
/// the first strip column of the dispatch and their count).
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

/// Output columns of a cpu-tier strip, the input columns its lane holds of a row, and
/// the largest kernel side (its ring holds 8 rows, its taps 8x8:
/// depthwise_conv2d_strips.wgsl).
const STRIP_COLS: usize = 8;
const STRIP_SPAN: usize = 29;
const STRIP_MAX_K: usize = 8;

/// Output rows per lane of the cpu tier's strips for `g`, or `None` where its kernel is
/// too large for them: 32 where that leaves enough lanes to keep a CPU's cores busy.
fn strip_rows(g: &ConvGeometry, channels: usize) -> Option<usize> {
    let ([kh, kw], [_, sw]) = (g.window.kernel, g.window.stride);
    if kh > STRIP_MAX_K || kw > STRIP_MAX_K || (STRIP_COLS - 1) * sw + kw > STRIP_SPAN {
        return None;
    }
    let strips = channels * g.out_w.div_ceil(STRIP_COLS);
    [32, 16, 8, 4, 2]
        .into_iter()
        .find(|&rows| strips * g.out_h.div_ceil(rows) >= 4096)
        .or(Some(1))
}

/// The strip columns of each cpu-tier dispatch over `g`, as (first, count): where the
/// kernel has the shader's 3x3 path, the left border strips, the interior ones (their
/// 10 input columns inside the map) and the right border strips apart, so that no
/// SIMD group runs both paths; else all in one.
fn strip_sweeps(g: &ConvGeometry) -> Vec<(usize, usize)> {
    let strips = g.out_w.div_ceil(STRIP_COLS);
    let w = &g.window;
    if w.kernel != [3, 3] || w.stride[1] != 1 || w.stride[0] > 2 {
        return vec![(0, strips)];
    }
    let span = STRIP_COLS + 2;
    let first = w.pad[1].div_ceil(STRIP_COLS).min(strips);
    // Strip k is interior where 8k - pad + 10 <= w.
    let reach = g.w + w.pad[1];
    let end = if reach >= span {
        (reach - span) / STRIP_COLS + 1
    } else {
        0
    };
    let end = end.clamp(first, strips);
    [(0, first), (first, end - first), (end, strips - end)]
        .into_iter()
        .filter(|&(_, n)| n > 0)
        .collect()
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
    let mut passes = Vec::new();
    for win in windows {
        let (res_bind, res_base) = win.like_output.unwrap_or((DUMMY, 0));
        let bindings = vec![win.input, weights, channel, res_bind, win.output];
        let strips = (limits.tier == Tier::Cpu)
            .then(|| strip_rows(g, win.channels as usize))
            .flatten();
        // The last two: the gpu tier's tile footprint, or the cpu tier's strip columns.
        let tiled = |tile_rows: usize, tile_h: usize, tile_w: usize| DepthwiseTiledParams {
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
        if let Some(rows) = strips {
            for (first, count) in strip_sweeps(g) {
                let lanes = count * g.out_h.div_ceil(rows);
                let [wx, wy] = spread(lanes.div_ceil(64) as u64, node)?;
                passes.push(dispatch(
                    &DEPTHWISE_CONV2D_STRIPS,
                    &tiled(rows, first, count),
                    bindings.clone(),
                    [wx, wy, win.channels as u32],
                ));
            }
            continue;
        }
        if let Some([tile_rows, tile_h, tile_w]) = tile {
            let params = tiled(tile_rows, tile_h, tile_w);
            let tiles = [g.out_w.div_ceil(DW_TILE_COLS), g.out_h.div_ceil(tile_rows)];
            passes.push(dispatch(
                &DEPTHWISE_CONV2D_TILED,
                &params,
                bindings,
                [tiles[0] as u32, tiles[1] as u32, win.channels as u32],
            ));
            continue;
        }
        for cols in sweeps(g) {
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
    use crate::kernels::Window2d;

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
                pad_end: [k / 2; 2],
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

    /// The strips whose 10 input columns (8k - pad .. 8k - pad + 9) lie inside the map
    /// are dispatched apart from the border ones on each side.
    #[test]
    fn interior_strips_are_dispatched_apart() {
        let geometry = |k: usize, stride: [usize; 2], pad: usize, w: usize| {
            let window = Window2d {
                kernel: [k, k],
                stride,
                pad: [pad; 2],
                pad_end: [pad; 2],
                mode: [crate::kernels::PadMode::Zeros; 2],
            };
            ConvGeometry {
                groups: 8,
                cin: 8,
                cout: 8,
                h: 16,
                w,
                window,
                out_w: (w + 2 * pad - k) / stride[1] + 1,
                ..ConvGeometry::rows(1, 8, 64, 8)
            }
        };
        let interior = |g: &ConvGeometry| {
            let strips = g.out_w.div_ceil(STRIP_COLS);
            let inside = |k: usize| {
                let ix0 = (k * STRIP_COLS) as i64 - g.window.pad[1] as i64;
                ix0 >= 0 && ix0 + 10 <= g.w as i64
            };
            (0..strips).filter(|&k| inside(k)).collect::<Vec<_>>()
        };
        for (pad, w) in [
            (1, 43),
            (1, 8),
            (1, 9),
            (1, 10),
            (0, 8),
            (0, 9),
            (0, 10),
            (3, 64),
        ] {
            let g = geometry(3, [1, 1], pad, w);
            let sweeps = strip_sweeps(&g);
            // Contiguous, covering every strip once.
            let mut next = 0;
            for &(first, count) in &sweeps {
                assert_eq!(first, next, "pad {pad}, width {w}: {sweeps:?}");
                next = first + count;
            }
            assert_eq!(next, g.out_w.div_ceil(STRIP_COLS), "pad {pad}, width {w}");
            // One sweep is exactly the interior strips (where there are any).
            let want = interior(&g);
            if !want.is_empty() {
                let (first, count) = (want[0], want.len());
                assert!(
                    sweeps.contains(&(first, count)),
                    "pad {pad}, width {w}: {sweeps:?}"
                );
            }
        }
        // Pad 1 at width 43: strip 0 reads column -1, strips 1-4 are inside, strip 5
        // reads past column 42.
        assert_eq!(
            strip_sweeps(&geometry(3, [1, 1], 1, 43)),
            [(0, 1), (1, 4), (5, 1)]
        );
        // Kernels without the 3x3 path: one sweep.
        assert_eq!(strip_sweeps(&geometry(5, [1, 1], 2, 43)), [(0, 6)]);
        assert_eq!(strip_sweeps(&geometry(3, [2, 2], 1, 43)), [(0, 3)]);
    }
}
