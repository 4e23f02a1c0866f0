//! Building blocks made of graph operations, each built from its PyTorch module (a
//! [`Vars`] scope): the block's weights are read from `{path}.*` and its output node is
//! labelled `{path}`. Nodes that are not PyTorch modules get `{path}:{step}` labels.
//! No block knows which network it is part of.

pub mod attention;
pub mod conv;
pub mod efficientnet;
pub mod encoder;
pub mod gated;
pub mod graph_conv;
pub mod resnet;
pub mod slicing;

use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernels::lstm::LstmLayer;
use crate::kernels::{Activation, Major};
use crate::weights::{Init, Vars};

/// `nn.Linear` module `vs` to `out` features over the last axis of `x`: weight
/// `(out, in)`, bias `(out)`; node `label` (the module path unless a fused activation
/// makes the node's output differ from the module's).
pub fn linear(
    g: &mut Graph,
    vs: &Vars,
    label: &str,
    x: TensorId,
    out: usize,
    activation: Activation,
) -> Result<TensorId> {
    linear_major(g, vs, label, x, [Major::Rows; 2], out, activation)
}

/// [`linear`] with its input and output laid out `[input, output]`
/// ([`Graph::linear_major`]): a features-major `x` is `[in, rows]`.
pub fn linear_major(
    g: &mut Graph,
    vs: &Vars,
    label: &str,
    x: TensorId,
    majors: [Major; 2],
    out: usize,
    activation: Activation,
) -> Result<TensorId> {
    let input = match (majors[0], g.shape(x)) {
        (Major::Rows, shape) => *shape.last().expect("shapes are non-empty"),
        (Major::Features, &[input, _]) => input,
        (Major::Features, shape) => {
            return Err(Error::shape(
                label,
                format!("a features-major input is [in, rows], got {shape:?}"),
            ));
        }
    };
    let weight = vs.get("weight", &[out, input])?;
    let bias = vs.get_with("bias", &[out], Init::FanIn(input))?;
    g.linear_major(label, x, majors, &weight.data, Some(&bias.data), activation)
}

/// A `layers`-deep bidirectional `nn.LSTM` (batch 1, sequence first) of `hidden`
/// units, module `vs`, over `x` `[T, in]`: layer k reads `weight_ih_l{k}[_reverse]`
/// etc. The last layer's output `[T, 2H]` is labelled with the module path, earlier
/// ones `{path}:l{k}`.
pub fn bidirectional_lstm(
    g: &mut Graph,
    vs: &Vars,
    x: TensorId,
    hidden: usize,
    layers: usize,
) -> Result<TensorId> {
    let mut h = x;
    for k in 0..layers {
        let input = match *g.shape(h) {
            [_, f] => f,
            ref s => {
                return Err(Error::shape(
                    vs.path(),
                    format!("an LSTM takes a [T, features] sequence, got {s:?}"),
                ));
            }
        };
        let pair = |name: &str, shape: &[usize], fan_in: usize| {
            let get =
                |dir: &str| vs.get_with(&format!("{name}_l{k}{dir}"), shape, Init::FanIn(fan_in));
            Ok::<_, Error>([get("")?, get("_reverse")?])
        };
        let weight_ih = pair("weight_ih", &[4 * hidden, input], input)?;
        let weight_hh = pair("weight_hh", &[4 * hidden, hidden], hidden)?;
        let bias_ih = pair("bias_ih", &[4 * hidden], hidden)?;
        let bias_hh = pair("bias_hh", &[4 * hidden], hidden)?;
        let layer = LstmLayer {
            hidden,
            weight_ih: [&weight_ih[0].data, &weight_ih[1].data],
            weight_hh: [&weight_hh[0].data, &weight_hh[1].data],
            bias_ih: [&bias_ih[0].data, &bias_ih[1].data],
            bias_hh: [&bias_hh[0].data, &bias_hh[1].data],
        };
        let label = if k + 1 == layers {
            vs.path().to_string()
        } else {
            vs.step(&format!("l{k}"))
        };
        h = g.lstm_bidirectional(&label, h, &layer)?;
    }
    Ok(h)
}
