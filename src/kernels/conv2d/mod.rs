//! `nn.Conv2d` with its fused epilogue (bias, folded batch norm, activation, residual
//! or gate; nearest row upsampling folded in): `shaders/conv2d.wgsl` (the cpu tier) or
//! `conv2d_tiled.wgsl` (the gpu tier) for dense and grouped convolutions,
//! `depthwise_conv2d.wgsl` (the cpu tier) or `depthwise_conv2d_tiled.wgsl` (the gpu
//! tier) for groups == channels. The same
//! kernel runs linear layers and matrix products as 1x1 convolutions over rows
//! (`kernels::matmul`).

mod blocks;
mod dense;
mod depthwise;
mod geometry;
mod params;
mod shaders;
mod split;
mod weights;

pub(crate) use geometry::{Combine, ConvBuffers, ConvGeometry, OutLayout};
pub(crate) use shaders::{
    CONV2D, CONV2D_NARROW_TEXELS, CONV2D_SPLIT_SUM, CONV2D_TEXELS, CONV2D_TILED, CONV2D_X2,
    CONV2D_X2_TEXELS, CONV2D_X4, CONV2D_X4_TEXELS, DEPTHWISE_CONV2D, DEPTHWISE_CONV2D_STRIPS,
    DEPTHWISE_CONV2D_TILED,
};
pub(crate) use split::Split;
use weights::fold_upsampled_rows;
pub(crate) use weights::{CO_GROUP, channel_values, group_weights};

use super::copy::{Strided, contiguous_strides};
use super::{Activation, PadMode, Window2d, slide};
use crate::error::{Error, Result};
use crate::graph::passes::{Buf, Limits, Pass};
use crate::graph::{Graph, NodeIo, Op, TensorId};

/// Batch norm in eval mode, folded into the preceding convolution when it is built.
#[derive(Clone, Copy, Debug)]
pub struct BatchNorm<'a> {
    /// The scale γ, one per output channel.
    pub weight: &'a [f32],
    /// The shift β, one per output channel.
    pub bias: &'a [f32],
    /// The running mean, one per output channel.
    pub running_mean: &'a [f32],
    /// The running variance, one per output channel.
    pub running_var: &'a [f32],
    /// Added to the variance before its square root (PyTorch's default: 1e-5).
    pub eps: f32,
}

/// A 2-D convolution as PyTorch defines it, with its fused epilogue.
#[derive(Clone, Debug, Default)]
pub struct Conv2d<'a> {
    /// `(Cout, Cin/groups, kH, kW)`, row-major.
    pub weight: &'a [f32],
    /// The shape of `weight`: `[Cout, Cin/groups, kH, kW]`.
    pub weight_shape: [usize; 4],
    /// One value per output channel, if the layer has a bias.
    pub bias: Option<&'a [f32]>,
    /// Batch norm applied to the output, folded into the weights and bias.
    pub batch_norm: Option<BatchNorm<'a>>,
    /// Per-axis stride (H, W); 0 counts as 1.
    pub stride: [usize; 2],
    /// Per-axis padding (H, W), before the first row / column and, unless
    /// `padding_end` says otherwise, after the last.
    pub padding: [usize; 2],
    /// Per-axis padding after the last row / column where it differs from `padding`
    /// (TensorFlow's SAME padding: the odd one after).
    pub padding_end: Option<[usize; 2]>,
    /// How each axis (H, W) is padded.
    pub pad_mode: [PadMode; 2],
    /// Channel groups, as `nn.Conv2d`'s `groups`; 0 counts as 1.
    pub groups: usize,
    /// Applied after bias, batch norm and `residual`, before `gate`.
    pub activation: Activation,
    /// Added after bias and batch norm, before the activation (ResNet's identity).
    pub residual: Option<TensorId>,
    /// Multiplies the activated output (gated convolutions: `act(conv(x)) * gate`),
    /// in the same pass; not together with `residual`.
    pub gate: Option<TensorId>,
}

/// The largest input (elements) whose circular W padding a convolution writes out
/// first (`Graph::conv2d`): 32 MiB, so the copies stay small beside the convolution.
const WRAP_MAX_ELEMS: usize = 8 << 20;

/// A convolution node: the kernel's geometry, weights and per-channel values, and the
/// epilogue.
#[derive(Clone, Debug)]
pub(crate) struct ConvNode {
    pub geometry: ConvGeometry,
    pub weights: Buf,
    /// Elements between batch items' weights (runtime weights of a matmul), or 0.
    pub weights_batch: u64,
    pub channel: Buf,
    pub activation: Activation,
    pub combine: Option<Combine>,
}

impl Op for ConvNode {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let bufs = ConvBuffers {
            input: io.input,
            weights: self.weights,
            weights_batch: self.weights_batch,
            channel: self.channel,
            combine: self.combine,
            output: io.output,
            scratch: io.scratch,
        };
        if self.geometry.is_depthwise() {
            depthwise::plan_depthwise(limits, node, &self.geometry, &bufs, &self.activation)
        } else {
            dense::plan(limits, node, &self.geometry, &bufs, &self.activation)
        }
    }

    fn scratch(&self, limits: &Limits) -> usize {
        Split::of(limits, &self.geometry).map_or(0, |s| s.scratch(&self.geometry) as usize)
    }
}

impl Graph {
    /// `nn.Conv2d` (+ folded `BatchNorm2d`) + activation, padding per axis and mode.
    pub fn conv2d(&mut self, label: &str, x: TensorId, conv: &Conv2d) -> Result<TensorId> {
        self.conv_node(label, x, conv, false)
    }

    /// `conv(F.interpolate(x, scale_factor=(2, 1), mode="nearest"))` as one node (the
    /// upsampled map is never written; see `upsampled_rows_phase`). The
    /// convolution must keep the size along H: stride 1, odd kernel height, zero
    /// padding of half of it along H.
    pub fn conv2d_upsampled_rows(
        &mut self,
        label: &str,
        x: TensorId,
        conv: &Conv2d,
    ) -> Result<TensorId> {
        let kh = conv.weight_shape[2];
        if conv.stride[0].max(1) != 1
            || kh % 2 == 0
            || conv.padding[0] != kh / 2
            || conv.padding_end.is_some_and(|end| end != conv.padding)
            || conv.pad_mode[0] != PadMode::Zeros
            || conv.groups.max(1) != 1
        {
            return Err(Error::shape(
                label,
                "rows upsampled into a convolution need a dense one with stride 1 along H, an odd kernel height and zero padding of half of it",
            ));
        }
        self.conv_node(label, x, conv, true)
    }

    fn conv_node(
        &mut self,
        label: &str,
        x: TensorId,
        conv: &Conv2d,
        upsample_rows: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let [cout, cin_g, kh, kw] = conv.weight_shape;
        if conv.weight_shape.contains(&0) {
            return Err(Error::shape(
                label,
                format!("weight shape {:?} is empty", conv.weight_shape),
            ));
        }
        let groups = conv.groups.max(1);
        if c % groups != 0 || cout % groups != 0 || cin_g * groups != c {
            return Err(Error::shape(
                label,
                format!(
                    "weight {:?} with groups={groups} does not fit {c} input channels",
                    conv.weight_shape
                ),
            ));
        }
        if conv.weight.len() != cout * cin_g * kh * kw {
            return Err(Error::shape(
                label,
                format!(
                    "weight has {} values, shape {:?} needs {}",
                    conv.weight.len(),
                    conv.weight_shape,
                    cout * cin_g * kh * kw
                ),
            ));
        }
        let window = Window2d {
            kernel: [kh, kw],
            stride: conv.stride.map(|s| s.max(1)),
            pad: conv.padding,
            pad_end: conv.padding_end.unwrap_or(conv.padding),
            mode: conv.pad_mode,
        };
        let rows_in = if upsample_rows { 2 * h } else { h };
        let [out_h, out_w] = slide(label, [rows_in, w], &window)?;
        // Circular padding along W written out first (node `{label}:wrapped`) where
        // the copy is cheap beside the convolution (at least as many output channels
        // as columns, and small): every column then takes the kernel's interior path,
        // where the border columns would map each pixel through the padding with
        // scalar loads (at 8x16, two of a row's four segments).
        let pw = window.pad[1];
        let depthwise = groups > 1 && groups == c && groups == cout;
        let (x, w, window) = if window.mode[1] == PadMode::Circular
            && pw > 0
            && window.pad_end[1] == pw
            && !depthwise
            && cout >= w
            && n * c * h * (w + 2 * pw) <= WRAP_MAX_ELEMS
        {
            let wrapped = self.wrap_columns(&format!("{label}:wrapped"), x, pw)?;
            let mut unpadded = window;
            unpadded.pad[1] = 0;
            unpadded.pad_end[1] = 0;
            (wrapped, w + 2 * pw, unpadded)
        } else {
            (x, w, window)
        };
        // Upsampled rows: the kernel's rows folded per output row parity.
        let kh_run = if upsample_rows { kh.div_ceil(2) } else { kh };
        let geometry = ConvGeometry {
            batch: n,
            cin: c,
            h,
            w,
            cout,
            groups,
            window: Window2d {
                kernel: [kh_run, kw],
                ..window
            },
            out_h,
            out_w,
            out_layout: OutLayout::Planar,
            upsample_rows,
        };
        let out_shape = vec![n, cout, out_h, out_w];
        let combine = match (conv.residual, conv.gate) {
            (Some(_), Some(_)) => {
                return Err(Error::shape(
                    label,
                    "a conv takes a residual or a gate, not both",
                ));
            }
            (Some(r), None) => Some((r, Combine::Residual(Buf::Tensor(r.0)))),
            (None, Some(g)) => Some((g, Combine::Gate(Buf::Tensor(g.0)))),
            (None, None) => None,
        };
        if let Some((t, combine)) = combine
            && self.shape(t) != out_shape.as_slice()
        {
            let what = match combine {
                Combine::Residual(_) => "residual",
                Combine::Gate(_) => "gate",
            };
            return Err(Error::shape(
                label,
                format!(
                    "{what} {:?} does not match the output {out_shape:?}",
                    self.shape(t)
                ),
            ));
        }
        let (weight, bias) = fold_batch_norm(
            label,
            conv.weight,
            conv.bias,
            conv.batch_norm.as_ref(),
            cout,
        )?;
        let slopes = conv.activation.slopes(cout, label)?;
        let channel = self.add_const(channel_values(bias.as_deref(), cout, &slopes));
        let weights = if geometry.is_depthwise() {
            self.add_const(weight)
        } else if upsample_rows {
            let phases = fold_upsampled_rows(&weight, [cout, cin_g, kh, kw]);
            let grouped = phases
                .iter()
                .flat_map(|p| group_weights(p, cout, cin_g, kh_run * kw, groups));
            self.add_const(grouped.collect())
        } else {
            self.add_const(group_weights(&weight, cout, cin_g, kh * kw, groups))
        };
        let mut inputs = vec![x];
        inputs.extend(combine.map(|c| c.0));
        let op = ConvNode {
            geometry,
            weights,
            weights_batch: 0,
            channel,
            activation: conv.activation.clone(),
            combine: combine.map(|c| c.1),
        };
        self.add_node(label, op, inputs, out_shape, geometry.flops())
    }

    /// `b` (`[B, K, N]`, or `[B, N, K]` with `transpose_b`) laid out as the convolution
    /// kernel's weights of a 1x1 convolution from K to N channels per batch item (node
    /// `{label}:b_groups`); returns it and the elements between items' weights.
    pub(crate) fn runtime_weights(
        &mut self,
        label: &str,
        b: TensorId,
        [batch, k, n]: [usize; 3],
        transpose_b: bool,
    ) -> Result<(TensorId, u64)> {
        let groups = n.div_ceil(CO_GROUP);
        let lanes = CO_GROUP as u64;
        let (nn, kk) = (n as u64, k as u64);
        // b_groups[item][group][k][lane] = B[item][k][group * 32 + lane] (lanes past N
        // read clamped garbage that is never stored).
        let src_stride = if transpose_b {
            [nn * kk, lanes * kk, 1, kk]
        } else {
            [kk * nn, lanes, nn, 1]
        };
        let shape = [batch, groups, k, CO_GROUP];
        let per_item = (groups * k * CO_GROUP) as u64;
        let b_groups = TensorId(self.tensors.len());
        let copy = (
            shape,
            Strided {
                buf: Buf::Tensor(b.0),
                offset: 0,
                stride: src_stride,
            },
            Strided {
                buf: Buf::Tensor(b_groups.0),
                offset: 0,
                stride: contiguous_strides(shape),
            },
        );
        let copies = super::copy::Copies(vec![copy]);
        let size = vec![batch * per_item as usize];
        self.add_node(&format!("{label}:b_groups"), copies, vec![b], size, 0)?;
        Ok((b_groups, per_item))
    }
}

/// `W' = W * g`, `b' = (b - mean) * g + beta`, `g = weight / sqrt(var + eps)`.
fn fold_batch_norm(
    label: &str,
    weight: &[f32],
    bias: Option<&[f32]>,
    bn: Option<&BatchNorm>,
    cout: usize,
) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
    if bias.is_some_and(|b| b.len() != cout) {
        return Err(Error::shape(label, format!("bias must have {cout} values")));
    }
    let Some(bn) = bn else {
        return Ok((weight.to_vec(), bias.map(<[f32]>::to_vec)));
    };
    if [bn.weight, bn.bias, bn.running_mean, bn.running_var]
        .iter()
        .any(|v| v.len() != cout)
    {
        return Err(Error::shape(
            label,
            format!("batch norm must have {cout} values per parameter"),
        ));
    }
    let per_co = weight.len() / cout;
    let mut w = weight.to_vec();
    let mut b = vec![0.0; cout];
    for co in 0..cout {
        // In f64 so that folding adds no error of its own.
        let g =
            f64::from(bn.weight[co]) / (f64::from(bn.running_var[co]) + f64::from(bn.eps)).sqrt();
        for v in &mut w[co * per_co..(co + 1) * per_co] {
            *v = (f64::from(*v) * g) as f32;
        }
        let b0 = bias.map_or(0.0, |b| f64::from(b[co]));
        b[co] = ((b0 - f64::from(bn.running_mean[co])) * g + f64::from(bn.bias[co])) as f32;
    }
    Ok((w, Some(b)))
}

#[cfg(test)]
mod tests {
    use super::dense::plan;
    use super::depthwise::plan_depthwise;
    use super::params::{Conv2dParams, EPILOGUE, INPUT_QUADS};
    use super::*;
    use crate::gpu::Tier;
    use crate::graph::passes::TexelScratch;

    /// Each pass's shader name and, for convolutions, its flags.
    fn planned(passes: &[Pass]) -> Vec<(&'static str, u32)> {
        passes
            .iter()
            .filter_map(|p| match p {
                Pass::Dispatch { shader, params, .. } => {
                    let flags = if shader.name.starts_with("conv2d") {
                        bytemuck::pod_read_unaligned::<Conv2dParams>(params).flags
                    } else {
                        0
                    };
                    Some((shader.name, flags))
                }
                Pass::Copy { .. } => None,
            })
            .collect()
    }

    #[test]
    fn each_tier_plans_its_own_kernels() {
        let bufs = ConvBuffers {
            input: Buf::Tensor(0),
            weights: Buf::Const(0),
            weights_batch: 0,
            channel: Buf::Const(1),
            combine: None,
            output: Buf::Tensor(1),
            scratch: Buf::Scratch,
        };
        let limits = |tier| Limits {
            max_binding: 128 << 20,
            alignment: 256,
            max_texture_rows: 2048,
            tier,
            halves: false,
        };
        let act = Activation::Identity;
        let window = |k: usize| Window2d {
            kernel: [k, k],
            stride: [1, 1],
            pad: [k / 2; 2],
            pad_end: [k / 2; 2],
            mode: [crate::kernels::PadMode::Zeros; 2],
        };
        let depthwise = ConvGeometry {
            groups: 8,
            h: 16,
            w: 32,
            out_h: 16,
            out_w: 32,
            window: window(3),
            out_layout: OutLayout::Planar,
            ..ConvGeometry::rows(1, 8, 1, 8)
        };
        let plan_dw = |tier, g: &ConvGeometry| {
            let passes = planned(&plan_depthwise(&limits(tier), "dw", g, &bufs, &act).unwrap());
            passes.into_iter().map(|p| p.0).collect::<Vec<_>>()
        };
        assert_eq!(plan_dw(Tier::Gpu, &depthwise), ["depthwise_conv2d_tiled"]);
        // The cpu tier's strips: the left border, interior and right border strips of
        // the 3x3 apart; a kernel over 8x8 on the shared kernel.
        assert_eq!(
            plan_dw(Tier::Cpu, &depthwise),
            ["depthwise_conv2d_strips"; 3]
        );
        let large = ConvGeometry {
            window: window(9),
            ..depthwise
        };
        assert!(
            plan_dw(Tier::Cpu, &large)
                .iter()
                .all(|&name| name == "depthwise_conv2d")
        );
        // A 1x1 kernel over 64 rows (planes of 64 elements) reads vec4s on the gpu
        // tier; over 63 rows, or with a 3x3 kernel, pixel by pixel.
        let flags =
            |tier, g: &ConvGeometry| planned(&plan(&limits(tier), "c", g, &bufs, &act).unwrap());
        let linear = ConvGeometry::rows(1, 16, 64, 16);
        assert_eq!(
            flags(Tier::Gpu, &linear),
            [("conv2d_tiled", EPILOGUE | INPUT_QUADS)]
        );
        assert!(
            flags(Tier::Cpu, &linear)
                .iter()
                .all(|p| p.1 & INPUT_QUADS == 0)
        );
        // The cpu tier reads the weights and the input as texels where its textures
        // hold them: constant weights as uploaded, runtime weights (matrix products)
        // and the input copied into texels first; its lanes take one, two or four
        // channel groups, or 8 channels of one.
        let names = |limits: &Limits, bufs: &ConvBuffers, cout| {
            let g = ConvGeometry::rows(1, 16, 64, cout);
            let passes = plan(limits, "c", &g, bufs, &act).unwrap();
            let name = |pass: &Pass| match pass {
                Pass::Dispatch {
                    shader, bindings, ..
                } if shader.name == "to_texels" => match bindings[1].buf {
                    Buf::ScratchTexels(TexelScratch::Input) => "input to texels",
                    _ => "weights to texels",
                },
                Pass::Dispatch { shader, .. } => shader.name,
                Pass::Copy { .. } => "copy",
            };
            passes.iter().map(name).collect::<Vec<_>>()
        };
        let cpu = limits(Tier::Cpu);
        let texels = |shader| vec!["input to texels", shader];
        assert_eq!(names(&cpu, &bufs, 8), texels("conv2d_narrow_texels"));
        assert_eq!(names(&cpu, &bufs, 9), texels("conv2d_texels"));
        assert_eq!(names(&cpu, &bufs, 16), texels("conv2d_texels"));
        assert_eq!(names(&cpu, &bufs, 64), texels("conv2d_x2_texels"));
        assert_eq!(names(&cpu, &bufs, 96), texels("conv2d_x4_texels"));
        let runtime = ConvBuffers {
            weights: Buf::Tensor(2),
            ..bufs
        };
        assert_eq!(
            names(&cpu, &runtime, 96),
            ["weights to texels", "input to texels", "conv2d_x4_texels"]
        );
        // Weights or an input window larger than the textures (2048 rows of 4096
        // floats here): both read as buffers.
        let no_textures = Limits {
            max_texture_rows: 0,
            ..cpu
        };
        assert_eq!(names(&no_textures, &bufs, 16), ["conv2d"]);
        assert_eq!(names(&no_textures, &runtime, 96), ["conv2d_x4"]);
        let large_input = |cout| {
            let g = ConvGeometry::rows(1, 16, 600_000, cout);
            let passes = planned(&plan(&cpu, "c", &g, &bufs, &act).unwrap());
            passes.into_iter().map(|p| p.0).collect::<Vec<_>>()
        };
        assert!(large_input(16).iter().all(|&name| name == "conv2d"));
        let odd = ConvGeometry::rows(1, 16, 63, 16);
        assert_eq!(flags(Tier::Gpu, &odd), [("conv2d_tiled", EPILOGUE)]);
        let conv3 = ConvGeometry {
            groups: 1,
            ..depthwise
        };
        assert_eq!(flags(Tier::Gpu, &conv3), [("conv2d_tiled", EPILOGUE)]);
    }
}
