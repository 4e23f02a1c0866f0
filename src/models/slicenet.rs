//! SliceNet (Pintore et al., CVPR 2021; docs/networks/slicenet.md): a ResNet
//! encoder, asymmetric (2,1) slicing of each level widened to the image width, a
//! 2-layer bidirectional LSTM over the columns, and a nearest-(2,1) upsampling
//! decoder. Built from weights with the authors' state-dict names; a node is labelled
//! with a module path only where its tensor is that module's output, element for
//! element (others get `{path}:{step}` labels).

use crate::error::{Error, Result};
use crate::graph::{Executable, Graph, RunOptions, TensorId};
use crate::layers::encoder::Encoder;
use crate::layers::resnet::ResNetConfig;
use crate::layers::slicing::{self, conv_bn_prelu, widen};
use crate::layers::{self};
use crate::models::{
    Input, Network, Output, Part, check_model, count_of, doubled_height, stated_size, width_of,
};
use crate::tensor::HostTensor;
use crate::weights::{Vars, Weights};

const ENCODER: &str = "feature_extractor.encoder";

/// The published input sizes (`full_size` false / true).
pub const PUBLISHED_SIZES: [[usize; 2]; 2] = [[256, 512], [512, 1024]];

/// What fixes SliceNet's shapes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SliceNetConfig {
    /// (H, W): H = 2^(decoder blocks); any W the levels' widths divide.
    pub size: [usize; 2],
    /// The encoder under `feature_extractor.encoder` (published: ResNet-50).
    pub encoder: Encoder,
    /// LSTM units per direction (published: 512).
    pub hidden: usize,
    /// Output channels of each decoder block (the last: 1).
    pub decoder: Vec<usize>,
}

impl SliceNetConfig {
    /// The same weights at input size `size`: another width is fine, another height
    /// needs other weights (the LSTM's input and the decoder's depth depend on it).
    pub fn at_size(&self, size: [usize; 2]) -> Result<Self> {
        if size[0] != self.size[0] {
            let [h, w] = self.size;
            return Err(Error::shape(
                "input",
                format!(
                    "a {}x{} input needs another LSTM input and decoder: these weights are for another input size (height {h}, e.g. {h}x{w})",
                    size[0], size[1]
                ),
            ));
        }
        Ok(Self {
            size,
            ..self.clone()
        })
    }
}

/// SliceNet compiled for one input size: load once, predict many.
pub struct SliceNet {
    exe: Executable,
    size: [usize; 2],
}

impl Network for SliceNet {
    type Config = SliceNetConfig;
    const MODEL: crate::models::Model = crate::models::Model::SliceNet;
    const OUTPUT: Output = Output::DepthMap;
    const PARTS: [Part; 4] = [
        ("encoder", &[]),
        ("slicing", &["slicing_module"]),
        ("lstm", &["bi_rnn"]),
        ("decoder", &["decoder", "output"]),
    ];

    fn compiled(exe: Executable, config: &SliceNetConfig) -> Self {
        Self {
            exe,
            size: config.size,
        }
    }

    fn config_of(w: &Weights) -> Result<SliceNetConfig> {
        check_model(w, Self::MODEL)?;
        let block = |j: usize| format!("decoder.{j}.layers.0.1.weight");
        let decoder = (0..count_of(w, block))
            .map(|j| width_of(w, &block(j)))
            .collect::<Result<Vec<_>>>()?;
        if decoder.is_empty() {
            return Err(w.error("no decoder blocks (decoder.0.layers.0.1.weight)"));
        }
        let height = doubled_height(w, decoder.len())?;
        let own = [height, 2 * height];
        let size = stated_size(w)?.unwrap_or(own);
        let config = SliceNetConfig {
            size: own,
            encoder: Encoder::of(w, ENCODER)?,
            hidden: w
                .shape_of("bi_rnn.weight_hh_l0")?
                .get(1)
                .copied()
                .unwrap_or(0),
            decoder,
        };
        config.at_size(size)
    }

    fn published(size: [usize; 2]) -> Result<SliceNetConfig> {
        let h = size[0];
        if !h.is_power_of_two() || h < 32 {
            return Err(Error::shape(
                "input",
                format!(
                    "SliceNet's decoder doubles a 1-row map to the height: {h} is no power of two from 32"
                ),
            ));
        }
        let hidden = 512;
        let blocks = h.ilog2() as usize;
        let mut decoder: Vec<usize> = (1..blocks).map(|j| (2 * hidden) >> j).collect();
        decoder.push(1);
        Ok(SliceNetConfig {
            size,
            encoder: Encoder::ResNet(ResNetConfig::RESNET50),
            hidden,
            decoder,
        })
    }

    fn inputs(config: &SliceNetConfig) -> Vec<Input> {
        vec![Input::rgb(config.size)]
    }

    /// SliceNet on `rgb` `[1, 3, H, W]` in [0, 1]: depth `[1, H, W]` in metres.
    fn build(
        g: &mut Graph,
        vs: &Vars,
        config: &SliceNetConfig,
        inputs: &[TensorId],
    ) -> Result<TensorId> {
        let rgb = inputs[0];
        let [h, width] = config.size;
        if g.shape(rgb) != [1, 3, h, width] {
            return Err(Error::shape(
                "input",
                format!(
                    "SliceNet takes [1, 3, {h}, {width}] RGB, got {:?}",
                    g.shape(rgb)
                ),
            ));
        }
        let blocks = config.decoder.len();
        let height = u32::try_from(blocks)
            .ok()
            .and_then(|b| 1usize.checked_shl(b));
        if height != Some(h) {
            return Err(Error::shape(
                "decoder",
                format!(
                    "the weights' decoder has {blocks} blocks, giving height 2^{blocks}; the input has height {h}"
                ),
            ));
        }
        let x = config.encoder.normalize(g, rgb)?;
        let levels = config.encoder.features(g, &vs.pp(ENCODER), x)?;
        let slicing = vs.pp("slicing_module");
        let mut sliced = Vec::new();
        for (i, level) in levels.into_iter().enumerate() {
            let module = slicing.pp("slc_lst").pp(i);
            let mut y = level;
            let c = g.shape(level)[1];
            for (j, out) in [c / 2, c / 4, c / 8].into_iter().enumerate() {
                let block = module.pp("layer").pp(j);
                y = conv_bn_prelu(g, &block, y, out, [2, 1], false)?;
            }
            sliced.push((
                module.path().to_string(),
                widen(g, module.path(), y, width)?,
            ));
        }
        let seq = slicing::columns(g, slicing.path(), &sliced)?;
        let hidden_out = layers::bidirectional_lstm(g, &vs.pp("bi_rnn"), seq, config.hidden, 2)?;
        let channels_out = g.shape(hidden_out)[1];
        let by_feature = g.permute("bi_rnn:by_feature", hidden_out, &[1, 0])?;
        // Dropout is the identity at inference.
        let mut y = g.reshape("bi_rnn:as_image", by_feature, &[1, channels_out, 1, width])?;
        for (j, &out) in config.decoder.iter().enumerate() {
            y = conv_bn_prelu(g, &vs.pp("decoder").pp(j), y, out, [1, 1], true)?;
        }
        g.reshape("output", y, &[1, h, width])
    }
}

network_calls!(SliceNet);

impl SliceNet {
    /// Depth in metres `[H, W]` of `rgb` `[1, 3, H, W]` in [0, 1].
    pub fn predict(&self, rgb: &HostTensor) -> Result<HostTensor> {
        let run = self.exe.run(&[("rgb", rgb)], &RunOptions::default())?;
        let depth = run.into_single_output();
        Ok(HostTensor::new(&[self.size[0], self.size[1]], depth.data))
    }
}
