//! Weights by PyTorch module path, read from safetensors files. The key of a tensor is
//! its state-dict name (`feature_extractor.encoder.conv1.1.weight`), so a model looks
//! its layers up by the same module paths it labels its graph nodes with.

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use crate::tensor::HostTensor;

/// All tensors of one safetensors file, as f32 (f16 and bf16 are widened).
pub struct Weights {
    source: String,
    tensors: HashMap<String, HostTensor>,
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
                other => {
                    return Err(bad(format!(
                        "tensor {name} has dtype {other:?}; expected F32, F16 or BF16"
                    )));
                }
            };
            tensors.insert(name, HostTensor::new(view.shape(), data));
        }
        Ok(Self {
            source: source.to_string(),
            tensors,
            metadata: header.metadata().clone().unwrap_or_default(),
        })
    }

    /// Weights made in memory (benchmarks, tests); `source` names them in errors.
    pub fn from_tensors(source: &str, tensors: HashMap<String, HostTensor>) -> Self {
        Self {
            source: source.to_string(),
            tensors,
            metadata: HashMap::new(),
        }
    }

    /// The tensor stored under `key`, or an error naming the key and the file.
    pub fn get(&self, key: &str) -> Result<&HostTensor> {
        self.tensors.get(key).ok_or_else(|| Error::Weights {
            source_name: self.source.clone(),
            message: format!("no tensor {key}"),
        })
    }

    /// [`Weights::get`], checked to have `shape`.
    pub fn get_shaped(&self, key: &str, shape: &[usize]) -> Result<&HostTensor> {
        let t = self.get(key)?;
        if t.shape != shape {
            return Err(Error::Weights {
                source_name: self.source.clone(),
                message: format!("{key} has shape {:?}, expected {shape:?}", t.shape),
            });
        }
        Ok(t)
    }

    pub fn contains(&self, key: &str) -> bool {
        self.tensors.contains_key(key)
    }

    /// A string of the file's metadata (`__metadata__`).
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }
}
