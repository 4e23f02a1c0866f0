//! Static graphs for one input size. Shapes are inferred while the graph is built, so
//! a size the graph cannot take fails there with the node named; [`Executable`] then
//! plans memory and records every dispatch of a run into one submission.
//!
//! A node's label is its PyTorch module path: the same string names its output tensor,
//! its tap and its key in a reference dump.

mod exec;

pub use exec::{Executable, MemoryReport, NodeTime, RunOptions, RunOutput};

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::geometry::mesh::SparseRows;
use crate::kernels::conv2d::{self, Combine, ConvGeometry, OutLayout};
use crate::kernels::copy::{Strided, contiguous_strides};
use crate::kernels::elementwise::ElementwiseOp;
use crate::kernels::mesh::{self, GatherGeometry, GridSampleGeometry};
use crate::kernels::pool::PoolGeometry;
use crate::kernels::reduce_rows::RowOp;
use crate::kernels::resize::ResizeGeometry;
use crate::kernels::rotate::RotateGeometry;
use crate::kernels::{Activation, Buf, PadMode, Window2d};
use crate::tensor::HostTensor;

pub use crate::kernels::resize::ResizeMode;

/// A tensor of a [`Graph`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TensorId(pub(crate) usize);

#[derive(Clone, Debug)]
pub(crate) struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
    /// A reshape shares the storage of the tensor it was made from.
    pub alias_of: Option<TensorId>,
    /// A constant tensor lives in this constant's buffer (`Graph::constant`).
    pub constant: Option<usize>,
}

impl TensorInfo {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
}

#[derive(Clone, Debug)]
pub(crate) enum Op {
    Conv {
        geometry: ConvGeometry,
        weights: Buf,
        /// Elements between batch items' weights (runtime weights of a matmul), or 0.
        weights_batch: u64,
        channel: Buf,
        activation: Activation,
        combine: Option<Combine>,
    },
    MaxPool(PoolGeometry),
    Resize(ResizeGeometry),
    Rotate(RotateGeometry),
    Elementwise(ElementwiseOp),
    Rows {
        op: RowOp,
        rows: usize,
        len: usize,
    },
    GridSample {
        geometry: GridSampleGeometry,
        points: Buf,
    },
    GatherRows {
        geometry: GatherGeometry,
        base: Option<Buf>,
        table: Buf,
        weights: Buf,
    },
    /// The recurrence of a bidirectional LSTM layer over its input projections.
    LstmRecurrence {
        steps: usize,
        hidden: usize,
        w_hh: Buf,
    },
    /// Strided copies of the node's inputs into its output (permute, concat, slice).
    Copies(Vec<([usize; 4], Strided, Strided)>),
}

#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub label: String,
    pub op: Op,
    /// Every tensor the node reads (for lifetimes); the first is its main input.
    pub inputs: Vec<TensorId>,
    pub output: TensorId,
    pub flops: u64,
    /// Floats of private working memory the node needs (`Buf::Scratch`).
    pub scratch: usize,
}

/// The parameters of one bidirectional `nn.LSTM` layer, forward direction first:
/// `weight_ih_l{k}` / `weight_ih_l{k}_reverse` `(4H, in)`, `weight_hh_*` `(4H, H)`,
/// `bias_ih_*`, `bias_hh_*` `(4H)`, gates in PyTorch's order i, f, g, o.
#[derive(Clone, Copy, Debug)]
pub struct LstmLayer<'a> {
    pub hidden: usize,
    pub weight_ih: [&'a [f32]; 2],
    pub weight_hh: [&'a [f32]; 2],
    pub bias_ih: [&'a [f32]; 2],
    pub bias_hh: [&'a [f32]; 2],
}

/// Batch norm in eval mode, folded into the preceding convolution when it is built.
#[derive(Clone, Copy, Debug)]
pub struct BatchNorm<'a> {
    pub weight: &'a [f32],
    pub bias: &'a [f32],
    pub running_mean: &'a [f32],
    pub running_var: &'a [f32],
    pub eps: f32,
}

/// A 2-D convolution as PyTorch defines it, with its fused epilogue.
#[derive(Clone, Debug, Default)]
pub struct Conv2d<'a> {
    /// `(Cout, Cin/groups, kH, kW)`, row-major.
    pub weight: &'a [f32],
    pub weight_shape: [usize; 4],
    pub bias: Option<&'a [f32]>,
    pub batch_norm: Option<BatchNorm<'a>>,
    pub stride: [usize; 2],
    /// Per-axis padding (H, W), applied on both sides.
    pub padding: [usize; 2],
    pub pad_mode: [PadMode; 2],
    pub groups: usize,
    pub activation: Activation,
    /// Added after bias and batch norm, before the activation (ResNet's identity).
    pub residual: Option<TensorId>,
    /// Multiplies the activated output (gated convolutions: `act(conv(x)) * gate`),
    /// in the same pass; not together with `residual`.
    pub gate: Option<TensorId>,
}

/// A static computation graph; see the module docs.
#[derive(Default)]
pub struct Graph {
    pub(crate) tensors: Vec<TensorInfo>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) constants: Vec<Vec<f32>>,
    pub(crate) inputs: Vec<TensorId>,
    pub(crate) outputs: Vec<TensorId>,
    names: HashMap<String, TensorId>,
}

/// The largest input (elements) whose circular W padding a convolution writes out
/// first (`Graph::conv2d`): 32 MiB, so the copies stay small beside the convolution.
const WRAP_MAX_ELEMS: usize = 8 << 20;

/// Output size of `window` sliding over `[h, w]`: a clear error when the padding
/// does not fit its mode (reflect needs pad < size, circular pad <= size) or the
/// window does not fit the padded input.
fn slide(label: &str, [h, w]: [usize; 2], window: &Window2d) -> Result<[usize; 2]> {
    let mut out = [0; 2];
    for (axis, size) in [h, w].into_iter().enumerate() {
        let (p, k, s) = (window.pad[axis], window.kernel[axis], window.stride[axis]);
        let mode = window.mode[axis];
        let fits = match mode {
            PadMode::Zeros => true,
            PadMode::Circular => p <= size,
            PadMode::Reflect => p < size,
        };
        let name = ["height", "width"][axis];
        if !fits {
            return Err(Error::shape(
                label,
                format!("{mode:?} padding of {p} needs a larger {name} than {size}"),
            ));
        }
        out[axis] = (size + 2 * p)
            .checked_sub(k)
            .map(|span| span / s + 1)
            .ok_or_else(|| {
                let [kh, kw] = window.kernel;
                Error::shape(
                    label,
                    format!("input {h}x{w} is smaller than the {kh}x{kw} window"),
                )
            })?;
    }
    Ok(out)
}

impl Graph {
    pub fn new() -> Self {
        Self::default()
    }

    /// Shape of a tensor.
    pub fn shape(&self, t: TensorId) -> &[usize] {
        &self.tensors[t.0].shape
    }

    /// Total floating-point operations of one run (multiply-adds count two).
    pub fn flops(&self) -> u64 {
        self.nodes.iter().map(|n| n.flops).sum()
    }

    fn add_tensor(
        &mut self,
        name: &str,
        shape: Vec<usize>,
        alias_of: Option<TensorId>,
    ) -> Result<TensorId> {
        if self.names.contains_key(name) {
            return Err(Error::shape(name, "a tensor of this name already exists"));
        }
        if shape.contains(&0) {
            return Err(Error::shape(name, format!("empty shape {shape:?}")));
        }
        let id = TensorId(self.tensors.len());
        self.tensors.push(TensorInfo {
            name: name.to_string(),
            shape,
            alias_of,
            constant: None,
        });
        self.names.insert(name.to_string(), id);
        Ok(id)
    }

    fn add_const(&mut self, values: Vec<f32>) -> Buf {
        self.constants.push(values);
        Buf::Const(self.constants.len() - 1)
    }

    fn add_node(
        &mut self,
        label: &str,
        op: Op,
        inputs: Vec<TensorId>,
        shape: Vec<usize>,
        flops: u64,
    ) -> Result<TensorId> {
        let output = self.add_tensor(label, shape, None)?;
        self.nodes.push(Node {
            label: label.to_string(),
            op,
            inputs,
            output,
            flops,
            scratch: 0,
        });
        Ok(output)
    }

    fn nchw(&self, label: &str, x: TensorId) -> Result<[usize; 4]> {
        match *self.shape(x) {
            [n, c, h, w] => Ok([n, c, h, w]),
            ref s => Err(Error::shape(
                label,
                format!("expects an NCHW tensor, got shape {s:?}"),
            )),
        }
    }

    /// A named input, filled at each run.
    pub fn input(&mut self, name: &str, shape: &[usize]) -> Result<TensorId> {
        let id = self.add_tensor(name, shape.to_vec(), None)?;
        self.inputs.push(id);
        Ok(id)
    }

    /// A tensor of fixed values (uploaded once, like weights), e.g. a position encoding.
    pub fn constant(&mut self, name: &str, shape: &[usize], data: Vec<f32>) -> Result<TensorId> {
        if data.len() != shape.iter().product::<usize>() {
            return Err(Error::shape(
                name,
                format!("{} values do not fill shape {shape:?}", data.len()),
            ));
        }
        let id = self.add_tensor(name, shape.to_vec(), None)?;
        let Buf::Const(c) = self.add_const(data) else {
            unreachable!("add_const gives a constant")
        };
        self.tensors[id.0].constant = Some(c);
        Ok(id)
    }

    /// Marks a tensor as an output of every run.
    pub fn output(&mut self, t: TensorId) {
        if !self.outputs.contains(&t) {
            self.outputs.push(t);
        }
    }

    /// Looks a tensor up by name (its node's label, or the input's name).
    pub fn tensor(&self, name: &str) -> Option<TensorId> {
        self.names.get(name).copied()
    }

    /// `nn.Conv2d` (+ folded `BatchNorm2d`) + activation, padding per axis and mode.
    pub fn conv2d(&mut self, label: &str, x: TensorId, conv: &Conv2d) -> Result<TensorId> {
        self.conv_node(label, x, conv, false)
    }

    /// `conv(F.interpolate(x, scale_factor=(2, 1), mode="nearest"))` as one node (the
    /// upsampled map is never written; see `conv2d::upsampled_rows_phase`). The
    /// convolution must keep the size along H: stride 1, odd kernel height, zero
    /// padding of half of it along H.
    pub fn conv2d_upsampled_rows(
        &mut self,
        label: &str,
        x: TensorId,
        conv: &Conv2d,
    ) -> Result<TensorId> {
        let kh = conv.weight_shape[2];
        if conv.stride[0].max(1) != 1
            || kh % 2 == 0
            || conv.padding[0] != kh / 2
            || conv.pad_mode[0] != PadMode::Zeros
            || conv.groups.max(1) != 1
        {
            return Err(Error::shape(
                label,
                "rows upsampled into a convolution need a dense one with stride 1 along H, an odd kernel height and zero padding of half of it",
            ));
        }
        self.conv_node(label, x, conv, true)
    }

    fn conv_node(
        &mut self,
        label: &str,
        x: TensorId,
        conv: &Conv2d,
        upsample_rows: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let [cout, cin_g, kh, kw] = conv.weight_shape;
        let groups = conv.groups.max(1);
        if c % groups != 0 || cout % groups != 0 || cin_g * groups != c {
            return Err(Error::shape(
                label,
                format!(
                    "weight {:?} with groups={groups} does not fit {c} input channels",
                    conv.weight_shape
                ),
            ));
        }
        if conv.weight.len() != cout * cin_g * kh * kw {
            return Err(Error::shape(
                label,
                format!(
                    "weight has {} values, shape {:?} needs {}",
                    conv.weight.len(),
                    conv.weight_shape,
                    cout * cin_g * kh * kw
                ),
            ));
        }
        let window = Window2d {
            kernel: [kh, kw],
            stride: conv.stride.map(|s| s.max(1)),
            pad: conv.padding,
            mode: conv.pad_mode,
        };
        let rows_in = if upsample_rows { 2 * h } else { h };
        let [out_h, out_w] = slide(label, [rows_in, w], &window)?;
        // Circular padding along W written out first (node `{label}:wrapped`) where
        // the copy is cheap beside the convolution (at least as many output channels
        // as columns, and small): every column then takes the kernel's interior path,
        // where the border columns would map each pixel through the padding with
        // scalar loads (at 8x16, two of a row's four segments).
        let pw = window.pad[1];
        let depthwise = groups > 1 && groups == c && groups == cout;
        let (x, w, window) = if window.mode[1] == PadMode::Circular
            && pw > 0
            && !depthwise
            && cout >= w
            && n * c * h * (w + 2 * pw) <= WRAP_MAX_ELEMS
        {
            let wrapped = self.wrap_columns(&format!("{label}:wrapped"), x, pw)?;
            let mut unpadded = window;
            unpadded.pad[1] = 0;
            (wrapped, w + 2 * pw, unpadded)
        } else {
            (x, w, window)
        };
        // Upsampled rows: the kernel's rows folded per output row parity.
        let kh_run = if upsample_rows { kh.div_ceil(2) } else { kh };
        let geometry = ConvGeometry {
            batch: n,
            cin: c,
            h,
            w,
            cout,
            groups,
            window: Window2d {
                kernel: [kh_run, kw],
                ..window
            },
            out_h,
            out_w,
            out_layout: OutLayout::Planar,
            upsample_rows,
        };
        let out_shape = vec![n, cout, out_h, out_w];
        let combine = match (conv.residual, conv.gate) {
            (Some(_), Some(_)) => {
                return Err(Error::shape(
                    label,
                    "a conv takes a residual or a gate, not both",
                ));
            }
            (Some(r), None) => Some((r, Combine::Residual(Buf::Tensor(r.0)))),
            (None, Some(g)) => Some((g, Combine::Gate(Buf::Tensor(g.0)))),
            (None, None) => None,
        };
        if let Some((t, combine)) = combine
            && self.shape(t) != out_shape.as_slice()
        {
            let what = match combine {
                Combine::Residual(_) => "residual",
                Combine::Gate(_) => "gate",
            };
            return Err(Error::shape(
                label,
                format!(
                    "{what} {:?} does not match the output {out_shape:?}",
                    self.shape(t)
                ),
            ));
        }
        let (weight, bias) = fold_batch_norm(
            label,
            conv.weight,
            conv.bias,
            conv.batch_norm.as_ref(),
            cout,
        )?;
        let slopes = conv.activation.slopes(cout, label)?;
        let channel = self.add_const(conv2d::channel_values(bias.as_deref(), cout, &slopes));
        let weights = if geometry.is_depthwise() {
            self.add_const(weight)
        } else if upsample_rows {
            let phases = conv2d::fold_upsampled_rows(&weight, [cout, cin_g, kh, kw]);
            let grouped = phases
                .iter()
                .flat_map(|p| conv2d::group_weights(p, cout, cin_g, kh_run * kw, groups));
            self.add_const(grouped.collect())
        } else {
            self.add_const(conv2d::group_weights(&weight, cout, cin_g, kh * kw, groups))
        };
        let mut inputs = vec![x];
        inputs.extend(combine.map(|c| c.0));
        let op = Op::Conv {
            geometry,
            weights,
            weights_batch: 0,
            channel,
            activation: conv.activation.clone(),
            combine: combine.map(|c| c.1),
        };
        self.add_node(label, op, inputs, out_shape, geometry.flops())
    }

    /// `nn.Linear` over the last axis (`y = x W^T + b`), weight `(out, in)`.
    ///
    /// Runs as a 1x1 convolution over the rows: the input is first transposed to
    /// features-major (node `{label}:input_t`), and the output is written row-major.
    pub fn linear(
        &mut self,
        label: &str,
        x: TensorId,
        weight: &[f32],
        bias: Option<&[f32]>,
        activation: Activation,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let k = *shape.last().expect("shapes are non-empty");
        if weight.is_empty() || weight.len() % k != 0 {
            return Err(Error::shape(
                label,
                format!(
                    "weight of {} values does not fit input features {k}",
                    weight.len()
                ),
            ));
        }
        let out = weight.len() / k;
        if bias.is_some_and(|b| b.len() != out) {
            return Err(Error::shape(
                label,
                format!("bias length differs from {out} outputs"),
            ));
        }
        let rows = shape.iter().product::<usize>() / k;
        let flat = self.reshape(&format!("{label}:input_rows"), x, &[rows, k])?;
        let transposed = self.permute(&format!("{label}:input_t"), flat, &[1, 0])?;
        let geometry = ConvGeometry::rows(1, k, rows, out);
        let slopes = activation.slopes(out, label)?;
        let channel = self.add_const(conv2d::channel_values(bias, out, &slopes));
        let weights = self.add_const(conv2d::group_weights(weight, out, k, 1, 1));
        let mut out_shape = shape;
        *out_shape.last_mut().expect("shapes are non-empty") = out;
        let op = Op::Conv {
            geometry,
            weights,
            weights_batch: 0,
            channel,
            activation,
            combine: None,
        };
        self.add_node(label, op, vec![transposed], out_shape, geometry.flops())
    }

    /// `nn.MaxPool2d` with per-axis padding mode (zeros = PyTorch's -inf padding).
    pub fn max_pool2d(
        &mut self,
        label: &str,
        x: TensorId,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        pad_mode: [PadMode; 2],
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        if padding[0] * 2 > kernel[0] || padding[1] * 2 > kernel[1] {
            return Err(Error::shape(
                label,
                "max-pool padding must be at most half the kernel",
            ));
        }
        let window = Window2d {
            kernel,
            stride: stride.map(|s| s.max(1)),
            pad: padding,
            mode: pad_mode,
        };
        let [out_h, out_w] = slide(label, [h, w], &window)?;
        let g = PoolGeometry {
            batch: n,
            channels: c,
            h,
            w,
            window,
            out_h,
            out_w,
        };
        self.add_node(label, Op::MaxPool(g), vec![x], vec![n, c, out_h, out_w], 0)
    }

    /// `F.interpolate(x, size=(out_h, out_w))` or, with `scale_factor`, the size
    /// PyTorch derives from it (`floor(in * factor)`), using the factor for coordinates.
    pub fn resize(
        &mut self,
        label: &str,
        x: TensorId,
        size: [usize; 2],
        scale_factor: Option<[f64; 2]>,
        mode: ResizeMode,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let [out_h, out_w] = match scale_factor {
            Some([fh, fw]) => [
                (h as f64 * fh).floor() as usize,
                (w as f64 * fw).floor() as usize,
            ],
            None => size,
        };
        if out_h == 0 || out_w == 0 {
            return Err(Error::shape(
                label,
                format!("resize of {h}x{w} to {out_h}x{out_w}"),
            ));
        }
        let g = ResizeGeometry {
            batch: n,
            channels: c,
            h,
            w,
            out_h,
            out_w,
            mode,
            scale_factor,
        };
        self.add_node(label, Op::Resize(g), vec![x], vec![n, c, out_h, out_w], 0)
    }

    /// An equirectangular `[N, C, H, W]` map under a rotation: output ray `r` shows the
    /// input along `m * r` (`m` row-major, in the frame of [`crate::geometry`]);
    /// bilinear with the seam wrapped, or `nearest` (depth maps).
    pub fn rotate_equirect(
        &mut self,
        label: &str,
        x: TensorId,
        m: [[f32; 3]; 3],
        nearest: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        let g = RotateGeometry {
            batch: n,
            channels: c,
            h,
            w,
            m,
            nearest,
        };
        self.add_node(label, Op::Rotate(g), vec![x], vec![n, c, h, w], 0)
    }

    fn same_shape(&self, label: &str, a: TensorId, b: TensorId) -> Result<()> {
        if self.shape(a) != self.shape(b) {
            return Err(Error::shape(
                label,
                format!("shapes {:?} and {:?} differ", self.shape(a), self.shape(b)),
            ));
        }
        Ok(())
    }

    fn elementwise(
        &mut self,
        label: &str,
        x: TensorId,
        op: ElementwiseOp,
        extra: Option<TensorId>,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let mut inputs = vec![x];
        inputs.extend(extra);
        self.add_node(label, Op::Elementwise(op), inputs, shape, 0)
    }

    pub fn add(&mut self, label: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.same_shape(label, a, b)?;
        self.elementwise(label, a, ElementwiseOp::Add(Buf::Tensor(b.0)), Some(b))
    }

    pub fn mul(&mut self, label: &str, a: TensorId, b: TensorId) -> Result<TensorId> {
        self.same_shape(label, a, b)?;
        self.elementwise(label, a, ElementwiseOp::Mul(Buf::Tensor(b.0)), Some(b))
    }

    /// A standalone activation (per-channel PReLU is fused into convolutions instead).
    pub fn activation(
        &mut self,
        label: &str,
        x: TensorId,
        activation: Activation,
    ) -> Result<TensorId> {
        if let Activation::Prelu(a) = &activation
            && a.len() != 1
        {
            return Err(Error::shape(
                label,
                "a standalone PReLU takes one shared slope",
            ));
        }
        self.elementwise(label, x, ElementwiseOp::Activation(activation), None)
    }

    /// `x * scale[c] + shift[c]` over NCHW channels (e.g. ImageNet normalisation).
    pub fn channel_affine(
        &mut self,
        label: &str,
        x: TensorId,
        scale: &[f32],
        shift: &[f32],
    ) -> Result<TensorId> {
        let [_, c, h, w] = self.nchw(label, x)?;
        if scale.len() != c || shift.len() != c {
            return Err(Error::shape(label, format!("needs {c} scales and shifts")));
        }
        let values = self.add_const([scale, shift].concat());
        let op = ElementwiseOp::ChannelAffine {
            values,
            channels: c,
            plane: h * w,
        };
        self.elementwise(label, x, op, None)
    }

    /// `nn.LayerNorm` over the last axis (weight and bias, or neither).
    pub fn layer_norm(
        &mut self,
        label: &str,
        x: TensorId,
        affine: Option<(&[f32], &[f32])>,
        eps: f32,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let len = *shape.last().expect("non-empty");
        let affine = match affine {
            Some((w, b)) if w.len() == len && b.len() == len => {
                Some(self.add_const([w, b].concat()))
            }
            Some(_) => {
                return Err(Error::shape(
                    label,
                    format!("weight and bias must have {len} values"),
                ));
            }
            None => None,
        };
        let rows = shape.iter().product::<usize>() / len;
        let op = Op::Rows {
            op: RowOp::LayerNorm { affine, eps },
            rows,
            len,
        };
        self.add_node(label, op, vec![x], shape, 0)
    }

    /// Softmax over the last axis.
    pub fn softmax(&mut self, label: &str, x: TensorId) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let len = *shape.last().expect("non-empty");
        let rows = shape.iter().product::<usize>() / len;
        let op = Op::Rows {
            op: RowOp::Softmax,
            rows,
            len,
        };
        self.add_node(label, op, vec![x], shape, 0)
    }

    /// `alpha * a @ b` over a leading batch axis: a `[B, M, K]`, b `[B, K, N]`, or
    /// `[B, N, K]` with `transpose_b`. 2-D operands are a batch of one.
    pub fn matmul(
        &mut self,
        label: &str,
        a: TensorId,
        b: TensorId,
        transpose_b: bool,
        alpha: f32,
    ) -> Result<TensorId> {
        let as3 = |s: &[usize]| match *s {
            [m, k] => Some([1, m, k]),
            [bt, m, k] => Some([bt, m, k]),
            _ => None,
        };
        let (Some([ba, m, k]), Some([bb, r, c])) = (as3(self.shape(a)), as3(self.shape(b))) else {
            return Err(Error::shape(label, "matmul takes 2-D or 3-D operands"));
        };
        let (kb, n) = if transpose_b { (c, r) } else { (r, c) };
        if ba != bb || k != kb {
            return Err(Error::shape(
                label,
                format!(
                    "cannot multiply {:?} by {:?}{}",
                    self.shape(a),
                    self.shape(b),
                    if transpose_b { "^T" } else { "" }
                ),
            ));
        }
        // On the convolution kernel, as a 1x1 conv over the rows of each batch item:
        // A transposed to features-major, B laid out as per-item weights.
        let a3 = self.reshape(&format!("{label}:a"), a, &[ba, m, k])?;
        let a_t = self.permute(&format!("{label}:a_t"), a3, &[0, 2, 1])?;
        let groups = n.div_ceil(conv2d::CO_GROUP);
        let lanes = conv2d::CO_GROUP as u64;
        let (nn, kk) = (n as u64, k as u64);
        // b_groups[item][group][k][lane] = B[item][k][group * 32 + lane] (lanes past N
        // read clamped garbage that is never stored).
        let src_stride = if transpose_b {
            [nn * kk, lanes * kk, 1, kk]
        } else {
            [kk * nn, lanes, nn, 1]
        };
        let shape = [ba, groups, k, conv2d::CO_GROUP];
        let per_item = (groups * k * conv2d::CO_GROUP) as u64;
        let b_groups = TensorId(self.tensors.len());
        let copy = (
            shape,
            Strided {
                buf: Buf::Tensor(b.0),
                offset: 0,
                stride: src_stride,
            },
            Strided {
                buf: Buf::Tensor(b_groups.0),
                offset: 0,
                stride: contiguous_strides(shape),
            },
        );
        self.add_node(
            &format!("{label}:b_groups"),
            Op::Copies(vec![copy]),
            vec![b],
            vec![ba * per_item as usize],
            0,
        )?;
        let geometry = ConvGeometry::rows(ba, k, m, n);
        let channel = self.add_const(vec![0.0; n]);
        let op = Op::Conv {
            geometry,
            weights: Buf::Tensor(b_groups.0),
            weights_batch: per_item,
            channel,
            activation: Activation::Identity,
            combine: None,
        };
        let out_shape = if self.shape(a).len() == 2 {
            vec![m, n]
        } else {
            vec![ba, m, n]
        };
        let product = self.add_node(
            &format!("{label}:product"),
            op,
            vec![a_t, b_groups],
            out_shape.clone(),
            geometry.flops(),
        )?;
        // alpha as a one-channel affine map over the result.
        let view = self.reshape(
            &format!("{label}:product_view"),
            product,
            &[1, 1, ba * m, n],
        )?;
        let scaled = self.channel_affine(&format!("{label}:scaled"), view, &[alpha], &[0.0])?;
        self.reshape(label, scaled, &out_shape)
    }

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
        let w_hh = self.add_const(crate::kernels::lstm::recurrent_weights(layer.weight_hh, h));
        let op = Op::LstmRecurrence {
            steps,
            hidden: h,
            w_hh,
        };
        let flops = 2 * 2 * (steps * 4 * h * h) as u64;
        let out = self.add_node(label, op, vec![gates], vec![steps, 2 * h], flops)?;
        self.nodes.last_mut().expect("just added").scratch = crate::kernels::lstm::cell_elems(h);
        Ok(out)
    }

    /// `F.grid_sample` (bilinear, zeros padding, align_corners=True) of `map`
    /// `[1, C, H, W]` at `points`: `[N, 2]` (u, v) in [-1, 1], or with `vertices`
    /// `[N, 3]` vertices projected as Deep3DLayout's vertex pooling. Gives `[N, C]`.
    pub fn grid_sample(
        &mut self,
        label: &str,
        map: TensorId,
        points: TensorId,
        vertices: bool,
    ) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, map)?;
        let per_point = if vertices { 3 } else { 2 };
        let count = match *self.shape(points) {
            [count, k] if k == per_point => count,
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("points must be [N, {per_point}], got {s:?}"),
                ));
            }
        };
        if n != 1 {
            return Err(Error::shape(label, "grid_sample samples one map (batch 1)"));
        }
        let geometry = GridSampleGeometry {
            channels: c,
            h,
            w,
            points: count,
            vertices,
        };
        let op = Op::GridSample {
            geometry,
            points: Buf::Tensor(points.0),
        };
        self.add_node(label, op, vec![map, points], vec![count, c], 0)
    }

    /// Sparse row sums `[rows, C]`: `base` (if any) plus, for each row, the weighted sum
    /// of the `src` rows the table lists (graph-convolution neighbours, subdivision).
    pub fn gather_rows(
        &mut self,
        label: &str,
        src: TensorId,
        base: Option<TensorId>,
        rows: &SparseRows,
    ) -> Result<TensorId> {
        let [src_rows, cols] = match *self.shape(src) {
            [r, c] => [r, c],
            ref s => {
                return Err(Error::shape(
                    label,
                    format!("gather_rows takes [rows, C], got {s:?}"),
                ));
            }
        };
        let n = rows.rows();
        if rows.sources.iter().any(|&s| s as usize >= src_rows)
            || rows.weights.len() != rows.sources.len()
        {
            return Err(Error::shape(
                label,
                format!("the table refers past the {src_rows} source rows"),
            ));
        }
        if let Some(b) = base
            && self.shape(b) != [n, cols]
        {
            return Err(Error::shape(label, format!("base must be [{n}, {cols}]")));
        }
        let geometry = GatherGeometry {
            rows: n,
            cols,
            entries: rows.sources.len(),
            src_rows,
        };
        let table = self.add_const(mesh::table_bits(rows));
        let weights = self.add_const(rows.weights.clone());
        let mut inputs = vec![src];
        inputs.extend(base);
        let op = Op::GatherRows {
            geometry,
            base: base.map(|b| Buf::Tensor(b.0)),
            table,
            weights,
        };
        let flops = 2 * (rows.sources.len() * cols) as u64;
        self.add_node(label, op, inputs, vec![n, cols], flops)
    }

    /// A view with another shape of the same elements (no copy).
    pub fn reshape(&mut self, label: &str, x: TensorId, shape: &[usize]) -> Result<TensorId> {
        let n: usize = shape.iter().product();
        if n != self.tensors[x.0].len() {
            return Err(Error::shape(
                label,
                format!("cannot view {:?} as {shape:?}", self.shape(x)),
            ));
        }
        let root = self.tensors[x.0].alias_of.unwrap_or(x);
        self.add_tensor(label, shape.to_vec(), Some(root))
    }

    /// `x.permute(perm)` made contiguous (up to 4 axes).
    pub fn permute(&mut self, label: &str, x: TensorId, perm: &[usize]) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let rank = shape.len();
        let mut seen = vec![false; rank];
        if rank > 4
            || perm.len() != rank
            || perm
                .iter()
                .any(|&p| p >= rank || std::mem::replace(&mut seen[p], true))
        {
            return Err(Error::shape(
                label,
                format!("{perm:?} is not a permutation of {rank} axes"),
            ));
        }
        let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
        let src_strides = contiguous_strides(pad4(&shape));
        let off = 4 - rank;
        // Output axis i reads input axis perm[i].
        let mut stride = [0u64; 4];
        for (i, &p) in perm.iter().enumerate() {
            stride[off + i] = src_strides[off + p];
        }
        let copy_shape = pad4(&out_shape);
        let src = Strided {
            buf: Buf::Tensor(x.0),
            offset: 0,
            stride,
        };
        let out = TensorId(self.tensors.len());
        let dst = Strided {
            buf: Buf::Tensor(out.0),
            offset: 0,
            stride: contiguous_strides(copy_shape),
        };
        self.add_node(
            label,
            Op::Copies(vec![(copy_shape, src, dst)]),
            vec![x],
            out_shape,
            0,
        )
    }

    /// `x` `[N, C, H, W]` padded circularly by `p` columns on each side (its last `p`
    /// columns prepended, its first `p` appended): `[N, C, H, W + 2p]`.
    pub fn wrap_columns(&mut self, label: &str, x: TensorId, p: usize) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        if p > w {
            return Err(Error::shape(
                label,
                format!("circular padding of {p} needs a larger width than {w}"),
            ));
        }
        let out = TensorId(self.tensors.len());
        let (src_strides, dst_strides) = (
            contiguous_strides([n, c, h, w]),
            contiguous_strides([n, c, h, w + 2 * p]),
        );
        // (columns, first source column, first destination column)
        let copies = [(p, w - p, 0), (w, 0, p), (p, 0, p + w)]
            .into_iter()
            .map(|(cols, from, to)| {
                let src = Strided {
                    buf: Buf::Tensor(x.0),
                    offset: from as u64,
                    stride: src_strides,
                };
                let dst = Strided {
                    buf: Buf::Tensor(out.0),
                    offset: to as u64,
                    stride: dst_strides,
                };
                ([n, c, h, cols], src, dst)
            })
            .collect();
        self.add_node(
            label,
            Op::Copies(copies),
            vec![x],
            vec![n, c, h, w + 2 * p],
            0,
        )
    }

    /// `torch.cat(xs, axis)`.
    pub fn concat(&mut self, label: &str, xs: &[TensorId], axis: usize) -> Result<TensorId> {
        let Some(&first) = xs.first() else {
            return Err(Error::shape(label, "concat of nothing"));
        };
        let base = self.shape(first).to_vec();
        let rank = base.len();
        if axis >= rank || rank > 4 {
            return Err(Error::shape(
                label,
                format!("axis {axis} of a rank-{rank} tensor"),
            ));
        }
        let mut out_shape = base.clone();
        out_shape[axis] = 0;
        for &x in xs {
            let s = self.shape(x);
            if s.len() != rank || (0..rank).any(|k| k != axis && s[k] != base[k]) {
                return Err(Error::shape(
                    label,
                    format!("cannot concatenate {:?} with {base:?} along {axis}", s),
                ));
            }
            out_shape[axis] += s[axis];
        }
        let out = TensorId(self.tensors.len());
        let dst_strides = contiguous_strides(pad4(&out_shape));
        let ax = 4 - rank + axis;
        let mut copies = Vec::new();
        let mut at = 0u64;
        for &x in xs {
            let s = pad4(self.shape(x));
            let src = Strided {
                buf: Buf::Tensor(x.0),
                offset: 0,
                stride: contiguous_strides(s),
            };
            let dst = Strided {
                buf: Buf::Tensor(out.0),
                offset: at * dst_strides[ax],
                stride: dst_strides,
            };
            copies.push((s, src, dst));
            at += s[ax] as u64;
        }
        self.add_node(label, Op::Copies(copies), xs.to_vec(), out_shape, 0)
    }

    /// `x.narrow(axis, start, len)` made contiguous.
    pub fn slice(
        &mut self,
        label: &str,
        x: TensorId,
        axis: usize,
        start: usize,
        len: usize,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let rank = shape.len();
        if axis >= rank || rank > 4 || len == 0 || start + len > shape[axis] {
            return Err(Error::shape(
                label,
                format!("slice {start}..{} of axis {axis} of {shape:?}", start + len),
            ));
        }
        let mut out_shape = shape.clone();
        out_shape[axis] = len;
        let src_strides = contiguous_strides(pad4(&shape));
        let ax = 4 - rank + axis;
        let copy_shape = pad4(&out_shape);
        let src = Strided {
            buf: Buf::Tensor(x.0),
            offset: start as u64 * src_strides[ax],
            stride: src_strides,
        };
        let out = TensorId(self.tensors.len());
        let dst = Strided {
            buf: Buf::Tensor(out.0),
            offset: 0,
            stride: contiguous_strides(copy_shape),
        };
        self.add_node(
            label,
            Op::Copies(vec![(copy_shape, src, dst)]),
            vec![x],
            out_shape,
            0,
        )
    }

    /// Checks that a run's input has the shape its graph input was declared with.
    pub(crate) fn check_input(&self, id: TensorId, data: &HostTensor) -> Result<()> {
        let info = &self.tensors[id.0];
        if data.shape != info.shape {
            return Err(Error::Input {
                name: info.name.clone(),
                message: format!(
                    "has shape {:?}, the graph was built for {:?}",
                    data.shape, info.shape
                ),
            });
        }
        Ok(())
    }
}

/// Left-pads a shape of rank <= 4 with ones.
fn pad4(shape: &[usize]) -> [usize; 4] {
    let mut s = [1; 4];
    s[4 - shape.len()..].copy_from_slice(shape);
    s
}

/// `W' = W * g`, `b' = (b - mean) * g + beta`, `g = weight / sqrt(var + eps)`.
fn fold_batch_norm(
    label: &str,
    weight: &[f32],
    bias: Option<&[f32]>,
    bn: Option<&BatchNorm>,
    cout: usize,
) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
    if bias.is_some_and(|b| b.len() != cout) {
        return Err(Error::shape(label, format!("bias must have {cout} values")));
    }
    let Some(bn) = bn else {
        return Ok((weight.to_vec(), bias.map(<[f32]>::to_vec)));
    };
    if [bn.weight, bn.bias, bn.running_mean, bn.running_var]
        .iter()
        .any(|v| v.len() != cout)
    {
        return Err(Error::shape(
            label,
            format!("batch norm must have {cout} values per parameter"),
        ));
    }
    let per_co = weight.len() / cout;
    let mut w = weight.to_vec();
    let mut b = vec![0.0; cout];
    for co in 0..cout {
        // In f64 so that folding adds no error of its own.
        let g =
            f64::from(bn.weight[co]) / (f64::from(bn.running_var[co]) + f64::from(bn.eps)).sqrt();
        for v in &mut w[co * per_co..(co + 1) * per_co] {
            *v = (f64::from(*v) * g) as f32;
        }
        let b0 = bias.map_or(0.0, |b| f64::from(b[co]));
        b[co] = ((b0 - f64::from(bn.running_mean[co])) * g + f64::from(bn.bias[co])) as f32;
    }
    Ok((w, Some(b)))
}
