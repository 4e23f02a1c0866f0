//! DPC (Pintore, Almansa et al., Computational Visual Media 2023; our definition in
//! ../shared/design/dpc.md): RGB plus optional sparse depth to dense depth. Gated
//! convolutions with a lightweight depthwise gate, spherical padding (circular along
//! W; along H reflect in the encoder and the compression, zeros in the decoder and the
//! head), a residual gated encoder, asymmetric compression widened to W/4 tokens, one
//! pre-norm transformer layer and an upsampling decoder.

use crate::error::{Error, Result};
use crate::graph::{Graph, ResizeMode, TensorId};
use crate::kernels::{Activation, PadMode};
use crate::layers::attention;
use crate::models::random::RandomWeights;
use crate::models::resnet;
use crate::models::slicenet::widen;
use crate::weights::Weights;

/// The encoder's and the compression's padding (`encoder.*`, `compress.*`).
const SPHERICAL: [PadMode; 2] = [PadMode::Reflect, PadMode::Circular];
/// The decoder's and the head's: zeros along H, so that the top and bottom rows differ
/// from the rest (reflection of a map that starts one row high keeps every row equal).
const DECODER_PADDING: [PadMode; 2] = [PadMode::Zeros, PadMode::Circular];
const ELU: Activation = Activation::Elu { alpha: 1.0 };

/// A conv at `path` with bias, spherical padding of k/2, fused `activation`.
fn conv(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    label: &str,
    x: TensorId,
    stride: [usize; 2],
    activation: Activation,
) -> Result<TensorId> {
    resnet::conv_padded(g, w, label, x, path, stride, SPHERICAL, activation)
}

/// `sigmoid(gate_pw(gate_dw(x))) * elu(feature(x))` at `path` (node `path`).
fn gated(g: &mut Graph, w: &Weights, path: &str, x: TensorId, stride: usize) -> Result<TensorId> {
    let s = [stride; 2];
    let feature = conv(
        g,
        w,
        &format!("{path}.feature"),
        &format!("{path}:feature_elu"),
        x,
        s,
        ELU,
    )?;
    let dw = conv(
        g,
        w,
        &format!("{path}.gate_dw"),
        &format!("{path}.gate_dw"),
        x,
        s,
        Activation::Identity,
    )?;
    // The product is the gate conv's epilogue: no separate pass over the features.
    let spec = resnet::ConvSpec {
        path: &format!("{path}.gate_pw"),
        bn: None,
        stride: [1, 1],
        activation: Activation::Sigmoid,
        residual: None,
        gate: Some(feature),
        upsample_rows: false,
    };
    resnet::conv_with_modes(g, w, path, dw, spec, SPHERICAL)
}

fn residual_block(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    x: TensorId,
    stride: usize,
) -> Result<TensorId> {
    let h = gated(g, w, &format!("{path}.conv1"), x, stride)?;
    let h = gated(g, w, &format!("{path}.conv2"), h, 1)?;
    let shortcut = if w.contains(&format!("{path}.shortcut.weight")) {
        let p = format!("{path}.shortcut");
        conv(g, w, &p, &p, x, [stride; 2], Activation::Identity)?
    } else {
        x
    };
    g.add(path, h, shortcut)
}

/// Builds DPC on `rgb` `[1, 3, H, W]` in [0, 1] and `sparse` `[1, 1, H, W]` in metres
/// (0 = no sample); returns dense depth `[1, 1, H, W]` (node "output").
pub fn build(g: &mut Graph, w: &Weights, rgb: TensorId, sparse: TensorId) -> Result<TensorId> {
    let (h, width) = match *g.shape(rgb) {
        [1, 3, h, w] if h % 32 == 0 && w == 2 * h => (h, w),
        ref s => {
            return Err(Error::shape(
                "input",
                format!("DPC takes [1, 3, H, 2H] RGB with H a multiple of 32, got {s:?}"),
            ));
        }
    };
    let x = resnet::normalize(g, rgb)?;
    let x = g.concat("input:rgbd", &[x, sparse], 1)?;
    let stem = gated(g, w, "encoder.stem", x, 2)?;
    let mut f = g.max_pool2d("encoder.pool", stem, [3, 3], [2, 2], [1, 1], SPHERICAL)?;
    let mut levels = Vec::new();
    for (i, stride) in [1, 2, 2, 2].into_iter().enumerate() {
        f = residual_block(g, w, &format!("encoder.layer{}", i + 1), f, stride)?;
        levels.push(f);
    }
    let tokens = width / 4;
    let mut flat = Vec::new();
    for (i, level) in levels.into_iter().enumerate() {
        let mut y = level;
        for j in 0..3 {
            let p = format!("compress.{i}.{j}");
            let label = if j == 2 {
                format!("compress.{i}")
            } else {
                format!("{p}:elu")
            };
            y = conv(g, w, &p, &label, y, [2, 1], ELU)?;
        }
        let y = widen(g, &format!("compress.{i}:widened"), y, tokens)?;
        let s = g.shape(y).to_vec();
        flat.push(g.reshape(&format!("compress.{i}:flat"), y, &[1, s[1] * s[2], tokens])?);
    }
    let seq = g.concat("compress:concat", &flat, 1)?;
    let l = g.shape(seq)[1];
    let seq = g.reshape("compress:features", seq, &[l, tokens])?;
    let seq = g.permute("compress:tokens", seq, &[1, 0])?;
    let pe = g.constant(
        "attention:position_encoding",
        &[tokens, l],
        attention::sinusoidal_encoding(tokens, l),
    )?;
    let seq = g.add("attention:encoded", seq, pe)?;
    let seq = attention::prenorm_encoder_layer(g, w, "attention", seq, 4)?;
    let by_feature = g.permute("attention:by_feature", seq, &[1, 0])?;
    let mut y = g.reshape("decoder:input", by_feature, &[1, l, 1, tokens])?;
    let blocks = h.ilog2() as usize;
    for j in 0..blocks {
        let path = format!("decoder.{j}");
        // Nearest x2 along H is folded into the convolution (no upsampled map is
        // written); the last two blocks double the width first.
        if j + 2 >= blocks {
            y = g.resize(
                &format!("{path}:wider"),
                y,
                [0, 0],
                Some([1.0, 2.0]),
                ResizeMode::Nearest,
            )?;
        }
        let spec = resnet::ConvSpec {
            path: &path,
            bn: None,
            stride: [1, 1],
            activation: ELU,
            residual: None,
            gate: None,
            upsample_rows: true,
        };
        y = resnet::conv_with_modes(g, w, &path, y, spec, DECODER_PADDING)?;
    }
    let depth = resnet::conv_padded(
        g,
        w,
        "head",
        y,
        "head",
        [1, 1],
        DECODER_PADDING,
        Activation::Identity,
    )?;
    g.reshape("output", depth, &[1, 1, h, width])
}

/// DPC compiled for one input size: load once, predict many.
pub struct Dpc {
    exe: crate::graph::Executable,
    size: [usize; 2],
}

impl Dpc {
    /// The input size (H, 2H) of weights made per dpc.md: their metadata's, else
    /// from the decoder, whose log2(H) blocks each double the height from 1 row.
    pub fn size_of(w: &Weights) -> Result<[usize; 2]> {
        if let Some(size) = w.input_size()? {
            return Ok(size);
        }
        let blocks = (0..)
            .take_while(|j| w.contains(&format!("decoder.{j}.weight")))
            .count();
        if blocks < 5 {
            return Err(w.error(format!(
                "{blocks} decoder blocks (decoder.{{j}}.weight): DPC needs at least 5 (height 32)"
            )));
        }
        Ok([1 << blocks, 2 << blocks])
    }

    /// Compiles DPC from `w` for an input of `size` (H, W).
    pub fn build_for(gpu: &crate::gpu::Gpu, w: &Weights, size: [usize; 2]) -> Result<Self> {
        w.check_model(crate::models::Model::Dpc)?;
        let mut g = Graph::new();
        let rgb = g.input("rgb", &[1, 3, size[0], size[1]])?;
        let sparse = g.input("sparse", &[1, 1, size[0], size[1]])?;
        let depth = build(&mut g, w, rgb, sparse)?;
        g.output(depth);
        w.check_all_used(crate::models::Model::Dpc)?;
        Ok(Self {
            exe: crate::graph::Executable::new(gpu, g)?,
            size,
        })
    }

    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// The compiled graph (inputs `rgb`, `sparse`; output `output`), e.g. to run it
    /// with the outputs left on the device.
    pub fn executable(&self) -> &crate::graph::Executable {
        &self.exe
    }

    /// Depth in metres `[H, W]` from `rgb` `[1, 3, H, W]` in [0, 1] and `sparse`
    /// `[1, 1, H, W]` in metres (0 = no sample; all zeros = pure prediction).
    pub fn predict(
        &self,
        rgb: &crate::tensor::HostTensor,
        sparse: &crate::tensor::HostTensor,
    ) -> Result<crate::tensor::HostTensor> {
        let options = crate::graph::RunOptions::default();
        let mut out = self
            .exe
            .run(&[("rgb", rgb), ("sparse", sparse)], &options)?;
        let depth = out.outputs.remove("output").expect("the graph's output");
        Ok(crate::tensor::HostTensor::new(&self.size, depth.data))
    }
}

/// Seeded random weights of DPC for an input of `[h, 2h]` (dpc.md's shapes).
pub fn random_weights([h, _]: [usize; 2], seed: u64) -> Weights {
    let mut r = RandomWeights::new(seed);
    let gated = |r: &mut RandomWeights, path: &str, ci: usize, co: usize, k: usize| {
        r.conv_bias(&format!("{path}.feature"), co, ci, k);
        r.add(format!("{path}.gate_dw.weight"), &[ci, 1, k, k], k * k);
        r.add(format!("{path}.gate_dw.bias"), &[ci], k * k);
        r.conv_bias(&format!("{path}.gate_pw"), co, ci, 1);
    };
    gated(&mut r, "encoder.stem", 4, 64, 7);
    let mut ci = 64;
    for (i, co) in [64, 128, 256, 512].into_iter().enumerate() {
        let p = format!("encoder.layer{}", i + 1);
        gated(&mut r, &format!("{p}.conv1"), ci, co, 3);
        gated(&mut r, &format!("{p}.conv2"), co, co, 3);
        if i > 0 {
            r.conv_bias(&format!("{p}.shortcut"), co, ci, 1);
        }
        for (j, (a, b)) in [(co, co / 2), (co / 2, co / 4), (co / 4, co / 4)]
            .into_iter()
            .enumerate()
        {
            r.conv_bias(&format!("compress.{i}.{j}"), b, a, 3);
        }
        ci = co;
    }
    let l = 2 * h;
    r.transformer_layer("attention", l, 2048);
    let mut c = l;
    for j in 0..h.ilog2() {
        let co = (c / 2).max(8);
        r.conv_bias(&format!("decoder.{j}"), co, c, 3);
        c = co;
    }
    r.conv_bias("head", 1, c, 3);
    r.into_weights("random DPC")
}
