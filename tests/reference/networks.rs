//! The network dumps. Until a network runs on the Rust side, its dumps stand alone:
//! these tests check that each loads and holds the layout its spec defines (state-dict
//! names and shapes, parameter counts, outputs), so that the model issues can build on
//! them. Tiny configurations run in CI; the full-size ones are opt-in (`--ignored`,
//! after `python tests/reference/generate.py --full`).

use crate::compare::Dump;

/// Parameters (not buffers) in a dump's state dict.
fn parameter_count(dump: &Dump) -> usize {
    dump.tensors
        .keys()
        .filter(|k| !k.contains("running_") && !k.ends_with("num_batches_tracked"))
        .filter(|k| {
            k.ends_with("weight")
                || k.ends_with("bias")
                || k.contains("weight_")
                || k.contains("bias_")
        })
        .map(|k| dump.get(k).len())
        .sum()
}

fn assert_finite_with_spread(dump: &Dump, key: &str) {
    let t = &dump.get(key).data;
    assert!(
        t.iter().all(|v| v.is_finite()),
        "{}: {key} has non-finite values",
        dump.name
    );
    let mean = t.iter().map(|&v| f64::from(v)).sum::<f64>() / t.len() as f64;
    let var = t
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / t.len() as f64;
    assert!(
        var.sqrt() > 0.05,
        "{}: {key} has vanishing spread (std {})",
        dump.name,
        var.sqrt()
    );
}

/// Sliced height of a level: three stride-2 3x3 convolutions with padding 1.
fn sliced(mut h: usize) -> usize {
    for _ in 0..3 {
        h = (h - 1) / 2 + 1;
    }
    h
}

fn check_slicenet(dump: &Dump, channels: [usize; 4]) {
    let (h, w, hidden) = (
        dump.config_usize("height"),
        dump.config_usize("width"),
        dump.config_usize("hidden"),
    );
    assert_eq!(dump.get("input.rgb").shape, [1, 3, h, w]);
    assert_eq!(dump.get("output").shape, [1, h, w]);
    // LR_PAD: the stem and every 3x3 conv carry `.1`; 1x1 convs keep plain names.
    assert_eq!(
        dump.get("feature_extractor.encoder.conv1.1.weight").shape[2..],
        [7, 7]
    );
    assert!(
        dump.tensors
            .contains("feature_extractor.encoder.layer1.0.conv2.1.weight")
    );
    assert!(
        dump.tensors
            .contains("feature_extractor.encoder.layer1.0.downsample.0.weight")
    );
    let mut features = 0;
    for (i, c) in channels.into_iter().enumerate() {
        for (j, (cin, cout)) in [(c, c / 2), (c / 2, c / 4), (c / 4, c / 8)]
            .into_iter()
            .enumerate()
        {
            let p = format!("slicing_module.slc_lst.{i}.layer.{j}.layers");
            assert_eq!(
                dump.get(&format!("{p}.0.1.weight")).shape,
                [cout, cin, 3, 3]
            );
            assert_eq!(dump.get(&format!("{p}.1.running_var")).shape, [cout]);
            assert_eq!(
                dump.get(&format!("{p}.2.weight")).shape,
                [cout],
                "per-channel PReLU"
            );
        }
        features += c / 8 * sliced(h >> (i + 2));
    }
    for l in 0..2 {
        let input = if l == 0 { features } else { 2 * hidden };
        for suffix in ["", "_reverse"] {
            assert_eq!(
                dump.get(&format!("bi_rnn.weight_ih_l{l}{suffix}")).shape,
                [4 * hidden, input]
            );
            assert_eq!(
                dump.get(&format!("bi_rnn.weight_hh_l{l}{suffix}")).shape,
                [4 * hidden, hidden]
            );
        }
    }
    let blocks = h.ilog2() as usize;
    assert_eq!(dump.get("decoder.0.layers.0.1.weight").shape[1], 2 * hidden);
    assert_eq!(
        dump.get(&format!("decoder.{}.layers.0.1.weight", blocks - 1))
            .shape[0],
        1
    );
    assert!(
        !dump
            .tensors
            .contains(&format!("decoder.{blocks}.layers.0.1.weight"))
    );
    assert_finite_with_spread(dump, "output");
}

fn check_deep3dlayout(dump: &Dump, features: usize) {
    let (hidden, level) = (dump.config_usize("hidden"), dump.config_usize("level"));
    // The published model's 224 state-dict keys, whatever the widths.
    assert_eq!(
        dump.tensors
            .keys()
            .filter(|k| !k.starts_with("input") && dump.order.iter().all(|o| o != k))
            .count(),
        224
    );
    for stage in 0..2 {
        let p = format!("p2m.stages.{stage}");
        let t = format!("{p}.projection.mhsa.encoder.transen.layers.0");
        assert_eq!(
            dump.get(&format!("{t}.self_attn.in_proj_weight")).shape,
            [3 * features, features]
        );
        assert_eq!(
            dump.get(&format!("{p}.bottleneck.weight")).shape,
            [hidden, features]
        );
        let first_in = if stage == 0 {
            hidden + 3
        } else {
            2 * hidden + 3
        };
        assert_eq!(
            dump.get(&format!("{p}.gconvs.0.w0.weight")).shape,
            [hidden, first_in]
        );
        assert_eq!(
            dump.get(&format!("{p}.gconvs.5.w1.weight")).shape,
            [hidden, hidden + 3]
        );
        assert_eq!(
            dump.get(&format!("{p}.vert_offset.weight")).shape,
            [3, hidden + 3]
        );
    }
    for i in 0..4 {
        assert!(dump.tensors.contains(&format!(
            "slicing_module.slc_lst.{i}.layer.2.layers.0.1.bias"
        )));
    }
    // Icosphere level L has 10 * 4^L + 2 vertices; the second stage subdivides once.
    let n1 = 10 * 4usize.pow(level as u32 + 1) + 2;
    assert_eq!(dump.get("output").shape, [n1, 3]);
    assert_eq!(
        dump.get("p2m.stages.0").shape,
        [10 * 4usize.pow(level as u32) + 2, 3]
    );
    assert_finite_with_spread(dump, "output");
}

fn check_dpc(dump: &Dump) {
    let (h, w, base) = (
        dump.config_usize("height"),
        dump.config_usize("width"),
        dump.config_usize("base"),
    );
    assert_eq!(dump.get("input.rgb").shape, [1, 3, h, w]);
    assert_eq!(dump.get("input.sparse").shape, [1, 1, h, w]);
    assert_eq!(dump.get("output").shape, [1, 1, h, w]);
    assert_eq!(
        dump.get("encoder.stem.feature.weight").shape,
        [base, 4, 7, 7]
    );
    assert_eq!(dump.get("encoder.stem.gate_dw.weight").shape, [4, 1, 7, 7]);
    assert_eq!(
        dump.get("encoder.stem.gate_pw.weight").shape,
        [base, 4, 1, 1]
    );
    assert!(
        !dump.tensors.contains("encoder.layer1.shortcut.weight"),
        "identity shortcut"
    );
    assert_eq!(
        dump.get("encoder.layer2.shortcut.weight").shape,
        [2 * base, base, 1, 1]
    );
    let tokens: usize = [1usize, 2, 4, 8]
        .iter()
        .map(|m| base * m / 4 * (h / (4 * m) / 8).max(1))
        .sum();
    assert_eq!(
        dump.get("attention.self_attn.in_proj_weight").shape,
        [3 * tokens, tokens]
    );
    let blocks = h.ilog2() as usize;
    assert_eq!(dump.get("decoder.0.weight").shape[1], tokens);
    assert!(
        dump.tensors
            .contains(&format!("decoder.{}.weight", blocks - 1))
    );
    assert_eq!(dump.get("head.weight").shape, [1, 8, 3, 3]);
    // Sparse input: zeros where there is no sample, positive metres elsewhere.
    let sparse = &dump.get("input.sparse").data;
    assert!(sparse.iter().all(|&v| v >= 0.0) && sparse.iter().any(|&v| v > 0.0));
    assert_finite_with_spread(dump, "output");
}

#[test]
fn slicenet_tiny_dump() {
    check_slicenet(&Dump::load_from("dumps/slicenet_tiny"), [32, 64, 128, 256]);
}

#[test]
fn deep3dlayout_tiny_dump() {
    check_deep3dlayout(
        &Dump::load_from("dumps/deep3dlayout_tiny"),
        8 + 16 + 32 + 64,
    );
}

#[test]
fn dpc_tiny_dump() {
    check_dpc(&Dump::load_from("dumps/dpc_tiny"));
}

#[test]
#[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
fn slicenet_full_size_dumps() {
    for (size, params) in [("256x512", 75_317_100), ("512x1024", 79_511_672)] {
        let dump = Dump::load_from(&format!("full/slicenet_resnet50_{size}"));
        check_slicenet(&dump, [256, 512, 1024, 2048]);
        assert_eq!(
            parameter_count(&dump),
            params,
            "SliceNet resnet50 {size} (slicenet.md: 75.3 M / 79.5 M)"
        );
    }
}

#[test]
#[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
fn deep3dlayout_full_size_dump() {
    let dump = Dump::load_from("full/deep3dlayout_512x1024");
    check_deep3dlayout(&dump, 960);
    assert_eq!(parameter_count(&dump), 29_863_528, "deep3dlayout.md");
}

#[test]
#[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
fn dpc_full_size_dumps() {
    for (size, params) in [("256x512", 12_329_305), ("512x1024", 22_295_897)] {
        let dump = Dump::load_from(&format!("full/dpc_{size}"));
        check_dpc(&dump);
        assert_eq!(
            parameter_count(&dump),
            params,
            "DPC {size} (dpc.md: 12.33 M / 22.30 M)"
        );
    }
}

/// Whole networks, layer by layer. Errors grow with depth (float sums in another order
/// at every layer, batch norm folded, the LSTM's recurrence). Measured worst layer
/// errors (max|a-b| / max|ref|, `PANO_REPORT_ERRORS=1`): SliceNet tiny 3.0e-3, ResNet-50
/// at 256x512 / 512x1024 6.1e-4 / 5.9e-4; Deep3DLayout tiny 2.6e-5, 512x1024 9.3e-5;
/// DPC tiny 2.7e-6, 256x512 5.2e-6, 512x1024 1.2e-5 — each within the bound below.
mod layer_by_layer {
    use crate::compare::{Dump, Tolerance, check, report};

    /// Every network: the same per-layer bound as single convolutions plus the noise
    /// term, which dominates in deep layers (SliceNet: 2.5e-3 relative at its LSTM).
    const NETWORK: Tolerance = Tolerance {
        atol: 1e-6,
        rtol: 1e-5,
    };

    /// Deep3DLayout tiny (ResNet-18 topology, level-2 icosphere).
    #[test]
    fn deep3dlayout_tiny() {
        let dump = Dump::load_from("dumps/deep3dlayout_tiny");
        let level = dump.config_usize("level");
        let worst = check(&dump, NETWORK, |g, ids| {
            pano_gpu::models::deep3dlayout::build(g, &dump.tensors, ids[0], level).unwrap();
        });
        report("deep3dlayout_tiny", worst);
    }

    /// The full-size networks, from `generate.py --full`.
    #[test]
    #[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
    fn slicenet_resnet50_full_sizes() {
        for size in ["256x512", "512x1024"] {
            let dump = Dump::load_from(&format!("full/slicenet_resnet50_{size}"));
            let worst = check(&dump, NETWORK, |g, ids| {
                pano_gpu::models::slicenet::build(g, &dump.tensors, ids[0]).unwrap();
            });
            report(&dump.name, worst);
        }
    }

    #[test]
    #[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
    fn deep3dlayout_full_size() {
        let dump = Dump::load_from("full/deep3dlayout_512x1024");
        let worst = check(&dump, NETWORK, |g, ids| {
            pano_gpu::models::deep3dlayout::build(
                g,
                &dump.tensors,
                ids[0],
                pano_gpu::models::deep3dlayout::LEVEL,
            )
            .unwrap();
        });
        report(&dump.name, worst);
    }

    /// DPC tiny (8 base channels, 256x512).
    #[test]
    fn dpc_tiny() {
        let dump = Dump::load_from("dumps/dpc_tiny");
        let worst = check(&dump, NETWORK, |g, ids| {
            pano_gpu::models::dpc::build(g, &dump.tensors, ids[0], ids[1]).unwrap();
        });
        report("dpc_tiny", worst);
    }

    #[test]
    #[ignore = "needs the full-size dumps: python tests/reference/generate.py --full"]
    fn dpc_full_sizes() {
        for size in ["256x512", "512x1024"] {
            let dump = Dump::load_from(&format!("full/dpc_{size}"));
            let worst = check(&dump, NETWORK, |g, ids| {
                pano_gpu::models::dpc::build(g, &dump.tensors, ids[0], ids[1]).unwrap();
            });
            report(&dump.name, worst);
        }
    }

    #[test]
    fn slicenet_tiny() {
        let dump = Dump::load_from("dumps/slicenet_tiny");
        let worst = check(&dump, NETWORK, |g, ids| {
            pano_gpu::models::slicenet::build(g, &dump.tensors, ids[0]).unwrap();
        });
        report("slicenet_tiny", worst);
    }
}

/// DPC's depth must vary down the columns: the decoder starts from a map one row high,
/// and only its zero padding along H (dpc.md, "Spherical padding") tells the rows apart.
/// Under the earlier definition (reflection along H) every row was equal and both
/// figures below were exactly 0.
mod vertical {
    use pano_gpu::HostTensor;
    use pano_gpu::models::dpc::{self, Dpc};
    use rand::{Rng, SeedableRng, rngs::StdRng};

    use crate::compare::Dump;
    use crate::device::gpu;

    /// (smallest range max - min down a column, mean within-column variance over the
    /// map's variance) of a depth map `[H, W]`.
    fn column_spread(depth: &[f32], [h, w]: [usize; 2]) -> (f64, f64) {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let variance = |v: &[f64]| {
            let m = mean(v);
            v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
        };
        let all: Vec<f64> = depth.iter().map(|&v| f64::from(v)).collect();
        let (mut min_range, mut within) = (f64::INFINITY, 0.0);
        for x in 0..w {
            let column: Vec<f64> = (0..h).map(|y| all[y * w + x]).collect();
            let (lo, hi) = column
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                });
            min_range = min_range.min(hi - lo);
            within += variance(&column) / w as f64;
        }
        (min_range, within / variance(&all))
    }

    fn assert_varies(what: &str, depth: &[f32], size: [usize; 2], min_range: f64, share: f64) {
        assert!(
            depth.iter().all(|v| v.is_finite()),
            "{what}: non-finite depth"
        );
        let (range, within) = column_spread(depth, size);
        eprintln!("{what}: smallest column range {range:.3}, within-column variance {within:.3}");
        assert!(
            range > min_range && within > share,
            "{what}: the depth hardly varies down the columns (smallest column range {range:.3e}, \
             within-column share of the variance {within:.3e}): is the decoder padded by \
             reflection along H?"
        );
    }

    /// Measured (smallest column range, within-column share of the variance): the tiny
    /// dump's PyTorch output 1.869 m / 0.768, the engine's the same; seeded random
    /// weights at 256x512 (seed 7, random RGB, 2% samples) 0.765 / 0.909. A
    /// column-constant map gives 0 / 0; the bounds leave a wide margin below the
    /// measured figures.
    #[test]
    fn dpc_depth_varies_down_the_columns() {
        let dump = Dump::load_from("dumps/dpc_tiny");
        let size = [dump.config_usize("height"), dump.config_usize("width")];
        assert_varies(
            "dpc_tiny (PyTorch)",
            &dump.get("output").data,
            size,
            1.0,
            0.3,
        );
        let weights = pano_gpu::Weights::from_tensors("dpc_tiny", dump.state_dict());
        let net = Dpc::build_for(gpu(), &weights, size).unwrap();
        let depth = net
            .predict(dump.get("input.rgb"), dump.get("input.sparse"))
            .unwrap();
        assert_varies("dpc_tiny (pano-gpu)", &depth.data, size, 1.0, 0.3);

        let size = [256, 512];
        let mut rng = StdRng::seed_from_u64(7);
        let rgb: Vec<f32> = (0..3 * size[0] * size[1]).map(|_| rng.random()).collect();
        let sparse: Vec<f32> = (0..size[0] * size[1])
            .map(|_| {
                if rng.random::<f32>() < 0.02 {
                    rng.random_range(1.0..5.0)
                } else {
                    0.0
                }
            })
            .collect();
        let net = Dpc::build_for(gpu(), &dpc::random_weights(size, 7), size).unwrap();
        let depth = net
            .predict(
                &HostTensor::new(&[1, 3, size[0], size[1]], rgb),
                &HostTensor::new(&[1, 1, size[0], size[1]], sparse),
            )
            .unwrap();
        assert_varies("random DPC 256x512", &depth.data, size, 0.1, 0.3);
    }
}
