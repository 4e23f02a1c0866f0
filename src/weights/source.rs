//! Where a network's weights come from while its graph is built, scoped by PyTorch
//! module path (the pattern of candle's `VarBuilder`). The same build code loads a
//! file, whose tensors must have the shapes the layers ask for, or draws seeded random
//! tensors of those shapes (benchmarks and tests at any size, without a file).

use std::borrow::Cow;
use std::sync::Mutex;

use crate::error::Result;
use crate::tensor::{HostTensor, round_to_halves, seeded_values};
use crate::weights::Weights;

/// How a random source fills a tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// U(-1, 1) * sqrt(3 / fan_in): unit-variance outputs for unit-variance inputs.
    FanIn(usize),
    /// U(-1, 1).
    Unit,
    /// All ones (batch norm's running variance, layer norm's scale).
    Ones,
}

enum Backend<'w> {
    File(&'w Weights),
    /// The seed; each value rounded to the nearest half where `halves`.
    Random {
        seed: u64,
        halves: bool,
    },
}

/// The weights of one graph build: a file's, or seeded random ones.
pub struct WeightSource<'w> {
    backend: Backend<'w>,
    /// Every tensor handed out, by key, with its element count (random sources).
    drawn: Mutex<Vec<(String, usize)>>,
}

impl<'w> WeightSource<'w> {
    /// The tensors of `weights`; a tensor's shape must be the one its layer asks for.
    pub fn file(weights: &'w Weights) -> Self {
        Self {
            backend: Backend::File(weights),
            drawn: Mutex::default(),
        }
    }

    /// Seeded random tensors of the shapes the layers ask for; a key's values depend
    /// only on the seed and the key.
    pub fn random(seed: u64) -> Self {
        Self {
            backend: Backend::Random {
                seed,
                halves: false,
            },
            drawn: Mutex::default(),
        }
    }

    /// [`WeightSource::random`] with every value rounded to the nearest half (f16), as
    /// the shipped files and `convert --half` hold weights: kernels that read halves
    /// where every weight is one (the LSTM's recurrence) take that path.
    pub fn random_halves(seed: u64) -> Self {
        Self {
            backend: Backend::Random { seed, halves: true },
            drawn: Mutex::default(),
        }
    }

    /// The whole network's scope (the empty module path).
    pub fn root(&self) -> Vars<'_> {
        Vars {
            source: self,
            path: String::new(),
        }
    }

    /// The file, for a file source.
    pub fn weights(&self) -> Option<&'w Weights> {
        match self.backend {
            Backend::File(w) => Some(w),
            Backend::Random { .. } => None,
        }
    }

    /// Parameters handed out so far: elements of every tensor but batch norm's running
    /// statistics, which are buffers.
    pub fn parameters(&self) -> usize {
        self.drawn
            .lock()
            .expect("no panics while holding the lock")
            .iter()
            .filter(|(k, _)| !k.contains(".running_"))
            .map(|(_, n)| n)
            .sum()
    }

    /// A file's tensors that no layer has taken from this source, sorted.
    pub fn unused(&self) -> Vec<&'w str> {
        let Backend::File(w) = self.backend else {
            return Vec::new();
        };
        let drawn = self.drawn.lock().expect("no panics while holding the lock");
        let mut keys: Vec<&str> = w
            .keys()
            .filter(|k| !drawn.iter().any(|(d, _)| d == k))
            .collect();
        keys.sort_unstable();
        keys
    }

    fn get(&self, key: String, shape: &[usize], init: Init) -> Result<Cow<'w, HostTensor>> {
        let tensor = match self.backend {
            Backend::File(w) => Cow::Borrowed(w.get_shaped(&key, shape)?),
            Backend::Random { seed, halves } => {
                let mut t = draw(seed, &key, shape, init);
                if halves {
                    round_to_halves(&mut t.data);
                }
                Cow::Owned(t)
            }
        };
        let mut drawn = self.drawn.lock().expect("no panics while holding the lock");
        if !drawn.iter().any(|(k, _)| *k == key) {
            drawn.push((key, tensor.len()));
        }
        Ok(tensor)
    }
}

/// FNV-1a of the key, mixed with the seed: each key its own stream.
fn key_seed(seed: u64, key: &str) -> u64 {
    key.bytes().fold(0xcbf2_9ce4_8422_2325 ^ seed, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn draw(seed: u64, key: &str, shape: &[usize], init: Init) -> HostTensor {
    let n = shape.iter().product();
    let values = match init {
        Init::Ones => vec![1.0; n],
        Init::Unit => seeded_values(key_seed(seed, key), n),
        Init::FanIn(fan_in) => {
            let scale = (3.0 / fan_in.max(1) as f32).sqrt();
            let mut v = seeded_values(key_seed(seed, key), n);
            v.iter_mut().for_each(|x| *x *= scale);
            v
        }
    };
    HostTensor::new(shape, values)
}

/// A module path within a [`WeightSource`]: `pp` goes one module down, `get` reads a
/// tensor of the module (`{path}.{name}`).
#[derive(Clone)]
pub struct Vars<'a> {
    source: &'a WeightSource<'a>,
    path: String,
}

impl<'a> Vars<'a> {
    /// The submodule `name` (`layer1`, `0`, `conv2.1`).
    pub fn pp(&self, name: impl std::fmt::Display) -> Vars<'a> {
        Vars {
            source: self.source,
            path: self.key(&name.to_string()),
        }
    }

    /// The module path: the weights' prefix and the label of the module's node.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// A label for a step inside this module that is no module itself: `{path}:{step}`.
    pub fn step(&self, step: &str) -> String {
        format!("{}:{step}", self.path)
    }

    fn key(&self, name: &str) -> String {
        if self.path.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.path)
        }
    }

    /// The tensor `name` of this module, of `shape`; random sources draw it with
    /// fan-in init over all but the first axis (rank 2 and up) or U(-1, 1).
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<Cow<'a, HostTensor>> {
        let init = match shape {
            [_] => Init::Unit,
            [_, rest @ ..] => Init::FanIn(rest.iter().product()),
            [] => Init::Unit,
        };
        self.get_with(name, shape, init)
    }

    /// [`Vars::get`] with the random source's `init`.
    pub fn get_with(&self, name: &str, shape: &[usize], init: Init) -> Result<Cow<'a, HostTensor>> {
        self.source.get(self.key(name), shape, init)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    #[test]
    fn a_file_source_checks_shapes_and_a_random_one_is_seeded_per_key() {
        let w = Weights::from_tensors(
            "test",
            HashMap::from([("a.b.weight".to_string(), HostTensor::zeros(&[2, 3]))]),
        );
        let file = WeightSource::file(&w);
        let b = file.root().pp("a").pp("b");
        assert_eq!(b.path(), "a.b");
        assert_eq!(b.get("weight", &[2, 3]).unwrap().shape, [2, 3]);
        let err = b.get("weight", &[3, 2]).unwrap_err().to_string();
        assert!(err.contains("a.b.weight has shape [2, 3]"), "{err}");
        assert!(b.get("bias", &[2]).is_err());
        assert_eq!(file.parameters(), 6);

        let random = WeightSource::random(7);
        let x = random.root().pp("x");
        let first = x.get("weight", &[4, 5]).unwrap().into_owned();
        assert_eq!(first, x.get("weight", &[4, 5]).unwrap().into_owned());
        assert_ne!(first, x.get("other", &[4, 5]).unwrap().into_owned());
        assert_ne!(
            first,
            WeightSource::random(8)
                .root()
                .pp("x")
                .get("weight", &[4, 5])
                .unwrap()
                .into_owned()
        );
        let bound = (3.0f32 / 5.0).sqrt();
        assert!(first.data.iter().all(|v| v.abs() <= bound));
        let ones = x.get_with("running_var", &[4], Init::Ones).unwrap();
        assert!(ones.data.iter().all(|&v| v == 1.0));
        // Running statistics are buffers, not parameters; a key counts once.
        assert_eq!(random.parameters(), 40);
    }
}
