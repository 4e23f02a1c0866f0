//! Op-level cases: each kernel family against PyTorch's own module or function.
//!
//! Tolerances per family, from the errors measured on lavapipe with
//! `PANO_REPORT_ERRORS=1 cargo test --test reference -- --nocapture` (worst
//! max|a-b| / max|ref| over the layers of the family's cases):
//! - convolutions and linear layers, f32 sums in another order than PyTorch's:
//!   measured <= 3.5e-7 (reductions of up to 196 terms); rtol 1e-5, the engine tests'
//!   bound, leaves margin for longer reductions without hiding an indexing error
//!   (those show as errors of order 1);
//! - batch norm folded into the weights (one rounding per weight): 1.6e-7, same bound;
//! - pooling and nearest resize: exact; bilinear: the same formula, <= 1.3e-7,
//!   rtol 1e-6;
//! - layer norm 1.2e-7, softmax 4.1e-8, attention 3.0e-7, the pre-norm transformer
//!   layer 3.2e-7 (exp, rsqrt, two matmuls): rtol 1e-5;
//! - the 2-layer bidirectional LSTM over 9 steps: 5.2e-7, rtol 1e-5 (long sequences
//!   are measured with the networks).

use pano_gpu::WeightSource;
use pano_gpu::layers::attention;
use pano_gpu::{Activation, BatchNorm, Conv2d, PadMode, ResizeMode, TensorId};

use crate::compare::{Dump, Tolerance, check, report};

const CONV: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-5,
};
const EXACT: Tolerance = Tolerance {
    atol: 0.0,
    rtol: 0.0,
};
const INTERPOLATION: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-6,
};
const RECURRENT: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-5,
};
const NORMALISATION: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-5,
};

fn pad_modes(dump: &Dump) -> [PadMode; 2] {
    let modes: Vec<PadMode> = dump.config["modes"]
        .as_array()
        .expect("modes")
        .iter()
        .map(|m| match m.as_str().expect("a mode") {
            "zeros" => PadMode::Zeros,
            "circular" => PadMode::Circular,
            "reflect" => PadMode::Reflect,
            other => panic!("unknown padding mode {other}"),
        })
        .collect();
    [modes[0], modes[1]]
}

fn pair(v: Vec<usize>) -> [usize; 2] {
    [v[0], v[1]]
}

/// A conv case: module `module` (its own padding folded into per-axis modes).
fn conv_case(case: &str, module: &str, groups: usize) {
    let dump = Dump::load(case);
    let w = dump.get(&format!("{module}.weight"));
    let bias = dump
        .tensors
        .contains(&format!("{module}.bias"))
        .then(|| dump.get(&format!("{module}.bias")));
    let worst = check(&dump, CONV, |g, ids| {
        let conv = Conv2d {
            weight: &w.data,
            weight_shape: [w.shape[0], w.shape[1], w.shape[2], w.shape[3]],
            bias: bias.map(|b| b.data.as_slice()),
            stride: pair(dump.config_usizes("stride")),
            padding: pair(dump.config_usizes("padding")),
            padding_end: None,
            pad_mode: pad_modes(&dump),
            groups,
            ..Default::default()
        };
        let y = g.conv2d(module, ids[0], &conv).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report(case, worst);
}

#[test]
fn conv_zero_padding() {
    conv_case("conv_zeros", "conv", 1);
}

#[test]
fn conv_lr_pad_stride_2_1() {
    conv_case("conv_circular_w_stride21", "conv.1", 1);
}

#[test]
fn conv_reflect() {
    conv_case("conv_reflect_5x5", "conv", 1);
}

#[test]
fn conv_spherical_padding_stride_2() {
    conv_case("conv_spherical_stride2", "conv.1", 1);
}

#[test]
fn depthwise_conv_spherical_padding() {
    conv_case("depthwise_spherical", "conv.1", 5);
}

#[test]
fn conv_batch_norm_prelu_fused() {
    let dump = Dump::load("conv_bn_prelu");
    let w = dump.get("block.0.weight");
    let t = |k: &str| &dump.get(&format!("block.1.{k}")).data;
    let worst = check(&dump, CONV, |g, ids| {
        let conv = Conv2d {
            weight: &w.data,
            weight_shape: [w.shape[0], w.shape[1], w.shape[2], w.shape[3]],
            batch_norm: Some(BatchNorm {
                weight: t("weight"),
                bias: t("bias"),
                running_mean: t("running_mean"),
                running_var: t("running_var"),
                eps: 1e-5,
            }),
            stride: [1, 1],
            padding: pair(dump.config_usizes("padding")),
            padding_end: None,
            activation: Activation::Prelu(dump.get("block.2.weight").data.clone()),
            ..Default::default()
        };
        // One fused node stands for the conv, the batch norm and the PReLU.
        let y = g.conv2d("block.2", ids[0], &conv).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("conv_bn_prelu", worst);
}

#[test]
fn max_pool() {
    let dump = Dump::load("maxpool_3x3_s2");
    check(&dump, EXACT, |g, ids| {
        let y = g
            .max_pool2d(
                "pool",
                ids[0],
                pair(dump.config_usizes("kernel")),
                pair(dump.config_usizes("stride")),
                pair(dump.config_usizes("padding")),
                [PadMode::Zeros; 2],
            )
            .unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
}

#[test]
fn interpolate_nearest_scale_2_1() {
    let dump = Dump::load("interpolate_nearest_2x1");
    check(&dump, EXACT, |g, ids| {
        let y = g
            .resize(
                "resize",
                ids[0],
                [0, 0],
                Some([2.0, 1.0]),
                ResizeMode::Nearest,
            )
            .unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
}

#[test]
fn interpolate_bilinear_both_align_corners() {
    for align_corners in [false, true] {
        let dump = Dump::load(&format!("interpolate_bilinear_align_{align_corners}"));
        let worst = check(&dump, INTERPOLATION, |g, ids| {
            let size = pair(dump.config_usizes("size"));
            let y = g
                .resize(
                    "resize",
                    ids[0],
                    size,
                    None,
                    ResizeMode::Bilinear { align_corners },
                )
                .unwrap();
            g.reshape("output", y, &dump.get("output").shape).unwrap();
        });
        report(&dump.name, worst);
    }
}

#[test]
fn linear() {
    let dump = Dump::load("linear");
    let worst = check(&dump, CONV, |g, ids| {
        let y = g
            .linear(
                "fc",
                ids[0],
                &dump.get("fc.weight").data,
                Some(&dump.get("fc.bias").data),
                Activation::Identity,
            )
            .unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("linear", worst);
}

#[test]
fn layer_norm_and_softmax() {
    let dump = Dump::load("layer_norm");
    let worst = check(&dump, NORMALISATION, |g, ids| {
        let affine = (
            dump.get("norm.weight").data.as_slice(),
            dump.get("norm.bias").data.as_slice(),
        );
        let y = g.layer_norm("norm", ids[0], Some(affine), 1e-5).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("layer_norm", worst);
    let dump = Dump::load("softmax");
    let worst = check(&dump, NORMALISATION, |g, ids| {
        let y = g.softmax("softmax", ids[0]).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("softmax", worst);
}

/// (L, 1, E) sequences as [L, E].
fn tokens(g: &mut pano_gpu::Graph, x: TensorId) -> TensorId {
    // (L, N=1, E) -> [L, E]
    let s = g.shape(x).to_vec();
    g.reshape("input:tokens", x, &[s[0], s[2]]).unwrap()
}

#[test]
fn multihead_attention() {
    let dump = Dump::load("multihead_attention");
    let heads = dump.config["heads"].as_u64().unwrap() as usize;
    let worst = check(&dump, NORMALISATION, |g, ids| {
        let x = tokens(g, ids[0]);
        let source = WeightSource::file(&dump.tensors);
        let vs = source.root().pp("attention.self_attn");
        let y = attention::self_attention(g, &vs, x, heads).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("multihead_attention", worst);
}

#[test]
fn transformer_prenorm_layer() {
    let dump = Dump::load("transformer_prenorm");
    let heads = dump.config["heads"].as_u64().unwrap() as usize;
    let worst = check(&dump, NORMALISATION, |g, ids| {
        let x = tokens(g, ids[0]);
        let ff = dump.config_usize("ff");
        let source = WeightSource::file(&dump.tensors);
        let vs = source.root().pp("layer");
        let y = attention::prenorm_encoder_layer(g, &vs, x, heads, ff).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("transformer_prenorm", worst);
}

#[test]
fn lstm_bidirectional_two_layers() {
    let dump = Dump::load("lstm_bidirectional_2_layers");
    let worst = check(&dump, RECURRENT, |g, ids| {
        let x = tokens(g, ids[0]);
        let layers = dump.config_usize("layers");
        let hidden = dump.config_usize("hidden");
        let source = WeightSource::file(&dump.tensors);
        let vs = source.root().pp("rnn");
        let y = pano_gpu::layers::bidirectional_lstm(g, &vs, x, hidden, layers).unwrap();
        g.reshape("output", y, &dump.get("output").shape).unwrap();
    });
    report("lstm_bidirectional_2_layers", worst);
}

#[test]
fn grid_sample_zeros_padding_align_corners() {
    let dump = Dump::load("grid_sample_zeros_align");
    let worst = check(&dump, INTERPOLATION, |g, ids| {
        let n = dump.get("input.grid").shape[2];
        let grid = g.reshape("input:points", ids[1], &[n, 2]).unwrap();
        let sampled = g
            .grid_sample("sample:points_major", ids[0], grid, false)
            .unwrap();
        let by_channel = g.permute("sample:by_channel", sampled, &[1, 0]).unwrap();
        g.reshape("sample", by_channel, &dump.get("output").shape)
            .unwrap();
    });
    report("grid_sample_zeros_align", worst);
}

/// The harness itself: a layer built wrongly (circular instead of zero padding) is
/// caught, and the failure names it in the table.
#[test]
fn a_diverging_layer_is_reported_with_its_neighbours() {
    let dump = Dump::load("conv_zeros");
    let w = dump.get("conv.weight");
    let result = std::panic::catch_unwind(|| {
        check(&dump, CONV, |g, ids| {
            let conv = Conv2d {
                weight: &w.data,
                weight_shape: [w.shape[0], w.shape[1], w.shape[2], w.shape[3]],
                bias: Some(&dump.get("conv.bias").data),
                stride: [1, 1],
                padding: [1, 1],
                padding_end: None,
                pad_mode: [PadMode::Zeros, PadMode::Circular],
                ..Default::default()
            };
            let y = g.conv2d("conv", ids[0], &conv).unwrap();
            g.reshape("output", y, &dump.get("output").shape).unwrap();
        })
    });
    let message = *result
        .expect_err("a wrong padding mode must fail")
        .downcast::<String>()
        .unwrap();
    assert!(message.contains("layer conv diverges"), "{message}");
    assert!(message.contains("<-- fails"), "{message}");
}
