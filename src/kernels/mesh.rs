//! Kernels on per-vertex features: `shaders/grid_sample.wgsl` (sampling image maps at
//! points or projected vertices) and `shaders/gather_rows.wgsl` (sparse row sums:
//! graph-convolution neighbour sums, mesh subdivision).

use bytemuck::{Pod, Zeroable};

use super::wgsl;
use crate::error::{Error, Result};
use crate::geometry::mesh::SparseRows;
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Buf, DUMMY, Limits, Pass, dispatch, items_per_window, spread, whole};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static GRID_SAMPLE: Shader = Shader {
    name: "grid_sample",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/grid_sample.wgsl")),
};

pub(crate) static GATHER_ROWS: Shader = Shader {
    name: "gather_rows",
    tiers: &Tier::ALL,
    source: |_| wgsl(&["alias Row = f32;"], GATHER_ROWS_BODY),
};

/// [`GATHER_ROWS`] for rows of whole vec4s: a lane per four columns.
pub(crate) static GATHER_ROWS_VEC4: Shader = Shader {
    name: "gather_rows_vec4",
    tiers: &Tier::ALL,
    source: |_| wgsl(&["alias Row = vec4<f32>;"], GATHER_ROWS_BODY),
};

const GATHER_ROWS_BODY: &str = include_str!("../../shaders/gather_rows.wgsl");

impl Graph {
    /// `F.grid_sample` (bilinear, zeros padding, align_corners=True) of `map`
    /// `[1, C, H, W]` at `points`: `[N, 2]` (u, v) in [-1, 1], or with `vertices`
    /// `[N, 3]` vertices projected as Deep3DLayout's vertex pooling. Gives `[N, C]`.
    pub fn grid_sample(
        &mut self,
        label: &str,
        map: TensorId,
        points: TensorId,
        vertices: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, map)?;
        let per_point = if vertices { 3 } else { 2 };
        let count = match *self.shape(points) {
            [count, k] if k == per_point => count,
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("points must be [N, {per_point}], got {s:?}"),
                ));
            }
        };
        if n != 1 {
            return Err(Error::shape(label, "grid_sample samples one map (batch 1)"));
        }
        let geometry = GridSampleGeometry {
            channels: c,
            h,
            w,
            points: count,
            vertices,
        };
        let op = GridSample {
            geometry,
            points: Buf::Tensor(points.0),
        };
        self.add_node(label, op, vec![map, points], vec![count, c], 0)
    }

    /// Sparse row sums `[rows, C]`: `base` (if any) plus, for each row, the weighted sum
    /// of the `src` rows the table lists (graph-convolution neighbours, subdivision).
    pub fn gather_rows(
        &mut self,
        label: &str,
        src: TensorId,
        base: Option<TensorId>,
        rows: &SparseRows,
    ) -> Result<TensorId> {
        let [src_rows, cols] = match *self.shape(src) {
            [r, c] => [r, c],
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("gather_rows takes [rows, C], got {s:?}"),
                ));
            }
        };
        let n = rows.rows();
        if rows.sources.iter().any(|&s| s as usize >= src_rows)
            || rows.weights.len() != rows.sources.len()
        {
            return Err(Error::shape(
                label,
                format!("the table refers past the {src_rows} source rows"),
            ));
        }
        if let Some(b) = base
            && self.shape(b) != [n, cols]
        {
            return Err(Error::shape(label, format!("base must be [{n}, {cols}]")));
        }
        let geometry = GatherGeometry {
            rows: n,
            cols,
            entries: rows.sources.len(),
            src_rows,
        };
        let table = self.add_const(table_bits(rows));
        let weights = self.add_const(rows.weights.clone());
        let mut inputs = vec![src];
        inputs.extend(base);
        let op = GatherRows {
            geometry,
            base: base.map(|b| Buf::Tensor(b.0)),
            table,
            weights,
        };
        let flops = 2 * (rows.sources.len() * cols) as u64;
        self.add_node(label, op, inputs, vec![n, cols], flops)
    }
}

/// `F.grid_sample` of the node's main input at the points in `points`.
#[derive(Clone, Copy, Debug)]
struct GridSample {
    geometry: GridSampleGeometry,
    points: Buf,
}

impl Op for GridSample {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let bufs = (io.input, self.points, io.output);
        plan_grid_sample(limits, node, &self.geometry, bufs)
    }
}

/// Sparse row sums of the node's main input (plus `base`): the table's offsets and
/// sources in `table`, their weights in `weights`.
#[derive(Clone, Copy, Debug)]
struct GatherRows {
    geometry: GatherGeometry,
    base: Option<Buf>,
    table: Buf,
    weights: Buf,
}

impl Op for GatherRows {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let bufs = (io.input, self.base, self.table, self.weights, io.output);
        plan_gather_rows(limits, node, &self.geometry, bufs)
    }
}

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

fn plan_grid_sample(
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
    Ok(vec![dispatch(&GRID_SAMPLE, &params, bindings, [wx, wy, 1])])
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

fn plan_gather_rows(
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
    // Rows of whole vec4s start on one (every tensor's binding does).
    let (shader, width) = if g.cols % 4 == 0 {
        (&GATHER_ROWS_VEC4, 4)
    } else {
        (&GATHER_ROWS, 1)
    };
    let params = GatherRowsParams {
        rows: g.rows as u32,
        cols: (g.cols / width) as u32,
        has_base: u32::from(base.is_some()),
        _pad: 0,
    };
    let [wx, wy] = spread((out_len / width as u64).div_ceil(64), node)?;
    let bindings = vec![
        limits.window(src, 0, src_len).0,
        base.map_or(DUMMY, |b| limits.window(b, 0, out_len).0),
        whole(table, g.rows + 1 + g.entries),
        whole(weights, g.entries),
        limits.window(out, 0, out_len).0,
    ];
    Ok(vec![dispatch(shader, &params, bindings, [wx, wy, 1])])
}
