//! Building blocks made of kernels, each built under its PyTorch module path: the
//! block's weights are read from `{prefix}.*` and its output node is labelled
//! `{prefix}`. Nodes that are not PyTorch modules get `{prefix}:{step}` labels.

pub mod attention;

use crate::error::Result;
use crate::graph::{Graph, LstmLayer, TensorId};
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
    linear_as(g, w, path, path, x, activation)
}

/// [`linear`] labelled `label`: where a fused activation makes the node's output
/// differ from the module's.
pub fn linear_as(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    label: &str,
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
    g.linear(label, x, &weight.data, bias, activation)
}

/// A `layers`-deep bidirectional `nn.LSTM` (batch 1, sequence first) at module path
/// `path` over `x` `[T, in]`: layer k reads `{path}.weight_ih_l{k}[_reverse]` etc.
/// The last layer's output `[T, 2H]` is labelled `{path}`, earlier ones `{path}:l{k}`.
pub fn bidirectional_lstm(
    g: &mut Graph,
    w: &Weights,
    path: &str,
    x: TensorId,
    layers: usize,
) -> Result<TensorId> {
    let mut h = x;
    for k in 0..layers {
        let key = |name: &str, dir: usize| format!("{path}.{name}_l{k}{}", ["", "_reverse"][dir]);
        let get = |name: &str, dir: usize| w.get(&key(name, dir));
        let hidden = *get("weight_hh", 0)?.shape.last().unwrap_or(&0);
        let pair =
            |name: &str| -> Result<[&[f32]; 2]> { Ok([&get(name, 0)?.data, &get(name, 1)?.data]) };
        let layer = LstmLayer {
            hidden,
            weight_ih: pair("weight_ih")?,
            weight_hh: pair("weight_hh")?,
            bias_ih: pair("bias_ih")?,
            bias_hh: pair("bias_hh")?,
        };
        let label = if k + 1 == layers {
            path.to_string()
        } else {
            format!("{path}:l{k}")
        };
        h = g.lstm_bidirectional(&label, h, &layer)?;
    }
    Ok(h)
}
