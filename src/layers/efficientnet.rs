//! EfficientNet-Lite (Tan & Le 2019; TensorFlow's Lite variants) as an encoder
//! (docs/networks/efficientnet.md): a 3x3 stride-2 stem, then inverted residual blocks
//! (1x1 expansion, depthwise k x k, 1x1 projection; no squeeze-excitation), ReLU6,
//! TensorFlow's SAME padding (circular along W: a panorama's columns wrap) and batch
//! norm eps 1e-3, with the ImageNet checkpoints' module names (`_conv_stem`, `_bn0`,
//! `_blocks.N.*`). The encoder's four outputs are the stages at strides 4, 8, 16, 32.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::layers::conv::{Conv, LR_PAD};
use crate::weights::{Vars, Weights};

/// TensorFlow's EfficientNet-Lite input: `(v - 127) / 128` for `v` in 0..255.
const MEAN: f32 = 127.0 / 255.0;
const STD: f32 = 128.0 / 255.0;

/// Each stage's stride; a stage starts where a block's output channels change.
const STAGE_STRIDES: [usize; 7] = [1, 2, 2, 2, 1, 2, 1];
/// The stages whose last block is an encoder output (strides 4, 8, 16, 32).
const TAPS: [usize; 4] = [1, 2, 4, 6];

/// The published variants: name, stage output channels, blocks per stage.
const VARIANTS: [(&str, [usize; 7], [usize; 7]); 3] = [
    (
        "efficientnet_lite0",
        [16, 24, 40, 80, 112, 192, 320],
        [1, 2, 2, 3, 3, 4, 1],
    ),
    (
        "efficientnet_lite1",
        [16, 24, 40, 80, 112, 192, 320],
        [1, 3, 3, 4, 4, 5, 1],
    ),
    (
        "efficientnet_lite2",
        [16, 24, 48, 88, 120, 208, 352],
        [1, 3, 3, 4, 4, 5, 1],
    ),
];

/// One inverted residual block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MbConv {
    /// Input channels.
    pub input: usize,
    /// Channels of the depthwise convolution (the input's, or expanded by 1x1).
    pub expanded: usize,
    /// Output channels.
    pub output: usize,
    /// The depthwise kernel's size.
    pub kernel: usize,
    /// The depthwise convolution's stride.
    pub stride: usize,
}

impl MbConv {
    /// Whether the input is added to the output (stride 1, same channels).
    pub fn residual(&self) -> bool {
        self.stride == 1 && self.input == self.output
    }
}

/// The shape of an EfficientNet-Lite: the stem's channels and every block.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EfficientNetLiteConfig {
    /// The stem's output channels (published: 32).
    pub stem: usize,
    /// The blocks in order, seven stages of them.
    pub blocks: Vec<MbConv>,
}

impl EfficientNetLiteConfig {
    /// Whether the weights under `prefix` of `w` are an EfficientNet-Lite's.
    pub fn is_in(w: &Weights, prefix: &str) -> bool {
        w.contains(&format!("{prefix}._conv_stem.weight"))
    }

    /// The EfficientNet-Lite whose weights lie under `prefix` of `w`; strides come from
    /// the stages, found where a block's output channels change.
    pub fn of(w: &Weights, prefix: &str) -> Result<Self> {
        let dim = |key: String, axis: usize| -> Result<usize> {
            match w.shape_of(&key)?.get(axis) {
                Some(&n) if n > 0 => Ok(n),
                _ => Err(w.error(format!("{key} has no axis {axis}"))),
            }
        };
        let stem = dim(format!("{prefix}._conv_stem.weight"), 0)?;
        let block = |i: usize, part: &str| format!("{prefix}._blocks.{i}.{part}.weight");
        let count = (0..)
            .take_while(|&i| w.contains(&block(i, "_depthwise_conv")))
            .count();
        let mut blocks: Vec<MbConv> = Vec::with_capacity(count);
        let mut stage = 0;
        for i in 0..count {
            let expanded = dim(block(i, "_depthwise_conv"), 0)?;
            let output = dim(block(i, "_project_conv"), 0)?;
            let input = blocks.last().map_or(stem, |b| b.output);
            if w.contains(&block(i, "_expand_conv")) {
                let found = dim(block(i, "_expand_conv"), 1)?;
                if found != input {
                    return Err(w.error(format!(
                        "{prefix}._blocks.{i} expands {found} channels, the block before gives {input}"
                    )));
                }
            } else if expanded != input {
                return Err(w.error(format!(
                    "{prefix}._blocks.{i} has no _expand_conv, yet its depthwise conv has {expanded} channels for an input of {input}"
                )));
            }
            let new_stage = blocks.last().is_some_and(|b| b.output != output);
            stage += usize::from(new_stage);
            let Some(&stride) = STAGE_STRIDES.get(stage) else {
                return Err(w.error(format!(
                    "{prefix}._blocks.{i} starts an eighth stage: EfficientNet-Lite has seven"
                )));
            };
            let first = i == 0 || new_stage;
            blocks.push(MbConv {
                input,
                expanded,
                output,
                kernel: dim(block(i, "_depthwise_conv"), 2)?,
                stride: if first { stride } else { 1 },
            });
        }
        if stage + 1 != STAGE_STRIDES.len() {
            return Err(w.error(format!(
                "{prefix}._blocks holds {} stages of blocks, EfficientNet-Lite has seven",
                if count == 0 { 0 } else { stage + 1 }
            )));
        }
        Ok(Self { stem, blocks })
    }

    /// Each stage's output channels and block count.
    fn stages(&self) -> (Vec<usize>, Vec<usize>) {
        let (mut channels, mut counts) = (Vec::new(), Vec::new());
        for b in &self.blocks {
            if channels.last() == Some(&b.output) {
                *counts.last_mut().expect("a stage has a block") += 1;
            } else {
                channels.push(b.output);
                counts.push(1);
            }
        }
        (channels, counts)
    }

    /// The index of the last block of each of the four output stages.
    fn tap_blocks(&self) -> [usize; 4] {
        let (_, counts) = self.stages();
        let ends: Vec<usize> = counts
            .iter()
            .scan(0, |end, n| {
                *end += n;
                Some(*end - 1)
            })
            .collect();
        TAPS.map(|s| ends[s])
    }

    /// The channels of the four outputs.
    pub fn channels(&self) -> [usize; 4] {
        self.tap_blocks().map(|i| self.blocks[i].output)
    }

    /// `efficientnet_lite0` (1, 2) for the published variants, else the stem, each
    /// stage's channels and blocks (`efficientnet_lite-stem8-[8, 12, ...]x[1, 2, ...]`,
    /// the tests' tiny configuration).
    pub fn name(&self) -> String {
        let (channels, counts) = self.stages();
        let published = VARIANTS.iter().find(|(_, c, n)| {
            self.stem == 32 && channels.as_slice() == c && counts.as_slice() == n
        });
        match published {
            Some((name, ..)) => name.to_string(),
            None => format!(
                "efficientnet_lite-stem{}-{channels:?}x{counts:?}",
                self.stem
            ),
        }
    }

    /// TensorFlow's normalisation of RGB in [0, 1] (node `normalize`).
    pub fn normalize(g: &mut Graph, rgb: TensorId) -> Result<TensorId> {
        g.channel_affine("normalize", rgb, &[1.0 / STD; 3], &[-MEAN / STD; 3])
    }

    /// The four stage outputs of the EfficientNet-Lite of module `vs` on `x`.
    pub fn encoder(&self, g: &mut Graph, vs: &Vars, x: TensorId) -> Result<[TensorId; 4]> {
        let mut h = Conv::new(self.stem, 3, LR_PAD)
            .stride([2, 2])
            .batch_norm(vs.pp("_bn0"))
            .tensorflow()
            .activation(Activation::Relu6)
            .build(g, &vs.pp("_conv_stem"), &vs.step("stem"), x)?;
        let taps = self.tap_blocks();
        let mut outputs = [h; 4];
        for (i, b) in self.blocks.iter().enumerate() {
            let block = vs.pp("_blocks").pp(i);
            let input = h;
            if b.expanded != b.input {
                h = Conv::new(b.expanded, 1, LR_PAD)
                    .batch_norm(block.pp("_bn0"))
                    .tensorflow()
                    .activation(Activation::Relu6)
                    .build(g, &block.pp("_expand_conv"), &block.step("expand"), h)?;
            }
            h = Conv::new(b.expanded, b.kernel, LR_PAD)
                .stride([b.stride; 2])
                .depthwise()
                .batch_norm(block.pp("_bn1"))
                .tensorflow()
                .activation(Activation::Relu6)
                .build(g, &block.pp("_depthwise_conv"), &block.step("depthwise"), h)?;
            let mut project = Conv::new(b.output, 1, LR_PAD)
                .batch_norm(block.pp("_bn2"))
                .tensorflow();
            if b.residual() {
                project = project.residual(input);
            }
            h = project.build(g, &block.pp("_project_conv"), block.path(), h)?;
            if let Some(t) = taps.iter().position(|&end| end == i) {
                outputs[t] = h;
            }
        }
        Ok(outputs)
    }
}
