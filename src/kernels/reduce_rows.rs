//! `shaders/reduce_rows.wgsl`: layer norm and softmax over the last dimension.

use bytemuck::{Pod, Zeroable};

use super::{Buf, DUMMY, Kernel, Limits, Pass, dispatch, items_per_window, spread, whole};
use crate::error::Result;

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
    _pad: u32,
}

#[derive(Clone, Copy, Debug)]
pub(crate) enum RowOp {
    /// Weight then bias, `len` each, or none.
    LayerNorm {
        affine: Option<Buf>,
        eps: f32,
    },
    Softmax,
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    op: RowOp,
    input: Buf,
    output: Buf,
    rows: usize,
    len: usize,
) -> Result<Vec<Pass>> {
    let step = items_per_window(limits, len as u64, node, "one row must fit a binding")?;
    let (code, eps, affine) = match op {
        RowOp::LayerNorm { affine, eps } => (0, eps, affine),
        RowOp::Softmax => (1, 0.0, None),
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
            _pad: 0,
        };
        passes.push(dispatch(
            Kernel::ReduceRows,
            &params,
            vec![in_bind, affine_bind, out_bind],
            [wx, wy, 1],
        ));
    }
    Ok(passes)
}
