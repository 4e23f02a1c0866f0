//! Kernels on per-vertex features: `shaders/grid_sample.wgsl` (sampling image maps at
//! points or projected vertices) and `shaders/gather_rows.wgsl` (sparse row sums:
//! graph-convolution neighbour sums, mesh subdivision).

use bytemuck::{Pod, Zeroable};

use super::{Buf, DUMMY, Kernel, Limits, Pass, dispatch, items_per_window, spread, whole};
use crate::error::Result;
use crate::geometry::mesh::SparseRows;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct GridSampleParams {
    channels: u32,
    h: u32,
    w: u32,
    points: u32,
    vertices: u32,
    _pad: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct GatherRowsParams {
    rows: u32,
    cols: u32,
    has_base: u32,
    _pad: u32,
}

/// Sampling one `[1, C, H, W]` map at `points` points into `[points, C]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct GridSampleGeometry {
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub points: usize,
    /// Points are vertices `[N, 3]` to project, else `(u, v)` pairs `[N, 2]`.
    pub vertices: bool,
}

pub(crate) fn plan_grid_sample(
    limits: &Limits,
    node: &str,
    g: &GridSampleGeometry,
    (map, pts, out): (Buf, Buf, Buf),
) -> Result<Vec<Pass>> {
    let per_point = if g.vertices { 3 } else { 2 };
    let map_len = (g.channels * g.h * g.w) as u64;
    items_per_window(limits, map_len, node, "a sampled map must fit one binding")?;
    let out_len = (g.points * g.channels) as u64;
    items_per_window(
        limits,
        out_len,
        node,
        "the sampled features must fit one binding",
    )?;
    let params = GridSampleParams {
        channels: g.channels as u32,
        h: g.h as u32,
        w: g.w as u32,
        points: g.points as u32,
        vertices: u32::from(g.vertices),
        _pad: [0; 3],
    };
    let [wx, wy] = spread((g.points as u64).div_ceil(64), node)?;
    let bindings = vec![
        limits.window(map, 0, map_len).0,
        limits.window(pts, 0, (g.points * per_point) as u64).0,
        limits.window(out, 0, out_len).0,
    ];
    Ok(vec![dispatch(
        Kernel::GridSample,
        &params,
        bindings,
        [wx, wy, 1],
    )])
}

/// Offsets then sources of `rows` as one u32 table (stored in an f32 constant by its
/// bits), the layout `shaders/gather_rows.wgsl` reads.
pub(crate) fn table_bits(rows: &SparseRows) -> Vec<f32> {
    rows.offsets
        .iter()
        .chain(&rows.sources)
        .map(|&v| f32::from_bits(v))
        .collect()
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct GatherGeometry {
    pub rows: usize,
    pub cols: usize,
    pub entries: usize,
    pub src_rows: usize,
}

pub(crate) fn plan_gather_rows(
    limits: &Limits,
    node: &str,
    g: &GatherGeometry,
    (src, base, table, weights, out): (Buf, Option<Buf>, Buf, Buf, Buf),
) -> Result<Vec<Pass>> {
    let out_len = (g.rows * g.cols) as u64;
    let src_len = (g.src_rows * g.cols) as u64;
    items_per_window(
        limits,
        out_len.max(src_len),
        node,
        "gathered rows must fit one binding",
    )?;
    let params = GatherRowsParams {
        rows: g.rows as u32,
        cols: g.cols as u32,
        has_base: u32::from(base.is_some()),
        _pad: 0,
    };
    let [wx, wy] = spread(out_len.div_ceil(64), node)?;
    let bindings = vec![
        limits.window(src, 0, src_len).0,
        base.map_or(DUMMY, |b| limits.window(b, 0, out_len).0),
        whole(table, g.rows + 1 + g.entries),
        whole(weights, g.entries),
        limits.window(out, 0, out_len).0,
    ];
    Ok(vec![dispatch(
        Kernel::GatherRows,
        &params,
        bindings,
        [wx, wy, 1],
    )])
}
