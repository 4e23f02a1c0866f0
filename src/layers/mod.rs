//! Building blocks made of kernels, each built under its PyTorch module path: the
//! block's weights are read from `{prefix}.*` and its output node is labelled
//! `{prefix}`. Nodes that are not PyTorch modules get `{prefix}:{step}` labels.

pub mod attention;

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::weights::Weights;

/// `nn.Linear` at module path `path`: weight `{path}.weight` `(out, in)`, bias
/// `{path}.bias` (optional in the file as in PyTorch).
pub fn linear(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    x: TensorId,
    activation: Activation,
) -> Result<TensorId> {
    let weight = w.get(&format!("{path}.weight"))?;
    let bias_key = format!("{path}.bias");
    let bias = if w.contains(&bias_key) {
        Some(w.get(&bias_key)?.data.as_slice())
    } else {
        None
    };
    g.linear(path, x, &weight.data, bias, activation)
}
