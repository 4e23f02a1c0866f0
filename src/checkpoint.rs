//! PyTorch checkpoints (`.pth`, `.pt`) to safetensors, without Python
//! (`pano-gpu convert`). pytorch-reader parses the containers: the zip archive of
//! PyTorch >= 1.6 and the legacy pickle stream of PyTorch <= 1.5. Here the state dict
//! is taken out of the authors' `{'kwargs', 'state_dict'}` wrapper and DataParallel's
//! `module.` prefix, the model is told from its keys, and every tensor is checked
//! against that model's layers by building its graph (a missing key, a wrong shape or a
//! tensor that no layer uses is refused, named); the tensors are written as f32 with
//! metadata that the loaders read.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::Path;

use pytorch_reader::{DType, PickleValue, PytorchError, PytorchReader};
use safetensors::Dtype;
use safetensors::tensor::TensorView;
use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::geometry::gravity::Tilt;
use crate::models::deep3dlayout::Deep3DLayout;
use crate::models::dpc::Dpc;
use crate::models::slicenet::{self, SliceNet};
use crate::models::{self, Model, Network};
use crate::tensor::HostTensor;
use crate::weights::{WeightSource, Weights};

/// The state dict of a checkpoint, unwrapped, as f32.
pub struct Checkpoint {
    /// The file's name (no directories), as the metadata records it.
    pub source: String,
    /// SHA-256 of the file, lower-case hex.
    pub sha256: String,
    /// The state dict's tensors by key (DataParallel's `module.` prefix removed), as
    /// f32 (f16 and bf16 widened, f64 rounded).
    pub tensors: HashMap<String, HostTensor>,
    /// The authors' `kwargs` (e.g. SliceNet's `{'backbone': 'resnet50', 'full_size': True}`).
    pub kwargs: Option<serde_json::Value>,
    /// Entries left out: batch norm's `num_batches_tracked` counters, and tensors outside
    /// a wrapped state dict (an optimizer's state).
    pub dropped: Vec<String>,
}

/// What a checkpoint holds, as [`identify`] finds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Identity {
    /// The network the keys belong to.
    pub model: Model,
    /// The encoder's torchvision name, for the models built on one.
    pub backbone: Option<String>,
    /// (H, W): fixed by the weights for SliceNet and DPC; for Deep3DLayout the kwargs'
    /// `input_size`, else the published one.
    pub input_size: [usize; 2],
    /// Deep3DLayout's icosphere level (the weights fix none): the kwargs'
    /// `icosphere_level`, else the published one.
    pub icosphere_level: Option<usize>,
}

impl Identity {
    /// `SliceNet, resnet50 backbone, 512x1024`.
    pub fn describe(&self) -> String {
        let mut s = self.model.name().to_string();
        if let Some(b) = &self.backbone {
            s += &format!(", {b} backbone");
        }
        let [h, w] = self.input_size;
        s += &format!(", {h}x{w}");
        if let Some(l) = self.icosphere_level {
            s += &format!(", icosphere level {l}");
        }
        s
    }
}

fn reader_error(path: &Path, e: PytorchError) -> Error {
    match e {
        PytorchError::Io(source) => Error::Io {
            path: path.display().to_string(),
            source,
        },
        other => Error::Weights {
            source_name: path.display().to_string(),
            message: format!("not a readable PyTorch checkpoint: {other}"),
        },
    }
}

fn sha256_of(path: &Path) -> Result<String> {
    let io = |source| Error::Io {
        path: path.display().to_string(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

fn to_json(v: PickleValue) -> serde_json::Value {
    use serde_json::Value;
    match v {
        PickleValue::None => Value::Null,
        PickleValue::Bool(b) => Value::Bool(b),
        PickleValue::Int(i) => Value::from(i),
        PickleValue::Float(f) => Value::from(f),
        PickleValue::String(s) => Value::String(s),
        PickleValue::List(l) => Value::Array(l.into_iter().map(to_json).collect()),
        PickleValue::Dict(d) => {
            Value::Object(d.into_iter().map(|(k, v)| (k, to_json(v))).collect())
        }
        PickleValue::Bytes(b) => Value::String(format!("<{} bytes>", b.len())),
        PickleValue::Unsupported(t) => Value::String(format!("<{t}>")),
    }
}

/// Removes `prefix` from every key if every key has it.
fn strip_common_prefix(
    tensors: HashMap<String, HostTensor>,
    prefix: &str,
) -> HashMap<String, HostTensor> {
    if !tensors.keys().all(|k| k.starts_with(prefix)) {
        return tensors;
    }
    tensors
        .into_iter()
        .map(|(k, t)| (k[prefix.len()..].to_string(), t))
        .collect()
}

/// Reads a checkpoint: its state dict (unwrapped from `{'kwargs', 'state_dict'}`, the
/// `module.` prefix removed) as f32, its kwargs, its SHA-256.
pub fn read(path: &Path) -> Result<Checkpoint> {
    let bad = |message: String| Error::Weights {
        source_name: path.display().to_string(),
        message,
    };
    let reader = PytorchReader::new(path).map_err(|e| reader_error(path, e))?;
    let wrapped = reader.keys().iter().any(|k| k.starts_with("state_dict."));
    let mut tensors = HashMap::new();
    let mut dropped = Vec::new();
    for (name, tensor) in reader.tensors() {
        let key = match name.strip_prefix("state_dict.") {
            Some(key) => key,
            None if wrapped => {
                dropped.push(name.clone());
                continue;
            }
            None => name,
        };
        if key.ends_with("num_batches_tracked") {
            dropped.push(name.clone());
            continue;
        }
        let raw = tensor
            .read()
            .map_err(|e| bad(format!("reading {name}: {e}")))?;
        let data: Vec<f32> = match tensor.dtype() {
            DType::F32 => bytemuck::pod_collect_to_vec(&raw),
            DType::F16 => bytemuck::pod_collect_to_vec::<u8, u16>(&raw)
                .into_iter()
                .map(|b| half::f16::from_bits(b).to_f32())
                .collect(),
            DType::BF16 => bytemuck::pod_collect_to_vec::<u8, u16>(&raw)
                .into_iter()
                .map(|b| half::bf16::from_bits(b).to_f32())
                .collect(),
            DType::F64 => bytemuck::pod_collect_to_vec::<u8, f64>(&raw)
                .into_iter()
                .map(|v| v as f32)
                .collect(),
            other => {
                return Err(bad(format!(
                    "{name} holds {other:?} values; network weights are floating point"
                )));
            }
        };
        tensors.insert(key.to_string(), HostTensor::new(tensor.shape(), data));
    }
    if tensors.is_empty() {
        return Err(bad("holds no floating-point tensors".into()));
    }
    let kwargs = if wrapped {
        match PytorchReader::read_pickle_data(path, Some("kwargs")) {
            Ok(v) => Some(to_json(v)),
            Err(PytorchError::KeyNotFound(_)) => None,
            Err(e) => return Err(reader_error(path, e)),
        }
    } else {
        None
    };
    dropped.sort_unstable();
    Ok(Checkpoint {
        source: path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
        sha256: sha256_of(path)?,
        tensors: strip_common_prefix(tensors, "module."),
        kwargs,
        dropped,
    })
}

/// One key each model has and the others do not.
const SIGNATURES: [(Model, &str); 3] = [
    (Model::SliceNet, "bi_rnn.weight_ih_l0"),
    (Model::Dpc, "attention.norm1.weight"),
    (Model::Layout, "p2m.stages.0.vert_offset.weight"),
];

/// Tells which model `w` holds and checks every tensor against it: the model's graph
/// is built from `w` (a missing key or a shape that does not fit fails, named), then a
/// tensor that no layer used is refused. `kwargs` (the authors' `backbone`,
/// `full_size`, Deep3DLayout's `input_size` and `icosphere_level`) must agree with
/// the weights.
pub fn identify(w: &Weights, kwargs: Option<&serde_json::Value>) -> Result<Identity> {
    let Some(model) = SIGNATURES
        .into_iter()
        .find(|(_, key)| w.contains(key))
        .map(|(m, _)| m)
    else {
        if w.contains("_conv_stem.weight") && w.contains("_fc.weight") {
            return Err(w.error(
                "is an EfficientNet-Lite ImageNet classifier: an encoder to fine-tune a network from \
                 (weights/train/train_depth.py --backbone efficientnet_lite0), not a network pano-gpu runs",
            ));
        }
        let mut keys: Vec<&str> = w.keys().collect();
        keys.sort_unstable();
        let expected: Vec<String> = SIGNATURES
            .iter()
            .map(|(m, k)| format!("{}'s {k}", m.name()))
            .collect();
        return Err(w.error(format!(
            "fits no supported model: its first key is {}, and it has none of {}",
            keys.first().unwrap_or(&"(none)"),
            expected.join(", ")
        )));
    };
    let kwarg = |name: &str| kwargs.and_then(|k| k.get(name));
    let identity = match model {
        Model::SliceNet => {
            let config = SliceNet::config_of(w)?;
            if let Some(full) = kwarg("full_size").and_then(|v| v.as_bool()) {
                let stated = slicenet::PUBLISHED_SIZES[usize::from(full)];
                if stated != config.size {
                    let [h, width] = config.size;
                    return Err(w.error(format!(
                        "kwargs say full_size={full} ({}x{}), but the decoder is for {h}x{width}",
                        stated[0], stated[1]
                    )));
                }
            }
            checked::<SliceNet>(w, &config)?;
            Identity {
                model,
                backbone: Some(config.encoder.name()),
                input_size: config.size,
                icosphere_level: None,
            }
        }
        Model::Dpc => {
            let config = Dpc::config_of(w)?;
            checked::<Dpc>(w, &config)?;
            Identity {
                model,
                backbone: None,
                input_size: config.size,
                icosphere_level: None,
            }
        }
        Model::Layout => {
            let mut config = Deep3DLayout::config_of(w)?;
            if let Some(size) = kwarg("input_size") {
                config.size = layout_input_size(w, size)?;
            }
            if let Some(level) = kwarg("icosphere_level") {
                config.level = level.as_u64().map(|l| l as usize).ok_or_else(|| {
                    w.error(format!("kwargs icosphere_level {level} is not a number"))
                })?;
            }
            checked::<Deep3DLayout>(w, &config)?;
            Identity {
                model,
                backbone: Some(config.encoder.name()),
                input_size: config.size,
                icosphere_level: Some(config.level),
            }
        }
    };
    if let (Some(stated), Some(found)) = (
        kwarg("backbone").and_then(|v| v.as_str()),
        &identity.backbone,
    ) && stated != found
    {
        return Err(w.error(format!(
            "kwargs say backbone {stated}, but the encoder's weights are a {found}"
        )));
    }
    Ok(identity)
}

/// Builds `N`'s graph from `w` in `config`: every tensor fits a layer, and every layer
/// finds its tensors.
fn checked<N: Network>(w: &Weights, config: &N::Config) -> Result<()> {
    models::graph::<N>(&WeightSource::file(w), config, Tilt::default()).map(drop)
}

/// Deep3DLayout's input size from the kwargs' `input_size` `[H, W]` (a network
/// trained at another size, e.g. `weights/train/train_layout.py`'s).
fn layout_input_size(w: &Weights, stated: &serde_json::Value) -> Result<[usize; 2]> {
    let size: Option<Vec<usize>> = stated.as_array().and_then(|a| {
        a.iter()
            .map(|d| d.as_u64().filter(|&d| d > 0).map(|d| d as usize))
            .collect()
    });
    match size.as_deref() {
        Some(&[h, width]) => Ok([h, width]),
        _ => Err(w.error(format!("kwargs input_size {stated} is not [height, width]"))),
    }
}

/// The metadata `pano-gpu convert` writes, read back by the loaders
/// ([`Network::config_of`]).
pub fn metadata(identity: &Identity, checkpoint: &Checkpoint) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("model".into(), identity.model.key().into());
    if let Some(b) = &identity.backbone {
        m.insert("backbone".into(), b.clone());
    }
    let [h, w] = identity.input_size;
    m.insert("input_size".into(), format!("{h}x{w}"));
    if let Some(l) = identity.icosphere_level {
        m.insert("icosphere_level".into(), l.to_string());
    }
    m.insert("source".into(), checkpoint.source.clone());
    m.insert("source_sha256".into(), checkpoint.sha256.clone());
    if let Some(k) = &checkpoint.kwargs {
        m.insert("kwargs".into(), k.to_string());
    }
    m.insert(
        "converted_by".into(),
        format!("pano-gpu {}", env!("CARGO_PKG_VERSION")),
    );
    m
}

/// The safetensors file of `views` with `meta` as its header's `__metadata__`, in key
/// order. (`safetensors::serialize` takes the metadata as a `HashMap` and writes it in
/// the process's hash order, so two conversions of one checkpoint would differ in
/// bytes and in SHA-256.) The tensors keep the crate's layout; only the header's first
/// entry is ours.
fn with_metadata<'a>(
    views: Vec<(&'a str, TensorView<'a>)>,
    meta: &BTreeMap<String, String>,
) -> std::result::Result<Vec<u8>, String> {
    let bare = safetensors::serialize(views, None).map_err(|e| e.to_string())?;
    let header_len = bare
        .get(..8)
        .map(|n| u64::from_le_bytes(n.try_into().unwrap()) as usize)
        .filter(|&n| bare.len() >= 8 + n)
        .ok_or("safetensors wrote no header")?;
    let header = std::str::from_utf8(&bare[8..8 + header_len]).map_err(|e| e.to_string())?;
    let entries = header
        .trim_end()
        .strip_prefix('{')
        .ok_or("safetensors wrote a header that is not a JSON object")?;
    let separator = if entries.starts_with('}') { "" } else { "," };
    let meta = serde_json::to_string(meta).map_err(|e| e.to_string())?;
    let mut header = format!("{{\"__metadata__\":{meta}{separator}{entries}").into_bytes();
    // The data starts 8-byte aligned, as the format asks.
    header.resize(header.len().next_multiple_of(8), b' ');
    let mut file = Vec::with_capacity(8 + header.len() + bare.len() - 8 - header_len);
    file.extend_from_slice(&(header.len() as u64).to_le_bytes());
    file.extend_from_slice(&header);
    file.extend_from_slice(&bare[8 + header_len..]);
    Ok(file)
}

/// The outcome of [`convert`].
pub struct Conversion {
    /// What the checkpoint was found to hold.
    pub identity: Identity,
    /// How many tensors were written.
    pub tensors: usize,
    /// How many values those tensors hold in all.
    pub parameters: usize,
    /// The entries left out ([`Checkpoint::dropped`]).
    pub dropped: Vec<String>,
}

/// How [`convert`] stores the tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// As read (f32): bit for bit the checkpoint's f32 tensors.
    F32,
    /// Rounded to f16 (half the size; the loaders widen it back to f32).
    F16,
}

/// Converts the checkpoint at `input` into a safetensors file at `output` (written
/// to a temporary name beside it, then renamed, so a failure leaves nothing half
/// written). The caller decides whether an existing `output` may be replaced.
pub fn convert(input: &Path, output: &Path, storage: Storage) -> Result<Conversion> {
    let mut checkpoint = read(input)?;
    let weights = Weights::from_tensors(
        &input.display().to_string(),
        std::mem::take(&mut checkpoint.tensors),
    );
    let identity = identify(&weights, checkpoint.kwargs.as_ref())?;
    let mut meta = metadata(&identity, &checkpoint);
    let mut names: Vec<&str> = weights.keys().collect();
    names.sort_unstable();
    let mut parameters = 0;
    let mut stored = Vec::new();
    for name in &names {
        let t = weights.get(name)?;
        parameters += t.data.len();
        stored.push(match storage {
            Storage::F32 => bytemuck::cast_slice(&t.data).to_vec(),
            Storage::F16 => {
                let half: Vec<u16> = t
                    .data
                    .iter()
                    .map(|&v| half::f16::from_f32(v).to_bits())
                    .collect();
                bytemuck::cast_slice(&half).to_vec()
            }
        });
    }
    let dtype = match storage {
        Storage::F32 => Dtype::F32,
        Storage::F16 => {
            meta.insert("storage".into(), "f16 (rounded from f32)".into());
            Dtype::F16
        }
    };
    let mut views = Vec::new();
    for (name, bytes) in names.iter().zip(&stored) {
        let view = TensorView::new(dtype, weights.get(name)?.shape.clone(), bytes)
            .map_err(|e| weights.error(format!("{name}: {e}")))?;
        views.push((*name, view));
    }
    let bytes = with_metadata(views, &meta)
        .map_err(|e| weights.error(format!("writing {}: {e}", output.display())))?;
    crate::io::write_file(output, &bytes)?;
    Ok(Conversion {
        identity,
        tensors: names.len(),
        parameters,
        dropped: checkpoint.dropped,
    })
}
