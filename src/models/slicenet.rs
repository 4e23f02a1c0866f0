//! SliceNet (Pintore et al., CVPR 2021; ../shared/design/slicenet.md): a ResNet
//! encoder, asymmetric (2,1) slicing of each level widened to the image width, a
//! 2-layer bidirectional LSTM over the columns, and a nearest-(2,1) upsampling
//! decoder. Built from weights with the authors' state-dict names; a node is labelled
//! with a module path only where its tensor is that module's output, element for
//! element (others get `{path}:{step}` labels).

use std::path::Path;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::graph::{Executable, Graph, ResizeMode, RunOptions, TensorId};
use crate::kernels::Activation;
use crate::layers;
use crate::models::Model;
use crate::models::random::RandomWeights;
use crate::models::resnet::{self, ConvSpec};
use crate::tensor::HostTensor;
use crate::weights::Weights;

const ENCODER: &str = "feature_extractor.encoder";

/// The published input sizes (`full_size` false / true).
pub const PUBLISHED_SIZES: [[usize; 2]; 2] = [[256, 512], [512, 1024]];

/// Conv 3x3 (+bias) + BN + PReLU at `{path}.layers.{0.1,1,2}`, stride `stride`, on
/// `x` upsampled x2 along H (nearest) if `upsample_rows` (the decoder's blocks).
fn conv_block(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    x: TensorId,
    stride: [usize; 2],
    upsample_rows: bool,
) -> Result<TensorId> {
    let slopes = w.get(&format!("{path}.layers.2.weight"))?.data.clone();
    let spec = ConvSpec {
        path: &format!("{path}.layers.0.1"),
        bn: Some(&format!("{path}.layers.1")),
        stride,
        activation: Activation::Prelu(slopes),
        residual: None,
        gate: None,
        upsample_rows,
    };
    resnet::conv(g, w, path, x, spec)
}

/// Height of a level after the three (2,1)-stride convolutions of the slicing.
fn sliced_height(mut h: usize) -> usize {
    for _ in 0..3 {
        h = (h - 1) / 2 + 1;
    }
    h
}

/// The LSTM input size for an input height and the encoder's level channels.
fn sequence_features(height: usize, channels: [usize; 4]) -> usize {
    (0..4)
        .map(|i| channels[i] / 8 * sliced_height(height >> (i + 2)))
        .sum()
}

/// Widening the HorizonNet way: circular pad of one column, bilinear resize of the
/// width to `out_w + 2 * factor`, crop `factor` columns from each side.
pub(crate) fn widen(g: &mut Graph, label: &str, x: TensorId, out_w: usize) -> Result<TensorId> {
    let [_, _, h, w] = [g.shape(x)[0], g.shape(x)[1], g.shape(x)[2], g.shape(x)[3]];
    if out_w % w != 0 {
        return Err(Error::shape(
            label,
            format!("width {w} does not divide the output width {out_w}"),
        ));
    }
    let factor = out_w / w;
    let padded = g.wrap_columns(&format!("{label}:wrapped"), x, 1)?;
    let wide = g.resize(
        &format!("{label}:resized"),
        padded,
        [h, out_w + 2 * factor],
        None,
        ResizeMode::Bilinear {
            align_corners: false,
        },
    )?;
    g.slice(label, wide, 3, factor, out_w)
}

/// Builds SliceNet on `rgb` `[1, 3, H, W]` in [0, 1]; returns depth `[1, H, W]` in metres
/// (node "output"). The input size must be the one the weights were made for.
pub fn build(g: &mut Graph, w: &Weights, rgb: TensorId) -> Result<TensorId> {
    let (h, width) = match *g.shape(rgb) {
        [1, 3, h, w] => (h, w),
        ref s => {
            return Err(Error::shape(
                "input",
                format!("SliceNet takes [1, 3, H, W] RGB, got {s:?}"),
            ));
        }
    };
    let x = resnet::normalize(g, rgb)?;
    let levels = resnet::encoder(g, w, ENCODER, x)?;
    let channels = levels.map(|t| g.shape(t)[1]);
    let features = sequence_features(h, channels);
    let lstm_in = *w.get("bi_rnn.weight_ih_l0")?.shape.last().unwrap_or(&0);
    if lstm_in != features {
        return Err(Error::shape(
            "bi_rnn",
            format!(
                "the weights' LSTM takes {lstm_in} features; a {h}x{width} input gives {features}: these weights are for another input size"
            ),
        ));
    }
    let mut sliced = Vec::new();
    for (i, level) in levels.into_iter().enumerate() {
        let mut y = level;
        for j in 0..3 {
            y = conv_block(
                g,
                w,
                &format!("slicing_module.slc_lst.{i}.layer.{j}"),
                y,
                [2, 1],
                false,
            )?;
        }
        let label = format!("slicing_module.slc_lst.{i}");
        let y = widen(g, &label, y, width)?;
        let s = g.shape(y).to_vec();
        sliced.push(g.reshape(&format!("{label}:flat"), y, &[1, s[1] * s[2], width])?);
    }
    let seq = g.concat("slicing_module:concat", &sliced, 1)?;
    let seq = g.reshape("slicing_module:features", seq, &[features, width])?;
    let seq = g.permute("slicing_module:by_column", seq, &[1, 0])?;
    let hidden_out = layers::bidirectional_lstm(g, w, "bi_rnn", seq, 2)?;
    let channels_out = g.shape(hidden_out)[1];
    let by_feature = g.permute("bi_rnn:by_feature", hidden_out, &[1, 0])?;
    // Dropout is the identity at inference.
    let mut y = g.reshape("bi_rnn:as_image", by_feature, &[1, channels_out, 1, width])?;
    let blocks = decoder_blocks(w);
    if 1 << blocks != h {
        return Err(Error::shape(
            "decoder",
            format!(
                "the weights' decoder has {blocks} blocks, giving height {}; the input has height {h}",
                1 << blocks
            ),
        ));
    }
    for j in 0..blocks {
        y = conv_block(g, w, &format!("decoder.{j}"), y, [1, 1], true)?;
    }
    g.reshape("output", y, &[1, h, width])
}

/// SliceNet compiled for one input size: load once, predict many.
pub struct SliceNet {
    exe: Executable,
    size: [usize; 2],
}

impl SliceNet {
    /// Loads weights (safetensors, the authors' key names) and compiles the network for
    /// the published size they were made for (256x512 or 512x1024).
    pub fn load(gpu: &Gpu, path: &Path) -> Result<Self> {
        let w = Weights::load(path)?;
        let size = match w.input_size()? {
            Some(size) => size,
            None => input_size(&w)?,
        };
        Self::build_for(gpu, &w, size)
    }

    /// Compiles the network from `w` for an input of `size` (H, W).
    pub fn build_for(gpu: &Gpu, w: &Weights, size: [usize; 2]) -> Result<Self> {
        w.check_model(Model::SliceNet)?;
        let mut g = Graph::new();
        let rgb = g.input("rgb", &[1, 3, size[0], size[1]])?;
        let depth = build(&mut g, w, rgb)?;
        g.output(depth);
        w.check_all_used(Model::SliceNet)?;
        Ok(Self {
            exe: Executable::new(gpu, g)?,
            size,
        })
    }

    /// The input size (H, W) the network was compiled for.
    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// Depth in metres `[H, W]` of `rgb` `[1, 3, H, W]` in [0, 1].
    pub fn predict(&self, rgb: &HostTensor) -> Result<HostTensor> {
        let mut out = self.exe.run(&[("rgb", rgb)], &RunOptions::default())?;
        let depth = out.outputs.remove("output").expect("the graph's output");
        Ok(HostTensor::new(&[self.size[0], self.size[1]], depth.data))
    }

    pub fn executable(&self) -> &Executable {
        &self.exe
    }
}

/// The decoder's blocks: each doubles the height, from 1 row to the input's.
fn decoder_blocks(w: &Weights) -> usize {
    (0..)
        .take_while(|j| w.contains(&format!("decoder.{j}.layers.0.1.weight")))
        .count()
}

/// The input size (H, W) SliceNet weights are made for: H is 2^(decoder blocks), W = 2H
/// (the published checkpoints: [`PUBLISHED_SIZES`]).
pub fn input_size(w: &Weights) -> Result<[usize; 2]> {
    match decoder_blocks(w) {
        0 => Err(w.error("no decoder blocks (decoder.0.layers.0.1.weight)")),
        blocks => Ok([1 << blocks, 2 << blocks]),
    }
}

/// The backbone's name (`resnet50`).
pub fn backbone(w: &Weights) -> Result<String> {
    resnet::backbone_name(w, ENCODER)
}

/// Seeded random weights of SliceNet-ResNet50 for an input of `[h, w]` (benchmarks:
/// the speed does not depend on the values; no file is needed).
pub fn random_weights([h, _]: [usize; 2], seed: u64) -> Weights {
    let mut r = RandomWeights::new(seed);
    r.resnet(ENCODER, [3, 4, 6, 3], true);
    let channels = [256, 512, 1024, 2048];
    for (i, c) in channels.into_iter().enumerate() {
        for (j, (ci, co)) in [(c, c / 2), (c / 2, c / 4), (c / 4, c / 8)]
            .into_iter()
            .enumerate()
        {
            random_conv_block(
                &mut r,
                &format!("slicing_module.slc_lst.{i}.layer.{j}"),
                ci,
                co,
            );
        }
    }
    let hidden = 512;
    for l in 0..2 {
        let input = if l == 0 {
            sequence_features(h, channels)
        } else {
            2 * hidden
        };
        for d in ["", "_reverse"] {
            r.add(
                format!("bi_rnn.weight_ih_l{l}{d}"),
                &[4 * hidden, input],
                input,
            );
            r.add(
                format!("bi_rnn.weight_hh_l{l}{d}"),
                &[4 * hidden, hidden],
                hidden,
            );
            r.add(format!("bi_rnn.bias_ih_l{l}{d}"), &[4 * hidden], hidden);
            r.add(format!("bi_rnn.bias_hh_l{l}{d}"), &[4 * hidden], hidden);
        }
    }
    let blocks = h.ilog2() as usize;
    let mut c = 2 * hidden;
    for j in 0..blocks {
        let co = if j + 1 == blocks { 1 } else { c / 2 };
        random_conv_block(&mut r, &format!("decoder.{j}"), c, co);
        c = co;
    }
    r.into_weights("random SliceNet-ResNet50")
}

/// Conv 3x3 + bias, BN, PReLU under `{path}.layers`.
fn random_conv_block(r: &mut RandomWeights, path: &str, ci: usize, co: usize) {
    r.conv_bias(&format!("{path}.layers.0.1"), co, ci, 3);
    r.batch_norm(&format!("{path}.layers.1"), co);
    r.add(format!("{path}.layers.2.weight"), &[co], 3);
}
