//! Linear layers and matrix products, run on the convolution kernel as 1x1
//! convolutions over rows (`kernels::conv2d`): the left operand features-major, the
//! right one as the kernel's weights.

use super::Activation;
use super::conv2d::{ConvGeometry, ConvNode, OutLayout, channel_values, group_weights};
use crate::error::{Error, Result};
use crate::graph::passes::Buf;
use crate::graph::{Graph, TensorId};

/// How a matrix of rows (tokens) by features lies in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Major {
    /// `[rows, features]`, as PyTorch holds activations.
    Rows,
    /// `[features, rows]`: what the convolution kernel reads, and writes as NCHW with
    /// no transpose. Chains of products that keep it skip the transposes between them.
    Features,
}

impl Major {
    fn out_layout(self) -> OutLayout {
        match self {
            Major::Rows => OutLayout::Rows,
            Major::Features => OutLayout::Planar,
        }
    }
}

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
        self.linear_major(label, x, [Major::Rows; 2], weight, bias, activation)
    }

    /// [`Graph::linear`] with its input and output each laid out `[input, output]`.
    /// A features-major input `[in, rows]` is read as it is; a row-major one
    /// `[.., in]` is transposed first (node `{label}:input_t`). A features-major
    /// output is `[out, rows]`, a row-major one `[.., out]` (the input's leading axes).
    pub fn linear_major(
        &mut self,
        label: &str,
        x: TensorId,
        [input, output]: [Major; 2],
        weight: &[f32],
        bias: Option<&[f32]>,
        activation: Activation,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let (k, rows, transposed) = match (input, shape.as_slice()) {
            (Major::Features, &[k, rows]) => (k, rows, x),
            (Major::Features, s) => {
                return Err(Error::shape(
                    label,
                    format!("a features-major input is [in, rows], got {s:?}"),
                ));
            }
            (Major::Rows, s) => {
                let k = *s.last().expect("shapes are non-empty");
                let rows = s.iter().product::<usize>() / k;
                let flat = self.reshape(&format!("{label}:input_rows"), x, &[rows, k])?;
                let t = self.permute(&format!("{label}:input_t"), flat, &[1, 0])?;
                (k, rows, t)
            }
        };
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
        let geometry = ConvGeometry {
            out_layout: output.out_layout(),
            ..ConvGeometry::rows(1, k, rows, out)
        };
        let slopes = activation.slopes(out, label)?;
        let channel = self.add_const(channel_values(bias, out, &slopes));
        let weights = self.add_const(group_weights(weight, out, k, 1, 1));
        let out_shape = match (input, output) {
            (_, Major::Features) => vec![out, rows],
            (Major::Features, Major::Rows) => vec![rows, out],
            (Major::Rows, Major::Rows) => {
                let mut s = shape;
                *s.last_mut().expect("shapes are non-empty") = out;
                s
            }
        };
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
        let Some([ba, m, k]) = as_batch(self.shape(a)) else {
            return Err(Error::shape(label, "matmul takes 2-D or 3-D operands"));
        };
        self.product_columns(label, [ba, k, m], b, transpose_b)?;
        let a3 = self.reshape(&format!("{label}:a"), a, &[ba, m, k])?;
        let a_t = self.permute(&format!("{label}:a_t"), a3, &[0, 2, 1])?;
        let product = self.product(label, a_t, b, transpose_b, Major::Rows)?;
        let out_shape = if self.shape(a).len() == 2 {
            vec![m, self.shape(product)[2]]
        } else {
            self.shape(product).to_vec()
        };
        if alpha == 1.0 {
            return self.reshape(label, product, &out_shape);
        }
        // alpha as a one-channel affine map over the result.
        let n = out_shape.last().expect("shapes are non-empty");
        let view = self.reshape(
            &format!("{label}:product_view"),
            product,
            &[1, 1, ba * m, *n],
        )?;
        let scaled = self.channel_affine(&format!("{label}:scaled"), view, &[alpha], &[0.0])?;
        self.reshape(label, scaled, &out_shape)
    }

    /// `A @ B` given A features-major, `a_t` `[B, K, M]` (A transposed), b `[B, K, N]`
    /// or `[B, N, K]` with `transpose_b`; 2-D operands are a batch of one. Node
    /// `{label}:product`, `[B, M, N]` or, features-major, `[B, N, M]`.
    pub fn product(
        &mut self,
        label: &str,
        a_t: TensorId,
        b: TensorId,
        transpose_b: bool,
        output: Major,
    ) -> Result<TensorId> {
        let Some(a_shape) = as_batch(self.shape(a_t)) else {
            return Err(Error::shape(label, "a product takes 2-D or 3-D operands"));
        };
        let [ba, k, m] = a_shape;
        let n = self.product_columns(label, a_shape, b, transpose_b)?;
        let (b_groups, per_item) = self.runtime_weights(label, b, [ba, k, n], transpose_b)?;
        let geometry = ConvGeometry {
            out_layout: output.out_layout(),
            ..ConvGeometry::rows(ba, k, m, n)
        };
        let channel = self.add_const(vec![0.0; n]);
        let op = ConvNode {
            geometry,
            weights: Buf::Tensor(b_groups.0),
            weights_batch: per_item,
            channel,
            activation: Activation::Identity,
            combine: None,
        };
        let out_shape = match output {
            Major::Rows => vec![ba, m, n],
            Major::Features => vec![ba, n, m],
        };
        self.add_node(
            &format!("{label}:product"),
            op,
            vec![a_t, b_groups],
            out_shape,
            geometry.flops(),
        )
    }

    /// The columns N of `A @ B` for A transposed `[B, K, M]`, or an error naming the
    /// operands that do not multiply.
    fn product_columns(
        &self,
        label: &str,
        [ba, k, m]: [usize; 3],
        b: TensorId,
        transpose_b: bool,
    ) -> Result<usize> {
        let Some([bb, r, c]) = as_batch(self.shape(b)) else {
            return Err(Error::shape(label, "a product takes 2-D or 3-D operands"));
        };
        let (kb, n) = if transpose_b { (c, r) } else { (r, c) };
        if ba != bb || k != kb {
            return Err(Error::shape(
                label,
                format!(
                    "cannot multiply A [{ba}, {m}, {k}] by B {:?}{}",
                    self.shape(b),
                    if transpose_b { "^T" } else { "" }
                ),
            ));
        }
        Ok(n)
    }
}

/// A 2-D or 3-D shape as `[batch, rows, columns]`.
fn as_batch(s: &[usize]) -> Option<[usize; 3]> {
    match *s {
        [m, k] => Some([1, m, k]),
        [b, m, k] => Some([b, m, k]),
        _ => None,
    }
}
