//! `shaders/lstm_step.wgsl`: the recurrence of a bidirectional LSTM layer, one
//! dispatch per time step, all recorded into the run's one submission.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, dispatch, items_per_window};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct LstmStepParams {
    step: u32,
    steps: u32,
    hidden: u32,
    _pad: u32,
}

/// Floats of a layer's cell state (two parities x two directions x H).
pub(crate) fn cell_elems(hidden: usize) -> usize {
    4 * hidden
}

/// `gates_x` `[T, 2, 4H]` (input projections with both biases), `w_hh` `[2, 4H, H]`,
/// `seq` the `[T, 2H]` output.
pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    (steps, hidden): (usize, usize),
    (gates_x, w_hh, cell, seq): (Buf, Buf, Buf, Buf),
) -> Result<Vec<Pass>> {
    let (t, h) = (steps as u64, hidden as u64);
    items_per_window(
        limits,
        t * 8 * h,
        node,
        "the LSTM's input projections must fit one binding",
    )?;
    items_per_window(
        limits,
        8 * h * h,
        node,
        "the LSTM's recurrent weights must fit one binding",
    )?;
    let bindings = vec![
        limits.window(gates_x, 0, t * 8 * h).0,
        limits.window(w_hh, 0, 8 * h * h).0,
        limits.window(cell, 0, 4 * h).0,
        limits.window(seq, 0, t * 2 * h).0,
    ];
    let groups = (2 * h).div_ceil(64) as u32;
    Ok((0..steps as u32)
        .map(|step| {
            let params = LstmStepParams {
                step,
                steps: steps as u32,
                hidden: hidden as u32,
                _pad: 0,
            };
            dispatch(Kernel::LstmStep, &params, bindings.clone(), [groups, 1, 1])
        })
        .collect())
}
