//! DPC (Pintore, Almansa et al., Computational Visual Media 2023; our definition in
//! docs/networks/dpc.md): RGB plus optional sparse depth to dense depth. Gated
//! convolutions with a lightweight depthwise gate, spherical padding (circular along
//! W; along H reflect in the encoder and the compression, zeros in the decoder and the
//! head), a residual gated encoder, asymmetric compression widened to W/4 tokens, one
//! pre-norm transformer layer and an upsampling decoder.

use crate::error::{Error, Result};
use crate::graph::{Executable, Graph, RunOptions, TensorId};
use crate::kernels::resize::ResizeMode;
use crate::kernels::{Activation, PadMode};
use crate::layers::attention;
use crate::layers::conv::Conv;
use crate::layers::gated::{gated_conv, gated_residual};
use crate::layers::resnet;
use crate::layers::slicing::{self, widen};
use crate::models::{
    Input, Network, Output, Part, check_model, count_of, doubled_height, stated_size, width_of,
};
use crate::tensor::HostTensor;
use crate::weights::{Vars, Weights};

/// The encoder's and the compression's padding (`encoder.*`, `compress.*`).
const SPHERICAL: [PadMode; 2] = [PadMode::Reflect, PadMode::Circular];
/// The decoder's and the head's: zeros along H, so that the top and bottom rows differ
/// from the rest (reflection of a map that starts one row high keeps every row equal).
const DECODER_PADDING: [PadMode; 2] = [PadMode::Zeros, PadMode::Circular];
const ELU: Activation = Activation::Elu { alpha: 1.0 };
const HEADS: usize = 4;
/// The decoder narrows by half per block, to no fewer channels than this (the head's
/// input).
const DECODER_MIN: usize = 8;

/// What fixes DPC's shapes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DpcConfig {
    /// (H, 2H), H a power of two from 32.
    pub size: [usize; 2],
    /// The stem's channels (docs/networks/dpc.md: 64; the tests' tiny network: 8).
    pub base: usize,
    /// The transformer's feed-forward width (docs/networks/dpc.md: 2048).
    pub ff: usize,
}

/// DPC compiled for one input size: load once, predict many.
pub struct Dpc {
    exe: Executable,
    size: [usize; 2],
}

impl Network for Dpc {
    type Config = DpcConfig;
    const MODEL: crate::models::Model = crate::models::Model::Dpc;
    const OUTPUT: Output = Output::DepthMap;
    const PARTS: [Part; 4] = [
        ("encoder", &[]),
        ("compress", &["compress"]),
        ("attention", &["attention"]),
        ("decoder", &["decoder", "head", "output"]),
    ];

    fn compiled(exe: Executable, config: &DpcConfig) -> Self {
        Self {
            exe,
            size: config.size,
        }
    }

    /// The size is the metadata's, else from the decoder, whose log2(H) blocks each
    /// double the height from 1 row.
    fn config_of(w: &Weights) -> Result<DpcConfig> {
        check_model(w, Self::MODEL)?;
        let size = match stated_size(w)? {
            Some(size) => size,
            None => {
                let blocks = count_of(w, |j| format!("decoder.{j}.weight"));
                if blocks < 5 {
                    return Err(w.error(format!(
                        "{blocks} decoder blocks (decoder.{{j}}.weight): DPC needs at least 5 (height 32)"
                    )));
                }
                let height = doubled_height(w, blocks)?;
                [height, 2 * height]
            }
        };
        Ok(DpcConfig {
            size,
            base: width_of(w, "encoder.stem.feature.weight")?,
            ff: width_of(w, "attention.linear1.weight")?,
        })
    }

    fn published(size: [usize; 2]) -> Result<DpcConfig> {
        Ok(DpcConfig {
            size,
            base: 64,
            ff: 2048,
        })
    }

    fn inputs(config: &DpcConfig) -> Vec<Input> {
        vec![Input::rgb(config.size), Input::sparse(config.size)]
    }

    /// DPC on `rgb` `[1, 3, H, W]` in [0, 1] and `sparse` `[1, 1, H, W]` in metres
    /// (0 = no sample): dense depth `[1, 1, H, W]`.
    fn build(
        g: &mut Graph,
        vs: &Vars,
        config: &DpcConfig,
        inputs: &[TensorId],
    ) -> Result<TensorId> {
        let (rgb, sparse) = (inputs[0], inputs[1]);
        let (h, width) = match *g.shape(rgb) {
            [1, 3, h, w] if h % 32 == 0 && w == 2 * h && h.is_power_of_two() => (h, w),
            ref s => {
                return Err(Error::shape(
                    "input",
                    format!("DPC takes [1, 3, H, 2H] RGB with H a power of two from 32, got {s:?}"),
                ));
            }
        };
        let x = resnet::normalize(g, rgb)?;
        let x = g.concat("input:rgbd", &[x, sparse], 1)?;
        let encoder = vs.pp("encoder");
        let base = config.base;
        let stem = gated_conv(g, &encoder.pp("stem"), x, (base, 7, 2), SPHERICAL)?;
        let mut f = g.max_pool2d("encoder.pool", stem, [3, 3], [2, 2], [1, 1], SPHERICAL)?;
        let mut levels = Vec::new();
        for (i, stride) in [1, 2, 2, 2].into_iter().enumerate() {
            let layer = encoder.pp(format!("layer{}", i + 1));
            f = gated_residual(g, &layer, f, base << i, stride, SPHERICAL)?;
            levels.push(f);
        }
        let tokens = width / 4;
        let mut widened = Vec::new();
        for (i, level) in levels.into_iter().enumerate() {
            let module = vs.pp("compress").pp(i);
            let c = base << i;
            let mut y = level;
            for (j, out) in [c / 2, c / 4, c / 4].into_iter().enumerate() {
                let label = if j == 2 {
                    module.path().to_string()
                } else {
                    module.pp(j).step("elu")
                };
                y = Conv::new(out, 3, SPHERICAL)
                    .stride([2, 1])
                    .with_bias()
                    .activation(ELU)
                    .build(g, &module.pp(j), &label, y)?;
            }
            let y = widen(g, &module.step("widened"), y, tokens)?;
            widened.push((module.path().to_string(), y));
        }
        let seq = slicing::columns(g, "compress", &widened)?;
        let l = g.shape(seq)[1];
        let pe = g.constant(
            "attention:position_encoding",
            &[tokens, l],
            attention::sinusoidal_encoding(tokens, l),
        )?;
        let seq = g.add("attention:encoded", seq, pe)?;
        let seq = attention::prenorm_encoder_layer(g, &vs.pp("attention"), seq, HEADS, config.ff)?;
        let by_feature = g.permute("attention:by_feature", seq, &[1, 0])?;
        let mut y = g.reshape("decoder:input", by_feature, &[1, l, 1, tokens])?;
        let blocks = h.ilog2() as usize;
        let mut c = l;
        for j in 0..blocks {
            let block = vs.pp("decoder").pp(j);
            // Nearest x2 along H is folded into the convolution (no upsampled map is
            // written); the last two blocks double the width first.
            if j + 2 >= blocks {
                y = g.resize(
                    &block.step("wider"),
                    y,
                    [0, 0],
                    Some([1.0, 2.0]),
                    ResizeMode::Nearest,
                )?;
            }
            c = (c / 2).max(DECODER_MIN);
            y = Conv::new(c, 3, DECODER_PADDING)
                .with_bias()
                .activation(ELU)
                .upsample_rows()
                .build(g, &block, block.path(), y)?;
        }
        let head = vs.pp("head");
        let depth = Conv::new(1, 3, DECODER_PADDING)
            .with_bias()
            .build(g, &head, head.path(), y)?;
        g.reshape("output", depth, &[1, 1, h, width])
    }
}

network_calls!(Dpc);

impl Dpc {
    /// Depth in metres `[H, W]` from `rgb` `[1, 3, H, W]` in [0, 1] and `sparse`
    /// `[1, 1, H, W]` in metres (0 = no sample; all zeros = pure prediction).
    pub fn predict(&self, rgb: &HostTensor, sparse: &HostTensor) -> Result<HostTensor> {
        let options = RunOptions::default();
        let run = self
            .exe
            .run(&[("rgb", rgb), ("sparse", sparse)], &options)?;
        let depth = run.into_single_output();
        Ok(HostTensor::new(&self.size, depth.data))
    }
}
