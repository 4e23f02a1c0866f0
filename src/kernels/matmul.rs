//! Linear layers and matrix products, run on the convolution kernel as 1x1
//! convolutions over rows (`kernels::conv2d`): the left operand transposed to
//! features-major, the right one as the kernel's weights.

use super::Activation;
use super::conv2d::{ConvGeometry, ConvNode, channel_values, group_weights};
use crate::error::{Error, Result};
use crate::graph::passes::Buf;
use crate::graph::{Graph, TensorId};

impl Graph {
    /// `nn.Linear` over the last axis (`y = x W^T + b`), weight `(out, in)`.
    ///
    /// Runs as a 1x1 convolution over the rows: the input is first transposed to
    /// features-major (node `{label}:input_t`), and the output is written row-major.
    pub fn linear(
        &mut self,
        label: &str,
        x: TensorId,
        weight: &[f32],
        bias: Option<&[f32]>,
        activation: Activation,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let k = *shape.last().expect("shapes are non-empty");
        if weight.is_empty() || weight.len() % k != 0 {
            return Err(Error::shape(
                label,
                format!(
                    "weight of {} values does not fit input features {k}",
                    weight.len()
                ),
            ));
        }
        let out = weight.len() / k;
        if bias.is_some_and(|b| b.len() != out) {
            return Err(Error::shape(
                label,
                format!("bias length differs from {out} outputs"),
            ));
        }
        let rows = shape.iter().product::<usize>() / k;
        let flat = self.reshape(&format!("{label}:input_rows"), x, &[rows, k])?;
        let transposed = self.permute(&format!("{label}:input_t"), flat, &[1, 0])?;
        let geometry = ConvGeometry::rows(1, k, rows, out);
        let slopes = activation.slopes(out, label)?;
        let channel = self.add_const(channel_values(bias, out, &slopes));
        let weights = self.add_const(group_weights(weight, out, k, 1, 1));
        let mut out_shape = shape;
        *out_shape.last_mut().expect("shapes are non-empty") = out;
        let op = ConvNode {
            geometry,
            weights,
            weights_batch: 0,
            channel,
            activation,
            combine: None,
        };
        self.add_node(label, op, vec![transposed], out_shape, geometry.flops())
    }

    /// `alpha * a @ b` over a leading batch axis: a `[B, M, K]`, b `[B, K, N]`, or
    /// `[B, N, K]` with `transpose_b`. 2-D operands are a batch of one.
    pub fn matmul(
        &mut self,
        label: &str,
        a: TensorId,
        b: TensorId,
        transpose_b: bool,
        alpha: f32,
    ) -> Result<TensorId> {
        let as3 = |s: &[usize]| match *s {
            [m, k] => Some([1, m, k]),
            [bt, m, k] => Some([bt, m, k]),
            _ => None,
        };
        let (Some([ba, m, k]), Some([bb, r, c])) = (as3(self.shape(a)), as3(self.shape(b))) else {
            return Err(Error::shape(label, "matmul takes 2-D or 3-D operands"));
        };
        let (kb, n) = if transpose_b { (c, r) } else { (r, c) };
        if ba != bb || k != kb {
            return Err(Error::shape(
                label,
                format!(
                    "cannot multiply {:?} by {:?}{}",
                    self.shape(a),
                    self.shape(b),
                    if transpose_b { "^T" } else { "" }
                ),
            ));
        }
        // On the convolution kernel, as a 1x1 conv over the rows of each batch item:
        // A transposed to features-major, B laid out as per-item weights.
        let a3 = self.reshape(&format!("{label}:a"), a, &[ba, m, k])?;
        let a_t = self.permute(&format!("{label}:a_t"), a3, &[0, 2, 1])?;
        let (b_groups, per_item) = self.runtime_weights(label, b, [ba, k, n], transpose_b)?;
        let geometry = ConvGeometry::rows(ba, k, m, n);
        let channel = self.add_const(vec![0.0; n]);
        let op = ConvNode {
            geometry,
            weights: Buf::Tensor(b_groups.0),
            weights_batch: per_item,
            channel,
            activation: Activation::Identity,
            combine: None,
        };
        let out_shape = if self.shape(a).len() == 2 {
            vec![m, n]
        } else {
            vec![ba, m, n]
        };
        let product = self.add_node(
            &format!("{label}:product"),
            op,
            vec![a_t, b_groups],
            out_shape.clone(),
            geometry.flops(),
        )?;
        if alpha == 1.0 {
            return self.reshape(label, product, &out_shape);
        }
        // alpha as a one-channel affine map over the result.
        let view = self.reshape(
            &format!("{label}:product_view"),
            product,
            &[1, 1, ba * m, n],
        )?;
        let scaled = self.channel_affine(&format!("{label}:scaled"), view, &[alpha], &[0.0])?;
        self.reshape(label, scaled, &out_shape)
    }
}
