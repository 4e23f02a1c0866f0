//! `shaders/matmul.wgsl`: batched products of two activations (attention).

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, dispatch, items_per_window};
use crate::error::{Error, Result};

/// Rows of C per workgroup (`ROWS` in the shader).
const ROWS: u64 = 8;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct MatmulParams {
    m: u32,
    n: u32,
    k: u32,
    alpha: f32,
    a_base: u32,
    a_sm: u32,
    a_sk: u32,
    a_batch: u32,
    b_base: u32,
    b_sk: u32,
    b_sn: u32,
    b_batch: u32,
    c_base: u32,
    c_sm: u32,
    c_batch: u32,
    row_tiles: u32,
}

/// `C[b] = alpha * A[b] B[b]`, A `[batch, m, k]`, B `[batch, k, n]` (or `[batch, n, k]`
/// when `transpose_b`), C `[batch, m, n]`, all contiguous.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MatmulGeometry {
    pub batch: usize,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub transpose_b: bool,
    pub alpha: f32,
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    g: &MatmulGeometry,
    a: Buf,
    b: Buf,
    c: Buf,
) -> Result<Vec<Pass>> {
    let (bt, m, n, k) = (g.batch as u64, g.m as u64, g.n as u64, g.k as u64);
    for (len, what) in [
        (bt * m * k, "matmul operand A must fit one binding"),
        (bt * k * n, "matmul operand B must fit one binding"),
        (bt * m * n, "matmul result must fit one binding"),
    ] {
        items_per_window(limits, len, node, what)?;
    }
    let row_tiles = m.div_ceil(ROWS);
    if n.div_ceil(64) > 65535 || row_tiles > 65535 || bt > 65535 {
        return Err(Error::shape(
            node,
            format!("matmul {bt}x{m}x{n} exceeds one dispatch"),
        ));
    }
    let (ab, a_base) = limits.window(a, 0, bt * m * k);
    let (bb, b_base) = limits.window(b, 0, bt * k * n);
    let (cb, c_base) = limits.window(c, 0, bt * m * n);
    let (b_sk, b_sn) = if g.transpose_b { (1, k) } else { (n, 1) };
    let params = MatmulParams {
        m: m as u32,
        n: n as u32,
        k: k as u32,
        alpha: g.alpha,
        a_base,
        a_sm: k as u32,
        a_sk: 1,
        a_batch: (m * k) as u32,
        b_base,
        b_sk: b_sk as u32,
        b_sn: b_sn as u32,
        b_batch: (k * n) as u32,
        c_base,
        c_sm: n as u32,
        c_batch: (m * n) as u32,
        row_tiles: row_tiles as u32,
    };
    Ok(vec![dispatch(
        Kernel::Matmul,
        &params,
        vec![ab, bb, cb],
        [n.div_ceil(64) as u32, row_tiles as u32, bt as u32],
    )])
}
