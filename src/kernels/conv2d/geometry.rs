//! What one convolution is, as the planners see it: its geometry over a batch of
//! tensors, its output layout, the buffers it reads and writes and what its epilogue
//! combines with the output.

use super::params::{GATE, RESIDUAL};
use crate::graph::passes::Buf;
use crate::kernels::Window2d;

/// Geometry of one convolution over a batch of NCHW tensors.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvGeometry {
    pub batch: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub groups: usize,
    pub window: Window2d,
    pub out_h: usize,
    pub out_w: usize,
    pub out_layout: OutLayout,
    /// The input is read as if upsampled x2 along H (nearest): `window` is then one
    /// output row parity's folded kernel
    /// ([`upsampled_rows_phase`](super::weights::upsampled_rows_phase)) and `out_h = 2 h`.
    pub upsample_rows: bool,
}

/// Layout of a convolution's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum OutLayout {
    /// NCHW.
    Planar,
    /// `[pixel, channel]`: a linear layer's `[rows, features]` (batch 1, height 1).
    Rows,
}

impl ConvGeometry {
    /// A 1x1 convolution over `rows` rows of `k` features per batch item, written
    /// row-major: how linear layers and products of two activations run.
    pub fn rows(batch: usize, k: usize, rows: usize, out: usize) -> Self {
        Self {
            batch,
            cin: k,
            h: 1,
            w: rows,
            cout: out,
            groups: 1,
            window: Window2d {
                kernel: [1, 1],
                stride: [1, 1],
                pad: [0, 0],
                pad_end: [0, 0],
                mode: [crate::kernels::PadMode::Zeros; 2],
            },
            out_h: 1,
            out_w: rows,
            out_layout: OutLayout::Rows,
            upsample_rows: false,
        }
    }

    pub fn is_depthwise(&self) -> bool {
        self.groups > 1 && self.groups == self.cin && self.groups == self.cout
    }

    pub fn flops(&self) -> u64 {
        2 * (self.batch * self.cout * self.out_h * self.out_w) as u64
            * (self.cin / self.groups * self.window.taps()) as u64
    }
}

/// The buffers a convolution reads and writes.
pub(crate) struct ConvBuffers {
    pub input: Buf,
    pub weights: Buf,
    /// Elements between the weights of consecutive batch items: 0 for a layer's
    /// weights, the per-item size for products of two activations.
    pub weights_batch: u64,
    /// Bias of every output channel, then the PReLU slopes when the activation has them.
    pub channel: Buf,
    pub combine: Option<Combine>,
    pub output: Buf,
    /// The working memory: partial sums of a split reduction ([`Split`](super::split::Split)).
    pub scratch: Buf,
}

/// A tensor shaped like the output that the epilogue combines with it.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Combine {
    /// Added before the activation (ResNet's identity).
    Residual(Buf),
    /// Multiplied after the activation (gated convolutions: `act(conv(x)) * gate`).
    Gate(Buf),
}

impl Combine {
    pub fn buf(self) -> Buf {
        match self {
            Combine::Residual(b) | Combine::Gate(b) => b,
        }
    }

    /// The kernels' epilogue flag.
    pub(super) fn flag(combine: Option<Combine>) -> u32 {
        match combine {
            None => 0,
            Some(Combine::Residual(_)) => RESIDUAL,
            Some(Combine::Gate(_)) => GATE,
        }
    }
}
