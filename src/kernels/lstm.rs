//! The recurrence of a bidirectional LSTM layer, one dispatch per time step (both
//! directions), all recorded into the run's one submission: `shaders/lstm_step.wgsl`
//! (the cpu tier: a lane per hidden unit, W_hh read as texels) or
//! `lstm_step_tiled.wgsl` (the gpu tier: 16 lanes per unit reading W_hh coalesced),
//! both on the prelude `lstm_params.wgsl`.

use bytemuck::{Pod, Zeroable};

use super::{Activation, BROADCAST8, TEXELS, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Buf, Limits, Pass, dispatch, items_per_window, texels};
use crate::graph::{Graph, NodeIo, Op, TensorId};

const PARAMS: &str = include_str!("../../shaders/lstm_params.wgsl");

/// The cpu tier's step, W_hh as float texels.
pub(crate) static LSTM_STEP: Shader = Shader {
    name: "lstm_step",
    tiers: &[Tier::Cpu],
    source: |subgroups| {
        cpu_step(
            subgroups,
            include_str!("../../shaders/lstm_weights_texels.wgsl"),
        )
    },
};

/// The cpu tier's step, W_hh packed as halves ([`recurrent_halves`]).
pub(crate) static LSTM_STEP_HALVES: Shader = Shader {
    name: "lstm_step_halves",
    tiers: &[Tier::Cpu],
    source: |subgroups| {
        cpu_step(
            subgroups,
            include_str!("../../shaders/lstm_weights_halves.wgsl"),
        )
    },
};

/// `lstm_step.wgsl` with the subgroup variant and the weights prelude `weights`.
fn cpu_step(subgroups: bool, weights: &str) -> String {
    let variant = if subgroups {
        include_str!("../../shaders/lstm_step_subgroup.wgsl")
    } else {
        include_str!("../../shaders/lstm_step_without_subgroups.wgsl")
    };
    let broadcast = if subgroups { BROADCAST8 } else { "" };
    wgsl(
        &[PARAMS, TEXELS, broadcast, weights, variant],
        include_str!("../../shaders/lstm_step.wgsl"),
    )
}

/// The gpu tier's step.
pub(crate) static LSTM_STEP_TILED: Shader = Shader {
    name: "lstm_step_tiled",
    tiers: &[Tier::Gpu],
    source: |_| {
        wgsl(
            &[PARAMS],
            include_str!("../../shaders/lstm_step_tiled.wgsl"),
        )
    },
};

/// Hidden units per workgroup of each tier's step kernel.
fn units_per_workgroup(tier: Tier) -> u64 {
    match tier {
        Tier::Cpu => 64,
        Tier::Gpu => 8,
    }
}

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

/// `weights` ([`recurrent_weights`]) with each pair of floats packed as two halves
/// into one float's bits (the first in the low 16 bits, as `unpack2x16float` reads
/// them), where every weight is a half exactly (the shipped files, `convert --half`):
/// half the bytes and half the texel fetches, the same values. `None` otherwise.
pub(crate) fn recurrent_halves(weights: &[f32]) -> Option<Vec<f32>> {
    let half = |v: f32| {
        let h = half::f16::from_f32(v);
        (h.to_f32() == v && v.is_finite()).then(|| u32::from(h.to_bits()))
    };
    weights
        .chunks_exact(2)
        .map(|p| Some(f32::from_bits(half(p[0])? | half(p[1])? << 16)))
        .collect()
}

/// Floats of a layer's cell state (two parities x two directions x H).
pub(crate) fn cell_elems(hidden: usize) -> usize {
    4 * hidden
}

/// The parameters of one bidirectional `nn.LSTM` layer, forward direction first:
/// `weight_ih_l{k}` / `weight_ih_l{k}_reverse` `(4H, in)`, `weight_hh_*` `(4H, H)`,
/// `bias_ih_*`, `bias_hh_*` `(4H)`, gates in PyTorch's order i, f, g, o.
#[derive(Clone, Copy, Debug)]
pub struct LstmLayer<'a> {
    /// Hidden units per direction, H.
    pub hidden: usize,
    /// Input weights `[4H, in]`, row-major: forward, reverse.
    pub weight_ih: [&'a [f32]; 2],
    /// Recurrent weights `[4H, H]`, row-major: forward, reverse.
    pub weight_hh: [&'a [f32]; 2],
    /// Input biases `[4H]`: forward, reverse.
    pub bias_ih: [&'a [f32]; 2],
    /// Recurrent biases `[4H]`: forward, reverse.
    pub bias_hh: [&'a [f32]; 2],
}

impl Graph {
    /// One bidirectional LSTM layer over the sequence `x` `[T, in]` (h0 = c0 = 0):
    /// `[T, 2H]`, forward then reverse hidden state at each step. The input
    /// projections of all steps are one GEMM (node `{label}:input_projection`); the
    /// recurrence is one dispatch per step, both directions in each.
    pub fn lstm_bidirectional(
        &mut self,
        label: &str,
        x: TensorId,
        layer: &LstmLayer,
    ) -> Result<TensorId> {
        let [steps, input] = match *self.shape(x) {
            [t, f] => [t, f],
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("an LSTM takes a [T, features] sequence, got {s:?}"),
                ));
            }
        };
        let h = layer.hidden;
        if h == 0 || h % 4 != 0 {
            return Err(Error::shape(
                label,
                format!("hidden size {h} must be a positive multiple of 4"),
            ));
        }
        for dir in 0..2 {
            let sizes = [
                (layer.weight_ih[dir].len(), 4 * h * input, "weight_ih"),
                (layer.weight_hh[dir].len(), 4 * h * h, "weight_hh"),
                (layer.bias_ih[dir].len(), 4 * h, "bias_ih"),
                (layer.bias_hh[dir].len(), 4 * h, "bias_hh"),
            ];
            if let Some((have, _, name)) = sizes.iter().find(|(have, want, _)| have != want) {
                return Err(Error::shape(
                    label,
                    format!(
                        "{name} has {have} values; hidden {h} and input {input} need {}",
                        { sizes.iter().find(|s| s.2 == *name).map_or(0, |s| s.1) }
                    ),
                ));
            }
        }
        let w_ih = [layer.weight_ih[0], layer.weight_ih[1]].concat();
        let bias: Vec<f32> = (0..2)
            .flat_map(|d| {
                layer.bias_ih[d]
                    .iter()
                    .zip(layer.bias_hh[d])
                    .map(|(a, b)| a + b)
            })
            .collect();
        let gates = self.linear(
            &format!("{label}:input_projection"),
            x,
            &w_ih,
            Some(&bias),
            Activation::Identity,
        )?;
        let weights = recurrent_weights(layer.weight_hh, h);
        let w_hh_halves = recurrent_halves(&weights).map(|w| self.add_const(w));
        let op = Recurrence {
            steps,
            hidden: h,
            w_hh: self.add_const(weights),
            w_hh_halves,
        };
        let flops = 2 * 2 * (steps * 4 * h * h) as u64;
        self.add_node(label, op, vec![gates], vec![steps, 2 * h], flops)
    }
}

/// The recurrence of a bidirectional LSTM layer over its input projections.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Recurrence {
    steps: usize,
    hidden: usize,
    /// Both directions' `W_hh` as [`recurrent_weights`] lays them out.
    w_hh: Buf,
    /// The same as halves ([`recurrent_halves`]), which the cpu tier reads where
    /// they are exact. Only the constant a tier binds is uploaded.
    w_hh_halves: Option<Buf>,
}

/// The main input: `gates_x` `[T, 2, 4H]` (input projections with both biases); the
/// output `seq` `[T, 2H]`; the scratch: the cell state.
impl Op for Recurrence {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let Recurrence {
            steps,
            hidden,
            w_hh,
            w_hh_halves,
        } = *self;
        let (gates_x, cell, seq) = (io.input, io.scratch, io.output);
        let (t, h) = (steps as u64, hidden as u64);
        let w_len = 8 * h * 4 * row_vec4s(hidden) as u64;
        items_per_window(
            limits,
            t * 8 * h,
            node,
            "the LSTM's input projections must fit one binding",
        )?;
        let (weights, shader) = match (limits.tier, w_hh_halves) {
            (Tier::Cpu, Some(halves)) if limits.halves => {
                (texels(limits, halves, w_len / 2, node)?, &LSTM_STEP_HALVES)
            }
            (Tier::Cpu, _) => (texels(limits, w_hh, w_len, node)?, &LSTM_STEP),
            (Tier::Gpu, _) => {
                items_per_window(
                    limits,
                    w_len,
                    node,
                    "the LSTM's recurrent weights must fit one binding",
                )?;
                (limits.window(w_hh, 0, w_len).0, &LSTM_STEP_TILED)
            }
        };
        let bindings = vec![
            limits.window(gates_x, 0, t * 8 * h).0,
            weights,
            limits.window(cell, 0, 4 * h).0,
            limits.window(seq, 0, t * 2 * h).0,
        ];
        let groups = h.div_ceil(units_per_workgroup(limits.tier)) as u32;
        Ok((0..steps as u32)
            .map(|step| {
                let params = LstmStepParams {
                    step,
                    steps: steps as u32,
                    hidden: hidden as u32,
                    row_vec4s: row_vec4s(hidden) as u32,
                };
                dispatch(shader, &params, bindings.clone(), [groups, 2, 1])
            })
            .collect())
    }

    fn scratch(&self, _limits: &Limits) -> usize {
        cell_elems(self.hidden)
    }
}

#[cfg(test)]
mod tests {
    use super::recurrent_halves;

    #[test]
    fn halves_pack_two_a_float_where_exact() {
        let weights = [1.5f32, -0.25, 0.0, 65504.0, 1.5, 0.0];
        let packed = recurrent_halves(&weights).expect("every weight is a half");
        let bits: Vec<u32> = packed.iter().map(|v| v.to_bits()).collect();
        // 1.5 = 0x3e00, -0.25 = 0xb400, 0 = 0, 65504 = 0x7bff; the first in the low bits
        // (a zero second makes the float's bits a denormal's, which the engine's LSTM
        // test reads back through texels).
        assert_eq!(bits, [0xb400_3e00, 0x7bff_0000, 0x0000_3e00]);
        assert_eq!(recurrent_halves(&[1.5, 0.1]), None, "0.1 is not a half");
        assert_eq!(recurrent_halves(&[1.5, f32::INFINITY]), None);
    }
}
