//! Seeded random weights with the shapes and key names of each network, for benchmarks
//! at any size (the speed does not depend on the values; no file is needed).

use std::collections::HashMap;

use crate::tensor::HostTensor;
use crate::weights::Weights;

/// Seeded random tensors by name.
pub(crate) struct RandomWeights {
    tensors: HashMap<String, HostTensor>,
    seed: u64,
}

impl RandomWeights {
    pub fn new(seed: u64) -> Self {
        Self {
            tensors: HashMap::new(),
            seed,
        }
    }

    /// U(-1, 1) * sqrt(3 / fan_in): unit-variance outputs for unit-variance inputs.
    pub fn add(&mut self, key: String, shape: &[usize], fan_in: usize) {
        self.seed += 1;
        let scale = (3.0 / fan_in.max(1) as f32).sqrt();
        let values = crate::bench::seeded_values(self.seed, shape.iter().product());
        self.tensors.insert(
            key,
            HostTensor::new(shape, values.into_iter().map(|v| v * scale).collect()),
        );
    }

    /// `{path}.weight` of a `co` x `ci` x `k` x `k` conv.
    pub fn conv(&mut self, path: &str, co: usize, ci: usize, k: usize) {
        self.add(format!("{path}.weight"), &[co, ci, k, k], ci * k * k);
    }

    /// A conv with its bias.
    pub fn conv_bias(&mut self, path: &str, co: usize, ci: usize, k: usize) {
        self.conv(path, co, ci, k);
        self.add(format!("{path}.bias"), &[co], ci * k * k);
    }

    /// `{path}.weight` `[co, ci]` and `{path}.bias` of a linear layer.
    pub fn linear(&mut self, path: &str, co: usize, ci: usize) {
        self.add(format!("{path}.weight"), &[co, ci], ci);
        self.add(format!("{path}.bias"), &[co], ci);
    }

    /// Running variance 1: the folded scale stays near the affine weight.
    pub fn batch_norm(&mut self, path: &str, c: usize) {
        for k in ["weight", "bias", "running_mean"] {
            self.add(format!("{path}.{k}"), &[c], 3);
        }
        self.ones(&format!("{path}.running_var"), c);
    }

    /// A layer norm's weight and bias.
    pub fn layer_norm(&mut self, path: &str, c: usize) {
        self.ones(&format!("{path}.weight"), c);
        self.add(format!("{path}.bias"), &[c], 3);
    }

    fn ones(&mut self, key: &str, c: usize) {
        self.tensors
            .insert(key.to_string(), HostTensor::new(&[c], vec![1.0; c]));
    }

    /// A torchvision ResNet under `prefix` (`conv1.1` / `conv2.1`: the circularly padded
    /// convs): Bottleneck blocks when `bottleneck`, else BasicBlock; `blocks` per layer.
    pub fn resnet(&mut self, prefix: &str, blocks: [usize; 4], bottleneck: bool) {
        self.conv(&format!("{prefix}.conv1.1"), 64, 3, 7);
        self.batch_norm(&format!("{prefix}.bn1"), 64);
        let expansion = if bottleneck { 4 } else { 1 };
        let mut inplanes = 64;
        for (layer, n) in blocks.into_iter().enumerate() {
            let planes = 64 << layer;
            for b in 0..n {
                let p = format!("{prefix}.layer{}.{b}", layer + 1);
                if bottleneck {
                    self.conv(&format!("{p}.conv1"), planes, inplanes, 1);
                    self.conv(&format!("{p}.conv2.1"), planes, planes, 3);
                    self.conv(&format!("{p}.conv3"), 4 * planes, planes, 1);
                    self.batch_norm(&format!("{p}.bn3"), 4 * planes);
                } else {
                    self.conv(&format!("{p}.conv1.1"), planes, inplanes, 3);
                    self.conv(&format!("{p}.conv2.1"), planes, planes, 3);
                }
                self.batch_norm(&format!("{p}.bn1"), planes);
                self.batch_norm(&format!("{p}.bn2"), planes);
                if b == 0 && (layer > 0 || inplanes != planes * expansion) {
                    self.conv(
                        &format!("{p}.downsample.0"),
                        planes * expansion,
                        inplanes,
                        1,
                    );
                    self.batch_norm(&format!("{p}.downsample.1"), planes * expansion);
                }
                inplanes = planes * expansion;
            }
        }
    }

    /// A pre-norm `nn.TransformerEncoderLayer` of width `e`, feed-forward `ff`.
    pub fn transformer_layer(&mut self, prefix: &str, e: usize, ff: usize) {
        let a = format!("{prefix}.self_attn");
        self.add(format!("{a}.in_proj_weight"), &[3 * e, e], e);
        self.add(format!("{a}.in_proj_bias"), &[3 * e], e);
        self.linear(&format!("{a}.out_proj"), e, e);
        self.linear(&format!("{prefix}.linear1"), ff, e);
        self.linear(&format!("{prefix}.linear2"), e, ff);
        self.layer_norm(&format!("{prefix}.norm1"), e);
        self.layer_norm(&format!("{prefix}.norm2"), e);
    }

    pub fn into_weights(self, source: &str) -> Weights {
        Weights::from_tensors(source, self.tensors)
    }
}
