//! `shaders/elementwise.wgsl`: binary add/mul, activations, per-channel affine maps.

use bytemuck::{Pod, Zeroable};

use super::{Activation, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Buf, DUMMY, Limits, Pass, dispatch, items_per_window, spread, whole};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static ELEMENTWISE: Shader = Shader {
    name: "elementwise",
    tiers: &Tier::ALL,
    source: |_| {
        let bindings = include_str!("../../shaders/elementwise_bindings.wgsl");
        wgsl(&[bindings], include_str!("../../shaders/elementwise.wgsl"))
    },
};

/// The same, writing over its input (`dst` holds `a`).
pub(crate) static ELEMENTWISE_IN_PLACE: Shader = Shader {
    name: "elementwise_in_place",
    tiers: &Tier::ALL,
    source: |_| {
        let bindings = include_str!("../../shaders/elementwise_in_place_bindings.wgsl");
        wgsl(&[bindings], include_str!("../../shaders/elementwise.wgsl"))
    },
};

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

impl Graph {
    fn same_shape(&self, label: &str, a: TensorId, b: TensorId) -> Result<()> {
        if self.shape(a) != self.shape(b) {
            return Err(Error::shape(
                label,
                format!("shapes {:?} and {:?} differ", self.shape(a), self.shape(b)),
            ));
        }
        Ok(())
    }

    fn elementwise(
        &mut self,
        label: &str,
        x: TensorId,
        op: ElementwiseOp,
        extra: Option<TensorId>,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let mut inputs = vec![x];
        inputs.extend(extra);
        self.add_node(label, op, inputs, shape, 0)
    }

    /// `a + b`, element by element (node `label`); the shapes must be equal.
    pub fn add(&mut self, label: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.same_shape(label, a, b)?;
        self.elementwise(label, a, ElementwiseOp::Add(Buf::Tensor(b.0)), Some(b))
    }

    /// `a * b`, element by element (node `label`); the shapes must be equal.
    pub fn mul(&mut self, label: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.same_shape(label, a, b)?;
        self.elementwise(label, a, ElementwiseOp::Mul(Buf::Tensor(b.0)), Some(b))
    }

    /// A standalone activation (per-channel PReLU is fused into convolutions instead).
    pub fn activation(
        &mut self,
        label: &str,
        x: TensorId,
        activation: Activation,
    ) -> Result<TensorId> {
        if let Activation::Prelu(a) = &activation
            && a.len() != 1
        {
            return Err(Error::shape(
                label,
                "a standalone PReLU takes one shared slope",
            ));
        }
        self.elementwise(label, x, ElementwiseOp::Activation(activation), None)
    }

    /// `x * scale[c] + shift[c]` over NCHW channels (e.g. ImageNet normalisation).
    pub fn channel_affine(
        &mut self,
        label: &str,
        x: TensorId,
        scale: &[f32],
        shift: &[f32],
    ) -> Result<TensorId> {
        let [_, c, h, w] = self.nchw(label, x)?;
        if scale.len() != c || shift.len() != c {
            return Err(Error::shape(label, format!("needs {c} scales and shifts")));
        }
        let values = self.add_const([scale, shift].concat());
        let op = ElementwiseOp::ChannelAffine {
            values,
            channels: c,
            plane: h * w,
        };
        self.elementwise(label, x, op, None)
    }
}

impl Op for ElementwiseOp {
    fn in_place(&self) -> bool {
        true
    }

    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let (op, a, out, len) = (self, io.input, io.output, io.output_len);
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
            passes.push(if io.in_place {
                let bindings = vec![b_bind, out_bind];
                dispatch(&ELEMENTWISE_IN_PLACE, &params, bindings, [wx, wy, 1])
            } else {
                let bindings = vec![a_bind, b_bind, out_bind];
                dispatch(&ELEMENTWISE, &params, bindings, [wx, wy, 1])
            });
        }
        Ok(passes)
    }
}
