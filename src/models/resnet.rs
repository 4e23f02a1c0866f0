//! torchvision ResNet encoders (conv1, bn1, relu, maxpool, layer1-4) as SliceNet and
//! Deep3DLayout use them: every conv with W padding circularly padded along W (their
//! keys carry the `.1` of the LR_PAD wrapper), batch norm folded, ReLU and the
//! residual add fused into the convolutions.

use crate::error::{Error, Result};
use crate::graph::{BatchNorm, Conv2d, Graph, TensorId};
use crate::kernels::{Activation, PadMode};
use crate::weights::Weights;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// ImageNet normalisation of RGB in [0, 1] (node `normalize`).
pub fn normalize(g: &mut Graph, rgb: TensorId) -> Result<TensorId> {
    let scale: Vec<f32> = STD.iter().map(|s| 1.0 / s).collect();
    let shift: Vec<f32> = MEAN.iter().zip(&STD).map(|(m, s)| -m / s).collect();
    g.channel_affine("normalize", rgb, &scale, &shift)
}

/// A 2-D convolution at `path` (weight `{path}.weight`), optional batch norm at `bn`.
pub(crate) struct ConvSpec<'a> {
    pub path: &'a str,
    pub bn: Option<&'a str>,
    pub stride: [usize; 2],
    pub activation: Activation,
    pub residual: Option<TensorId>,
    /// Multiplies the activated output (gated convolutions).
    pub gate: Option<TensorId>,
    /// `x` upsampled x2 along H (nearest) first, fused into the convolution.
    pub upsample_rows: bool,
}

/// Builds a conv (+ folded BN, activation, residual) from the weights, padding k/2 on
/// both axes: zeros along H, circular along W (SliceNet's LR_PAD).
pub(crate) fn conv(
    g: &mut Graph,
    w: &Weights,
    label: &str,
    x: TensorId,
    spec: ConvSpec,
) -> Result<TensorId> {
    conv_with_modes(g, w, label, x, spec, [PadMode::Zeros, PadMode::Circular])
}

/// A conv at `path` (weight and bias) padding k/2 in `modes`, no batch norm; grouped
/// (depthwise) when its weight takes fewer channels than `x` has.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv_padded(
    g: &mut Graph,
    w: &Weights,
    label: &str,
    x: TensorId,
    path: &str,
    stride: [usize; 2],
    modes: [PadMode; 2],
    activation: Activation,
) -> Result<TensorId> {
    let spec = ConvSpec {
        path,
        bn: None,
        stride,
        activation,
        residual: None,
        gate: None,
        upsample_rows: false,
    };
    conv_with_modes(g, w, label, x, spec, modes)
}

pub(crate) fn conv_with_modes(
    g: &mut Graph,
    w: &Weights,
    label: &str,
    x: TensorId,
    spec: ConvSpec,
    modes: [PadMode; 2],
) -> Result<TensorId> {
    let weight = w.get(&format!("{}.weight", spec.path))?;
    let &[cout, cin, kh, kw] = weight.shape.as_slice() else {
        return Err(Error::Weights {
            source_name: spec.path.to_string(),
            message: format!("a conv weight must be 4-D, got {:?}", weight.shape),
        });
    };
    let bias_key = format!("{}.bias", spec.path);
    let bias = if w.contains(&bias_key) {
        Some(w.get(&bias_key)?.data.as_slice())
    } else {
        None
    };
    let bn_tensors = match spec.bn {
        Some(bn) => {
            let get = |k: &str| {
                w.get_shaped(&format!("{bn}.{k}"), &[cout])
                    .map(|t| t.data.as_slice())
            };
            Some((
                get("weight")?,
                get("bias")?,
                get("running_mean")?,
                get("running_var")?,
            ))
        }
        None => None,
    };
    let conv = Conv2d {
        weight: &weight.data,
        weight_shape: [cout, cin, kh, kw],
        bias,
        batch_norm: bn_tensors.map(|(weight, bias, running_mean, running_var)| BatchNorm {
            weight,
            bias,
            running_mean,
            running_var,
            eps: 1e-5,
        }),
        stride: spec.stride,
        padding: [kh / 2, kw / 2],
        pad_mode: modes,
        // Grouped (depthwise) when the weight takes fewer channels than x has.
        groups: (g.shape(x)[1] / cin).max(1),
        activation: spec.activation,
        residual: spec.residual,
        gate: spec.gate,
    };
    if spec.upsample_rows {
        g.conv2d_upsampled_rows(label, x, &conv)
    } else {
        g.conv2d(label, x, &conv)
    }
}

fn is_bottleneck(w: &Weights, prefix: &str) -> bool {
    w.contains(&format!("{prefix}.layer1.0.conv3.weight"))
}

/// The number of blocks in each of the four layers of the ResNet at `prefix`.
fn blocks_per_layer(w: &Weights, prefix: &str) -> Result<[usize; 4]> {
    let mut blocks = [0; 4];
    for (layer, n) in (1..=4).zip(&mut blocks) {
        *n = (0..)
            .take_while(|b| w.contains(&format!("{prefix}.layer{layer}.{b}.bn1.weight")))
            .count();
        if *n == 0 {
            return Err(w.error(format!("no blocks in {prefix}.layer{layer}")));
        }
    }
    Ok(blocks)
}

/// The torchvision name of the ResNet at `prefix` (`resnet50`), with its base width
/// where that is not 64 (`resnet50-topology-base8`, the test configurations), or its
/// blocks where they are no torchvision ResNet's (`resnet-basic[1, 1, 1, 1]-base16`).
pub fn backbone_name(w: &Weights, prefix: &str) -> Result<String> {
    let bottleneck = is_bottleneck(w, prefix);
    let blocks = blocks_per_layer(w, prefix)?;
    let base = w.get(&format!("{prefix}.conv1.1.weight"))?.shape[0];
    let depth = match (bottleneck, blocks) {
        (false, [2, 2, 2, 2]) => Some(18),
        (false, [3, 4, 6, 3]) => Some(34),
        (true, [3, 4, 6, 3]) => Some(50),
        (true, [3, 4, 23, 3]) => Some(101),
        (true, [3, 8, 36, 3]) => Some(152),
        _ => None,
    };
    Ok(match depth {
        Some(d) if base == 64 => format!("resnet{d}"),
        Some(d) => format!("resnet{d}-topology-base{base}"),
        None => {
            let block = if bottleneck { "bottleneck" } else { "basic" };
            format!("resnet-{block}{blocks:?}-base{base}")
        }
    })
}

/// The four layer outputs of a ResNet at `prefix` (e.g. `feature_extractor.encoder`),
/// Bottleneck (v1.5: stride on the 3x3) or BasicBlock as the weights say.
pub fn encoder(g: &mut Graph, w: &Weights, prefix: &str, x: TensorId) -> Result<[TensorId; 4]> {
    let stem = conv(
        g,
        w,
        &format!("{prefix}.relu"),
        x,
        ConvSpec {
            path: &format!("{prefix}.conv1.1"),
            bn: Some(&format!("{prefix}.bn1")),
            stride: [2, 2],
            activation: Activation::Relu,
            residual: None,
            gate: None,
            upsample_rows: false,
        },
    )?;
    let mut h = g.max_pool2d(
        &format!("{prefix}.maxpool"),
        stem,
        [3, 3],
        [2, 2],
        [1, 1],
        [PadMode::Zeros; 2],
    )?;
    let bottleneck = is_bottleneck(w, prefix);
    let mut outputs = Vec::new();
    for (layer, blocks) in (1..=4).zip(blocks_per_layer(w, prefix)?) {
        for b in 0..blocks {
            let stride = if layer > 1 && b == 0 { 2 } else { 1 };
            let p = format!("{prefix}.layer{layer}.{b}");
            h = if bottleneck {
                bottleneck_block(g, w, &p, h, stride)?
            } else {
                basic_block(g, w, &p, h, stride)?
            };
        }
        outputs.push(h);
    }
    Ok([outputs[0], outputs[1], outputs[2], outputs[3]])
}

/// Conv `path` + folded batch norm `bn`, then ReLU unless `residual` comes first (it
/// is added before the ReLU) or `relu` is false.
fn conv_bn(
    g: &mut Graph,
    w: &Weights,
    label: &str,
    x: TensorId,
    (path, bn): (&str, &str),
    stride: usize,
    (relu, residual): (bool, Option<TensorId>),
) -> Result<TensorId> {
    let spec = ConvSpec {
        path,
        bn: Some(bn),
        stride: [stride; 2],
        activation: if relu {
            Activation::Relu
        } else {
            Activation::Identity
        },
        residual,
        gate: None,
        upsample_rows: false,
    };
    conv(g, w, label, x, spec)
}

/// The identity, or `{p}.downsample` (1x1 conv + BN) when the weights have one.
fn shortcut(g: &mut Graph, w: &Weights, p: &str, x: TensorId, stride: usize) -> Result<TensorId> {
    if !w.contains(&format!("{p}.downsample.0.weight")) {
        return Ok(x);
    }
    let path = format!("{p}.downsample");
    conv_bn(
        g,
        w,
        &path,
        x,
        (&format!("{path}.0"), &format!("{path}.1")),
        stride,
        (false, None),
    )
}

fn bottleneck_block(
    g: &mut Graph,
    w: &Weights,
    p: &str,
    x: TensorId,
    stride: usize,
) -> Result<TensorId> {
    let identity = shortcut(g, w, p, x, stride)?;
    let h = conv_bn(
        g,
        w,
        &format!("{p}:conv1"),
        x,
        (&format!("{p}.conv1"), &format!("{p}.bn1")),
        1,
        (true, None),
    )?;
    let h = conv_bn(
        g,
        w,
        &format!("{p}:conv2"),
        h,
        (&format!("{p}.conv2.1"), &format!("{p}.bn2")),
        stride,
        (true, None),
    )?;
    conv_bn(
        g,
        w,
        p,
        h,
        (&format!("{p}.conv3"), &format!("{p}.bn3")),
        1,
        (true, Some(identity)),
    )
}

fn basic_block(
    g: &mut Graph,
    w: &Weights,
    p: &str,
    x: TensorId,
    stride: usize,
) -> Result<TensorId> {
    let identity = shortcut(g, w, p, x, stride)?;
    let h = conv_bn(
        g,
        w,
        &format!("{p}:conv1"),
        x,
        (&format!("{p}.conv1.1"), &format!("{p}.bn1")),
        stride,
        (true, None),
    )?;
    conv_bn(
        g,
        w,
        p,
        h,
        (&format!("{p}.conv2.1"), &format!("{p}.bn2")),
        1,
        (true, Some(identity)),
    )
}
