//! `shaders/lstm_step.wgsl`: the recurrence of a bidirectional LSTM layer, one
//! dispatch per time step (both directions), all recorded into the run's one
//! submission.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, dispatch, items_per_window};
use crate::error::Result;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct LstmStepParams {
    step: u32,
    steps: u32,
    hidden: u32,
    row_vec4s: u32,
}

/// Vec4s per row of the recurrent weights as the kernel reads them: `H/4` rounded up
/// to whole runs of eight.
fn row_vec4s(hidden: usize) -> usize {
    (hidden / 4).next_multiple_of(8)
}

/// The recurrent weights `W_hh` of both directions (each `(4H, H)`, PyTorch's layout)
/// as the kernel reads them: `[2][4H][row_vec4s * 4]`, rows padded with zeros.
pub(crate) fn recurrent_weights(w_hh: [&[f32]; 2], hidden: usize) -> Vec<f32> {
    let row = 4 * row_vec4s(hidden);
    let mut out = vec![0.0; 2 * 4 * hidden * row];
    for (dir, w) in w_hh.iter().enumerate() {
        for (r, src) in w.chunks_exact(hidden).enumerate() {
            let at = (dir * 4 * hidden + r) * row;
            out[at..at + hidden].copy_from_slice(src);
        }
    }
    out
}

/// Floats of a layer's cell state (two parities x two directions x H).
pub(crate) fn cell_elems(hidden: usize) -> usize {
    4 * hidden
}

/// `gates_x` `[T, 2, 4H]` (input projections with both biases), `w_hh` as
/// [`recurrent_weights`] lays it out, `seq` the `[T, 2H]` output.
pub(crate) fn plan(
    limits: &Limits,
    node: &str,
    (steps, hidden): (usize, usize),
    (gates_x, w_hh, cell, seq): (Buf, Buf, Buf, Buf),
) -> Result<Vec<Pass>> {
    let (t, h) = (steps as u64, hidden as u64);
    let w_len = 8 * h * 4 * row_vec4s(hidden) as u64;
    items_per_window(
        limits,
        t * 8 * h,
        node,
        "the LSTM's input projections must fit one binding",
    )?;
    items_per_window(
        limits,
        w_len,
        node,
        "the LSTM's recurrent weights must fit one binding",
    )?;
    let bindings = vec![
        limits.window(gates_x, 0, t * 8 * h).0,
        limits.window(w_hh, 0, w_len).0,
        limits.window(cell, 0, 4 * h).0,
        limits.window(seq, 0, t * 2 * h).0,
    ];
    let groups = h.div_ceil(64) as u32;
    Ok((0..steps as u32)
        .map(|step| {
            let params = LstmStepParams {
                step,
                steps: steps as u32,
                hidden: hidden as u32,
                row_vec4s: row_vec4s(hidden) as u32,
            };
            dispatch(Kernel::LstmStep, &params, bindings.clone(), [groups, 2, 1])
        })
        .collect())
}
