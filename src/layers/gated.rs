//! Gated convolutions with a lightweight depthwise gate (docs/networks/dpc.md):
//! `sigmoid(gate_pw(gate_dw(x))) * elu(feature(x))`, and their residual blocks.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::{Activation, PadMode};
use crate::layers::conv::Conv;
use crate::weights::Vars;

const ELU: Activation = Activation::Elu { alpha: 1.0 };

/// The gated conv of module `vs` to `out` channels, `kernel` x `kernel`, stride
/// `stride`, padded in `modes`; node `{path}` (the gate's product is the pointwise
/// conv's epilogue: no separate pass over the features).
pub fn gated_conv(
    g: &mut Graph,
    vs: &Vars,
    x: TensorId,
    (out, kernel, stride): (usize, usize, usize),
    modes: [PadMode; 2],
) -> Result<TensorId> {
    let cin = g.shape(x)[1];
    let s = [stride; 2];
    let feature = Conv::new(out, kernel, modes)
        .stride(s)
        .with_bias()
        .activation(ELU)
        .build(g, &vs.pp("feature"), &vs.step("feature_elu"), x)?;
    let dw = vs.pp("gate_dw");
    let gate = Conv::new(cin, kernel, modes)
        .stride(s)
        .with_bias()
        .depthwise()
        .build(g, &dw, dw.path(), x)?;
    Conv::new(out, 1, modes)
        .with_bias()
        .activation(Activation::Sigmoid)
        .gate(feature)
        .build(g, &vs.pp("gate_pw"), vs.path(), gate)
}

/// Two 3x3 gated convs (`conv1` with `stride`, `conv2`) plus the input, through a 1x1
/// `shortcut` conv where the stride or the width changes; node `{path}`.
pub fn gated_residual(
    g: &mut Graph,
    vs: &Vars,
    x: TensorId,
    out: usize,
    stride: usize,
    modes: [PadMode; 2],
) -> Result<TensorId> {
    let h = gated_conv(g, &vs.pp("conv1"), x, (out, 3, stride), modes)?;
    let h = gated_conv(g, &vs.pp("conv2"), h, (out, 3, 1), modes)?;
    let shortcut = if stride != 1 || g.shape(x)[1] != out {
        let p = vs.pp("shortcut");
        Conv::new(out, 1, modes)
            .stride([stride; 2])
            .with_bias()
            .build(g, &p, p.path(), x)?
    } else {
        x
    };
    g.add(vs.path(), h, shortcut)
}
