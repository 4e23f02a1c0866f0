//! `nn.Conv2d` read from its module, padding k/2 per axis in a given mode (spherical
//! padding: circular along W) or as TensorFlow's SAME, with batch norm folded and the
//! epilogue fused.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::conv2d::{BatchNorm, Conv2d};
use crate::kernels::{Activation, PadMode};
use crate::weights::{Init, Vars};

/// Zeros along H, circular along W: SliceNet's and Deep3DLayout's LR_PAD.
pub const LR_PAD: [PadMode; 2] = [PadMode::Zeros, PadMode::Circular];

/// A square convolution module: weight `(out, in / groups, k, k)`, bias `(out)` if
/// `bias`, padding k/2 on both sides of each axis in `modes` (or TensorFlow's SAME).
#[derive(Clone)]
pub struct Conv<'a> {
    /// Output channels.
    pub out: usize,
    /// The kernel's size along both axes, k.
    pub kernel: usize,
    /// Per-axis stride (H, W).
    pub stride: [usize; 2],
    /// 1, or the input's channels (depthwise).
    pub groups: usize,
    /// Whether the module has a `bias` tensor.
    pub bias: bool,
    /// How each axis (H, W) is padded.
    pub modes: [PadMode; 2],
    /// A `BatchNorm2d` module after the conv, folded into it.
    pub batch_norm: Option<Vars<'a>>,
    /// That batch norm's eps (PyTorch's default 1e-5; TensorFlow's checkpoints 1e-3).
    pub batch_norm_eps: f32,
    /// TensorFlow's SAME padding instead of k/2 on both sides: `ceil(n / stride)`
    /// outputs, the padding split with the odd one after (EfficientNet-Lite).
    pub same_padding: bool,
    /// Fused after bias, batch norm and `residual`.
    pub activation: Activation,
    /// Added before the activation (ResNet's identity).
    pub residual: Option<TensorId>,
    /// Multiplies the activated output (gated convolutions).
    pub gate: Option<TensorId>,
    /// `x` upsampled x2 along H (nearest) first, folded into the convolution.
    pub upsample_rows: bool,
}

impl<'a> Conv<'a> {
    /// `out` channels, `kernel` x `kernel`, stride 1, no bias, padding in `modes`.
    pub fn new(out: usize, kernel: usize, modes: [PadMode; 2]) -> Self {
        Self {
            out,
            kernel,
            stride: [1, 1],
            groups: 1,
            bias: false,
            modes,
            batch_norm: None,
            batch_norm_eps: 1e-5,
            same_padding: false,
            activation: Activation::Identity,
            residual: None,
            gate: None,
            upsample_rows: false,
        }
    }

    /// This conv with `stride` per axis (H, W).
    pub fn stride(self, stride: [usize; 2]) -> Self {
        Self { stride, ..self }
    }

    /// This conv with a bias (`{module}.bias`, `[out]`).
    pub fn with_bias(self) -> Self {
        Self { bias: true, ..self }
    }

    /// This conv depthwise: one group per output channel (the input must have
    /// `out` channels).
    pub fn depthwise(self) -> Self {
        Self {
            groups: self.out,
            ..self
        }
    }

    /// This conv followed by the `BatchNorm2d` module `bn` (eval mode, eps 1e-5),
    /// folded into it.
    pub fn batch_norm(self, bn: Vars<'a>) -> Self {
        Self {
            batch_norm: Some(bn),
            ..self
        }
    }

    /// This conv with TensorFlow's batch norm eps, 1e-3, and its SAME padding (the
    /// checkpoints converted from TensorFlow).
    pub fn tensorflow(self) -> Self {
        Self {
            batch_norm_eps: 1e-3,
            same_padding: true,
            ..self
        }
    }

    /// This conv with `activation` fused.
    pub fn activation(self, activation: Activation) -> Self {
        Self { activation, ..self }
    }

    /// This conv adding `residual` (of the output's shape) before the activation.
    pub fn residual(self, residual: TensorId) -> Self {
        Self {
            residual: Some(residual),
            ..self
        }
    }

    /// This conv multiplying its activated output by `gate` (of the output's shape).
    pub fn gate(self, gate: TensorId) -> Self {
        Self {
            gate: Some(gate),
            ..self
        }
    }

    /// This conv on its input upsampled x2 along H (nearest), folded in: see
    /// [`Graph::conv2d_upsampled_rows`] for the kernels it takes.
    pub fn upsample_rows(self) -> Self {
        Self {
            upsample_rows: true,
            ..self
        }
    }

    /// The conv of module `vs` on `x`, node `label`.
    pub fn build(&self, g: &mut Graph, vs: &Vars, label: &str, x: TensorId) -> Result<TensorId> {
        let (cin, size) = match *g.shape(x) {
            [_, c, h, w] => (c, [h, w]),
            _ => (0, [0, 0]),
        };
        let groups = self.groups.max(1);
        let (k, per_group) = (self.kernel, cin / groups);
        let fan_in = per_group * k * k;
        let weight = vs.get("weight", &[self.out, per_group, k, k])?;
        let bias = if self.bias {
            Some(vs.get_with("bias", &[self.out], Init::FanIn(fan_in))?)
        } else {
            None
        };
        let bn = match &self.batch_norm {
            Some(bn) => {
                let c = [self.out];
                Some([
                    bn.get("weight", &c)?,
                    bn.get("bias", &c)?,
                    bn.get("running_mean", &c)?,
                    bn.get_with("running_var", &c, Init::Ones)?,
                ])
            }
            None => None,
        };
        let (padding, padding_end) = if self.same_padding {
            let total = |axis: usize| {
                let (n, s) = (size[axis], self.stride[axis].max(1));
                ((n.div_ceil(s).max(1) - 1) * s + k).saturating_sub(n)
            };
            let [th, tw] = [total(0), total(1)];
            ([th / 2, tw / 2], Some([th - th / 2, tw - tw / 2]))
        } else {
            ([k / 2; 2], None)
        };
        let conv = Conv2d {
            weight: &weight.data,
            weight_shape: [self.out, per_group, k, k],
            bias: bias.as_ref().map(|b| b.data.as_slice()),
            batch_norm: bn.as_ref().map(|[weight, bias, mean, var]| BatchNorm {
                weight: &weight.data,
                bias: &bias.data,
                running_mean: &mean.data,
                running_var: &var.data,
                eps: self.batch_norm_eps,
            }),
            stride: self.stride,
            padding,
            padding_end,
            pad_mode: self.modes,
            groups,
            activation: self.activation.clone(),
            residual: self.residual,
            gate: self.gate,
        };
        if self.upsample_rows {
            g.conv2d_upsampled_rows(label, x, &conv)
        } else {
            g.conv2d(label, x, &conv)
        }
    }
}
