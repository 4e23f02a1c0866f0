//! `shaders/elementwise.wgsl`: binary add/mul, activations, per-channel affine maps.

use bytemuck::{Pod, Zeroable};

use super::{
    Activation, Buf, DUMMY, Kernel, Limits, Pass, dispatch, items_per_window, spread, whole,
};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct ElementwiseParams {
    a_base: u32,
    b_base: u32,
    out_base: u32,
    len: u32,
    op: u32,
    act: u32,
    alpha: f32,
    plane: u32,
    channels: u32,
    first: u32,
    groups: u32,
    _pad: u32,
}

/// What an elementwise node computes.
#[derive(Clone, Debug)]
pub(crate) enum ElementwiseOp {
    Add(Buf),
    Mul(Buf),
    Activation(Activation),
    /// `x * scale[c] + shift[c]`; the buffer holds `channels` scales then shifts.
    ChannelAffine {
        values: Buf,
        channels: usize,
        plane: usize,
    },
}

pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    op: &ElementwiseOp,
    a: Buf,
    out: Buf,
    len: usize,
) -> Result<Vec<Pass>> {
    let step = items_per_window(limits, 1, node, "")? & !63;
    let (code, act, alpha) = match op {
        ElementwiseOp::Add(_) => (0, 0, 0.0),
        ElementwiseOp::Mul(_) => (1, 0, 0.0),
        ElementwiseOp::Activation(act) => {
            let alpha = match act {
                Activation::Prelu(a) => a[0],
                other => other.elu_alpha(),
            };
            (2, act.code(), alpha)
        }
        ElementwiseOp::ChannelAffine { .. } => (3, 0, 0.0),
    };
    let (plane, channels) = match op {
        ElementwiseOp::ChannelAffine {
            channels, plane, ..
        } => (*plane as u32, *channels as u32),
        _ => (1, 1),
    };
    let mut passes = Vec::new();
    for first in (0..len as u64).step_by(step as usize) {
        let n = step.min(len as u64 - first);
        let (a_bind, a_base) = limits.window(a, first, n);
        let (out_bind, out_base) = limits.window(out, first, n);
        let (b_bind, b_base) = match op {
            ElementwiseOp::Add(b) | ElementwiseOp::Mul(b) => limits.window(*b, first, n),
            ElementwiseOp::ChannelAffine {
                values, channels, ..
            } => (whole(*values, 2 * channels), 0),
            ElementwiseOp::Activation(_) => (DUMMY, 0),
        };
        let groups = n.div_ceil(64);
        let [wx, wy] = spread(groups, node)?;
        let params = ElementwiseParams {
            a_base,
            b_base,
            out_base,
            len: n as u32,
            op: code,
            act,
            alpha,
            plane,
            channels,
            first: first as u32,
            groups: groups as u32,
            _pad: 0,
        };
        passes.push(dispatch(
            Kernel::Elementwise,
            &params,
            vec![a_bind, b_bind, out_bind],
            [wx, wy, 1],
        ));
    }
    Ok(passes)
}
