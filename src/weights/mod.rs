//! Weights by PyTorch module path, read from safetensors files. The key of a tensor is
//! its state-dict name (`feature_extractor.encoder.conv1.1.weight`), so a model looks
//! its layers up by the same module paths it labels its graph nodes with.
//!
//! [`WeightSource`] hands them to the layers that build a graph, scoped by module path.

mod source;

pub use source::{Init, Vars, WeightSource};

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use crate::tensor::HostTensor;

/// The floating-point tensors of one safetensors file, as f32 (f16 and bf16 widened,
/// f64 rounded); integer and boolean ones are set aside.
pub struct Weights {
    source: String,
    tensors: HashMap<String, HostTensor>,
    /// Integer and boolean tensors of the file, by name, which no layer takes.
    ignored: HashMap<String, Dtype>,
    metadata: HashMap<String, String>,
}

impl Weights {
    /// Reads a safetensors file. A missing, unreadable or corrupt file is an error
    /// naming it.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// Parses safetensors bytes; `source` names them in errors.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Self> {
        let bad = |message: String| Error::Weights {
            source_name: source.to_string(),
            message,
        };
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("not a safetensors file: {e}")))?;
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("bad header: {e}")))?;
        let mut tensors = HashMap::new();
        let mut ignored = HashMap::new();
        for (name, view) in st.tensors() {
            let raw = view.data();
            let data: Vec<f32> = match view.dtype() {
                Dtype::F32 => bytemuck::pod_collect_to_vec(raw),
                Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, u16>(raw)
                    .into_iter()
                    .map(|b| half::f16::from_bits(b).to_f32())
                    .collect(),
                Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, u16>(raw)
                    .into_iter()
                    .map(|b| half::bf16::from_bits(b).to_f32())
                    .collect(),
                Dtype::F64 => bytemuck::pod_collect_to_vec::<u8, f64>(raw)
                    .into_iter()
                    .map(|v| v as f32)
                    .collect(),
                // Integer and boolean buffers (BatchNorm's num_batches_tracked in a
                // plain state dict) are no layer's weights: set aside, and named if a
                // layer asks for one.
                Dtype::BOOL
                | Dtype::U8
                | Dtype::I8
                | Dtype::U16
                | Dtype::I16
                | Dtype::U32
                | Dtype::I32
                | Dtype::U64
                | Dtype::I64 => {
                    log::debug!(
                        "{source}: {name} ({:?}) ignored: not floating point",
                        view.dtype()
                    );
                    ignored.insert(name, view.dtype());
                    continue;
                }
                other => {
                    return Err(bad(format!(
                        "tensor {name} has dtype {other:?}; expected F32, F16, BF16 or F64"
                    )));
                }
            };
            tensors.insert(name, HostTensor::new(view.shape(), data));
        }
        Ok(Self {
            source: source.to_string(),
            tensors,
            ignored,
            metadata: header.metadata().clone().unwrap_or_default(),
        })
    }

    /// Weights made in memory (benchmarks, tests); `source` names them in errors.
    pub fn from_tensors(source: &str, tensors: HashMap<String, HostTensor>) -> Self {
        Self::with_metadata(source, tensors, HashMap::new())
    }

    /// [`Weights::from_tensors`] with `__metadata__` entries.
    pub fn with_metadata(
        source: &str,
        tensors: HashMap<String, HostTensor>,
        metadata: HashMap<String, String>,
    ) -> Self {
        Self {
            source: source.to_string(),
            tensors,
            ignored: HashMap::new(),
            metadata,
        }
    }

    /// The tensor stored under `key`, or an error naming the key and the file.
    pub fn get(&self, key: &str) -> Result<&HostTensor> {
        let t = self
            .tensors
            .get(key)
            .ok_or_else(|| match self.ignored.get(key) {
                Some(dtype) => self.error(format!(
                    "{key} holds {dtype:?} values; network weights are floating point"
                )),
                None => self.error(format!("no tensor {key}")),
            })?;
        Ok(t)
    }

    /// An error about these weights (names the file).
    pub fn error(&self, message: impl Into<String>) -> Error {
        Error::Weights {
            source_name: self.source.clone(),
            message: message.into(),
        }
    }

    /// [`Weights::get`], checked to have `shape`.
    pub fn get_shaped(&self, key: &str, shape: &[usize]) -> Result<&HostTensor> {
        let t = self.get(key)?;
        if t.shape != shape {
            return Err(self.error(format!("{key} has shape {:?}, expected {shape:?}", t.shape)));
        }
        Ok(t)
    }

    /// The shape of tensor `key` (configurations are read from shapes before a graph
    /// is built).
    pub fn shape_of(&self, key: &str) -> Result<&[usize]> {
        match self.tensors.get(key) {
            Some(t) => Ok(&t.shape),
            None => Err(self.error(format!("no tensor {key}"))),
        }
    }

    /// Whether a floating-point tensor is stored under `key` (set-aside integer and
    /// boolean tensors do not count).
    pub fn contains(&self, key: &str) -> bool {
        self.tensors.contains_key(key)
    }

    /// A string of the file's metadata (`__metadata__`).
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// The names of the floating-point tensors, in no particular order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }
}
