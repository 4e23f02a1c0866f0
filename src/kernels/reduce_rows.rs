//! `shaders/reduce_rows.wgsl`: layer norm and softmax over the last dimension.

use bytemuck::{Pod, Zeroable};

use super::{INPUT_BUFFER, VEC4_LOADS, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Buf, DUMMY, Limits, Pass, dispatch, items_per_window, spread, whole};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static REDUCE_ROWS: Shader = Shader {
    name: "reduce_rows",
    tiers: &Tier::ALL,
    source: |_| {
        wgsl(
            &[INPUT_BUFFER, VEC4_LOADS],
            include_str!("../../shaders/reduce_rows.wgsl"),
        )
    },
};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct ReduceRowsParams {
    in_base: u32,
    out_base: u32,
    rows: u32,
    len: u32,
    op: u32,
    eps: f32,
    has_affine: u32,
    scale: f32,
    item_rows: u32,
    _pad: [u32; 3],
}

/// A reduction over each row of `len` elements, `rows` rows.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rows {
    pub op: RowOp,
    pub rows: usize,
    pub len: usize,
    /// The output of each item of this many rows written transposed,
    /// `[item][len][row]`; `None`: as the input.
    pub transposed_items: Option<usize>,
}

#[derive(Clone, Copy, Debug)]
pub(crate) enum RowOp {
    /// Weight then bias, `len` each, or none.
    LayerNorm { affine: Option<Buf>, eps: f32 },
    /// Of the row times `scale`.
    Softmax { scale: f32 },
}

impl Graph {
    /// `nn.LayerNorm` over the last axis (weight and bias, or neither).
    pub fn layer_norm(
        &mut self,
        label: &str,
        x: TensorId,
        affine: Option<(&[f32], &[f32])>,
        eps: f32,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let len = *shape.last().expect("non-empty");
        let affine = match affine {
            Some((w, b)) if w.len() == len && b.len() == len => {
                Some(self.add_const([w, b].concat()))
            }
            Some(_) => {
                return Err(Error::shape(
                    label,
                    format!("weight and bias must have {len} values"),
                ));
            }
            None => None,
        };
        let rows = shape.iter().product::<usize>() / len;
        let op = Rows {
            op: RowOp::LayerNorm { affine, eps },
            rows,
            len,
            transposed_items: None,
        };
        self.add_node(label, op, vec![x], shape, 0)
    }

    /// Softmax over the last axis.
    pub fn softmax(&mut self, label: &str, x: TensorId) -> Result<TensorId> {
        self.scaled_softmax(label, x, 1.0)
    }

    /// Softmax over the last axis of `x * scale` (attention's `Q K^T / sqrt(d)`): each
    /// element is scaled as it is read, rounded as a scaling node's output would be,
    /// where that node would write and read the whole tensor once more.
    pub fn scaled_softmax(&mut self, label: &str, x: TensorId, scale: f32) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let len = *shape.last().expect("non-empty");
        let rows = shape.iter().product::<usize>() / len;
        let op = Rows {
            op: RowOp::Softmax { scale },
            rows,
            len,
            transposed_items: None,
        };
        self.add_node(label, op, vec![x], shape, 0)
    }

    /// [`Graph::scaled_softmax`] of `x` `[B, M, N]` (or `[M, N]`) written transposed,
    /// `[B, N, M]`: features-major, as the product with V reads it (no transpose node).
    pub fn scaled_softmax_transposed(
        &mut self,
        label: &str,
        x: TensorId,
        scale: f32,
    ) -> Result<TensorId> {
        let (batch, m, n) = match *self.shape(x) {
            [m, n] => (None, m, n),
            [b, m, n] => (Some(b), m, n),
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("a transposed softmax takes [M, N] or [B, M, N], got {s:?}"),
                ));
            }
        };
        let op = Rows {
            op: RowOp::Softmax { scale },
            rows: batch.unwrap_or(1) * m,
            len: n,
            transposed_items: Some(m),
        };
        let shape = batch.map_or(vec![n, m], |b| vec![b, n, m]);
        self.add_node(label, op, vec![x], shape, 0)
    }
}

impl Op for Rows {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let Rows {
            op,
            rows,
            len,
            transposed_items,
        } = *self;
        let (input, output) = (io.input, io.output);
        // A transposed output's windows hold whole items.
        let step = match transposed_items {
            None => items_per_window(limits, len as u64, node, "one row must fit a binding")?,
            Some(m) => {
                let m = m as u64;
                m * items_per_window(limits, len as u64 * m, node, "one item must fit a binding")?
            }
        };
        let (code, eps, affine, scale) = match op {
            RowOp::LayerNorm { affine, eps } => (0, eps, affine, 1.0),
            RowOp::Softmax { scale } => (1, 0.0, None, scale),
        };
        let affine_bind = affine.map_or(DUMMY, |a| whole(a, 2 * len));
        let mut passes = Vec::new();
        for r0 in (0..rows as u64).step_by(step as usize) {
            let n = step.min(rows as u64 - r0);
            let (in_bind, in_base) = limits.window(input, r0 * len as u64, n * len as u64);
            let (out_bind, out_base) = limits.window(output, r0 * len as u64, n * len as u64);
            let [wx, wy] = spread(n, node)?;
            let params = ReduceRowsParams {
                in_base,
                out_base,
                rows: n as u32,
                len: len as u32,
                op: code,
                eps,
                has_affine: u32::from(affine.is_some()),
                scale,
                item_rows: transposed_items.unwrap_or(0) as u32,
                _pad: [0; 3],
            };
            passes.push(dispatch(
                &REDUCE_ROWS,
                &params,
                vec![in_bind, affine_bind, out_bind],
                [wx, wy, 1],
            ));
        }
        Ok(passes)
    }
}
