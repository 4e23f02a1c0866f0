//! `pano-gpu convert`: the checkpoints generate.py writes with torch.save (legacy and
//! zip format, wrapped and bare, with DataParallel's prefix) become safetensors whose
//! tensors are bit for bit the dump's weights, with the metadata the loaders read; and
//! checkpoints that fit no model are refused with the key named, nothing overwritten.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use pano_gpu::WeightSource;
use pano_gpu::checkpoint;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::models::Model;
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::dpc::Dpc;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::{HostTensor, Weights};
use sha2::Digest;

use crate::compare::Dump;
use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;

fn checkpoint_path(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/reference/dumps/checkpoints")
        .join(format!("{file}.pth"))
}

fn sha256_hex(path: &Path) -> String {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .unwrap()
        .read_to_end(&mut bytes)
        .unwrap();
    sha2::Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Converts the checkpoint `file` of the dump `case` with the CLI and checks the
/// result against the dump.
fn converts_bit_identically(file: &str, case: &str, model: Model, input_size: &str) -> Weights {
    let scratch = scratch_dir(&format!("convert-{case}"));
    let dir = scratch.path();
    let out = dir.join(format!("{case}.safetensors"));
    let source = checkpoint_path(file);
    let run = pano_gpu(&[
        "convert",
        source.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    succeeded(&run);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains(model.name()), "{stdout}");

    let bytes = std::fs::read(&out).unwrap();
    let written = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let dump = Dump::load_from(&format!("dumps/{case}"));
    let dump_bytes = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("tests/reference/dumps/{case}.safetensors")),
    )
    .unwrap();
    let dump_file = safetensors::SafeTensors::deserialize(&dump_bytes).unwrap();
    let mut converted: Vec<String> = written.names().into_iter().map(str::to_string).collect();
    converted.sort();
    assert_eq!(
        converted,
        dump.state_dict_keys(),
        "{case}: the converted keys"
    );
    for name in &converted {
        let (a, b) = (
            written.tensor(name).unwrap(),
            dump_file.tensor(name).unwrap(),
        );
        assert_eq!(a.dtype(), safetensors::Dtype::F32, "{name}");
        assert_eq!(a.shape(), b.shape(), "{name}");
        assert!(
            a.data() == b.data(),
            "{case}: {name} differs from the dump's bits"
        );
    }

    let w = Weights::load(&out).unwrap();
    assert_eq!(w.metadata("model"), Some(model.key()));
    assert_eq!(w.metadata("input_size"), Some(input_size));
    assert_eq!(w.metadata("source"), Some(format!("{file}.pth").as_str()));
    assert_eq!(
        w.metadata("source_sha256"),
        Some(sha256_hex(&source).as_str())
    );
    let other = Model::ALL.into_iter().find(|&m| m != model).unwrap();
    let err = match other {
        Model::SliceNet => SliceNet::config_of(&w).map(drop),
        Model::Dpc => Dpc::config_of(&w).map(drop),
        Model::Layout => Deep3DLayout::config_of(&w).map(drop),
    }
    .unwrap_err()
    .to_string();
    assert!(
        err.contains(&format!("weights of {}", model.name())),
        "{err}"
    );
    w
}

#[test]
fn legacy_format_wrapped_checkpoint_converts_bit_identically() {
    let w = converts_bit_identically(
        "deep3dlayout_tiny_legacy",
        "deep3dlayout_tiny",
        Model::Layout,
        "128x256",
    );
    assert_eq!(w.metadata("backbone"), Some("resnet18-topology-base8"));
    // The size and level come from the kwargs, which travel along.
    assert_eq!(w.metadata("icosphere_level"), Some("2"));
    let kwargs: serde_json::Value = serde_json::from_str(w.metadata("kwargs").unwrap()).unwrap();
    assert_eq!(kwargs["icosphere_level"], 2);
    let config = Deep3DLayout::config_of(&w).unwrap();
    assert_eq!((config.size, config.level), ([128, 256], 2));
}

#[test]
fn layout_kwargs_that_do_not_fit_are_refused() {
    let layout = dump_state_dict("deep3dlayout_tiny");
    let err = refusal(
        layout.clone(),
        Some(serde_json::json!({"input_size": [128]})),
    );
    assert!(
        err.contains("input_size [128] is not [height, width]"),
        "{err}"
    );
    let err = refusal(
        layout.clone(),
        Some(serde_json::json!({"icosphere_level": "two"})),
    );
    assert!(
        err.contains("icosphere_level \"two\" is not a number"),
        "{err}"
    );
    let err = refusal(layout, Some(serde_json::json!({"icosphere_level": 9})));
    assert!(err.contains("levels 0 to 4"), "{err}");
}

#[test]
fn zip_format_dataparallel_checkpoint_converts_bit_identically() {
    // Its name's length once defeated the zip crate (see generate.py's CHECKPOINTS).
    let w = converts_bit_identically("dpc_tiny_dataparallel", "dpc_tiny", Model::Dpc, "256x512");
    assert_eq!(Dpc::config_of(&w).unwrap().size, [256, 512]);
    assert_eq!(w.metadata("kwargs"), None);

    // --half stores every tensor rounded to f16; the loader widens it back.
    let scratch = scratch_dir("convert-half");
    let dir = scratch.path();
    let source = checkpoint_path("dpc_tiny_dataparallel");
    let convert_half = |name: &str| {
        let out = dir.join(name);
        succeeded(&pano_gpu(&[
            "convert",
            source.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--half",
        ]));
        out
    };
    let half = convert_half("half.safetensors");
    let bytes = std::fs::read(&half).unwrap();
    // Another process hashes another way: the metadata must not follow the hash order.
    let again = convert_half("again.safetensors");
    assert!(
        std::fs::read(&again).unwrap() == bytes,
        "two conversions of one checkpoint differ"
    );
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let widened = Weights::load(&half).unwrap();
    assert_eq!(widened.metadata("storage"), Some("f16 (rounded from f32)"));
    for name in file.names() {
        assert_eq!(file.tensor(name).unwrap().dtype(), safetensors::Dtype::F16);
        let expected: Vec<f32> = w
            .get(name)
            .unwrap()
            .data
            .iter()
            .map(|&v| half::f16::from_f32(v).to_f32())
            .collect();
        assert_eq!(widened.get(name).unwrap().data, expected, "{name}");
    }
}

/// The dump's state dict as the converter would hold it.
fn dump_state_dict(case: &str) -> HashMap<String, HostTensor> {
    Dump::load_from(&format!("dumps/{case}")).state_dict()
}

fn refusal(tensors: HashMap<String, HostTensor>, kwargs: Option<serde_json::Value>) -> String {
    let w = Weights::from_tensors("test", tensors);
    checkpoint::identify(&w, kwargs.as_ref())
        .expect_err("must be refused")
        .to_string()
}

#[test]
fn identify_names_what_does_not_fit() {
    let dpc = dump_state_dict("dpc_tiny");
    let id = checkpoint::identify(&Weights::from_tensors("test", dpc.clone()), None).unwrap();
    assert_eq!((id.model, id.input_size), (Model::Dpc, [256, 512]));

    let mut extra = dpc.clone();
    extra.insert(
        "optimizer.momentum".into(),
        HostTensor::new(&[2], vec![0.0; 2]),
    );
    let err = refusal(extra, None);
    assert!(
        err.contains("optimizer.momentum [2] is part of no DPC layer"),
        "{err}"
    );

    let mut missing = dpc.clone();
    missing.remove("attention.norm1.bias");
    let err = refusal(missing, None);
    assert!(err.contains("attention.norm1.bias"), "{err}");

    let mut reshaped = dpc.clone();
    let t = reshaped.remove("decoder.3.weight").unwrap();
    let mut shape = t.shape.clone();
    shape[0] += 1;
    let n = shape.iter().product();
    reshaped.insert(
        "decoder.3.weight".into(),
        HostTensor::new(&shape, vec![0.0; n]),
    );
    let err = refusal(reshaped, None);
    assert!(err.contains("decoder.3"), "{err}");

    let ops = Dump::load("conv_zeros");
    let tensors = ops
        .tensors
        .keys()
        .map(|k| (k.to_string(), ops.get(k).clone()))
        .collect();
    let err = refusal(tensors, None);
    assert!(err.contains("fits no supported model"), "{err}");

    // SliceNet's kwargs must agree with the weights: the tiny one is 64x128.
    let slicenet = dump_state_dict("slicenet_tiny");
    let id = checkpoint::identify(&Weights::from_tensors("test", slicenet.clone()), None).unwrap();
    assert_eq!(id.input_size, [64, 128]);
    assert_eq!(id.backbone.as_deref(), Some("resnet50-topology-base8"));
    let err = refusal(
        slicenet.clone(),
        Some(serde_json::json!({"full_size": false})),
    );
    assert!(err.contains("full_size=false (256x512)"), "{err}");
    let err = refusal(slicenet, Some(serde_json::json!({"backbone": "resnet50"})));
    assert!(err.contains("backbone resnet50"), "{err}");
}

#[test]
fn convert_refuses_bad_files_and_keeps_existing_outputs() {
    let scratch = scratch_dir("convert-refusals");
    let dir = scratch.path();
    let out = dir.join("out.safetensors");
    std::fs::write(&out, b"keep me").unwrap();
    let source = checkpoint_path("dpc_tiny_dataparallel");
    let run = pano_gpu(&[
        "convert",
        source.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("--overwrite"));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");

    let not_a_checkpoint = dir.join("image.pth");
    std::fs::write(&not_a_checkpoint, b"\x89PNG\r\n\x1a\n not a checkpoint").unwrap();
    let fresh = dir.join("fresh.safetensors");
    for (input, expected) in [
        (
            not_a_checkpoint.clone(),
            "not a readable PyTorch checkpoint",
        ),
        (dir.join("missing.pth"), "missing.pth"),
    ] {
        let run = pano_gpu(&[
            "convert",
            input.to_str().unwrap(),
            "-o",
            fresh.to_str().unwrap(),
        ]);
        assert!(!run.status.success());
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains(expected), "{stderr}");
        let written: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .filter(|n| n.to_string_lossy().contains("fresh"))
            .collect();
        assert!(written.is_empty(), "nothing left behind: {written:?}");
    }

    let run = pano_gpu(&[
        "convert",
        source.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--overwrite",
    ]);
    succeeded(&run);
    assert!(Weights::load(&out).is_ok());
}

/// What `safetensors.torch.save_file(model.state_dict())` writes: BatchNorm's
/// `num_batches_tracked` as I64 beside the float weights, and here one weight in f64.
/// The integer buffers are set aside (named if a layer asked for one); the network
/// predicts exactly what it does from the dump's own tensors.
#[test]
fn plain_state_dicts_with_integer_buffers_load() {
    use safetensors::{Dtype, tensor::TensorView};

    let state = dump_state_dict("slicenet_tiny");
    let mut bytes: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut keys: Vec<&String> = state.keys().collect();
    keys.sort();
    let wide = keys[0].clone();
    for k in keys {
        let t = &state[k];
        if *k == wide {
            let data: Vec<f64> = t.data.iter().map(|&v| f64::from(v)).collect();
            bytes.push((
                k.clone(),
                Dtype::F64,
                t.shape.clone(),
                bytemuck::cast_slice(&data).to_vec(),
            ));
        } else {
            bytes.push((
                k.clone(),
                Dtype::F32,
                t.shape.clone(),
                bytemuck::cast_slice(&t.data).to_vec(),
            ));
        }
        if let Some(bn) = k.strip_suffix(".running_mean") {
            let n: i64 = 1234;
            bytes.push((
                format!("{bn}.num_batches_tracked"),
                Dtype::I64,
                vec![],
                n.to_le_bytes().to_vec(),
            ));
        }
    }
    let tracked = bytes.iter().filter(|b| b.1 == Dtype::I64).count();
    assert!(tracked > 10, "the tiny SliceNet has batch norms");
    let views = bytes.iter().map(|(k, dtype, shape, data)| {
        (
            k.clone(),
            TensorView::new(*dtype, shape.clone(), data).unwrap(),
        )
    });
    let file = safetensors::serialize(views, None).unwrap();
    let scratch = scratch_dir("plain-state-dict");
    let dir = scratch.path();
    let path = dir.join("slicenet_plain.safetensors");
    std::fs::write(&path, &file).unwrap();

    let plain = Weights::load(&path).unwrap();
    let key = "feature_extractor.encoder.bn1.num_batches_tracked";
    let err = plain
        .get(key)
        .expect_err("an integer buffer is no weight")
        .to_string();
    assert!(err.contains(key) && err.contains("I64"), "{err}");
    let dump = Dump::load_from("dumps/slicenet_tiny");
    let rgb = dump.get("input.rgb");
    let from_file = SliceNet::load(crate::device::gpu(), &path)
        .unwrap()
        .predict(rgb)
        .unwrap();
    let compile = |w: &Weights| {
        let config = SliceNet::config_of(w).unwrap();
        SliceNet::new(
            crate::device::gpu(),
            &WeightSource::file(w),
            &config,
            Tilt::default(),
        )
    };
    // A float tensor no layer takes is refused, named: the weights are for another network.
    let mut extra = state.clone();
    extra.insert(
        "decoder.extra.weight".into(),
        HostTensor::new(&[2, 2], vec![0.0; 4]),
    );
    let err = compile(&Weights::from_tensors("extra", extra))
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("decoder.extra.weight [2, 2] is part of no SliceNet layer"),
        "{err}"
    );
    let reference = Weights::from_tensors("dump", state);
    let from_dump = compile(&reference).unwrap().predict(rgb).unwrap();
    assert_eq!(from_file.data, from_dump.data);
}
