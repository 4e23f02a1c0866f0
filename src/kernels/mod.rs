//! The kernel library: one module per WGSL shader in `shaders/`. Each module mirrors
//! its shader's `Params` struct field by field (`#[repr(C)]`, `Pod`) and turns one
//! graph operation into [`Pass`]es: dispatches over bound windows of its tensors, so
//! that tensors larger than one storage binding are processed in several passes.

pub(crate) mod conv2d;
pub(crate) mod copy;
pub(crate) mod elementwise;
pub(crate) mod lstm;
pub mod mesh;
pub(crate) mod pool;
pub(crate) mod reduce_rows;
pub(crate) mod resize;
pub(crate) mod rotate;

use crate::error::{Error, Result};

/// One WGSL compute shader (entry point `main`, shared prelude `common.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Conv2d,
    DepthwiseConv2d,
    MaxPool2d,
    Resize,
    Elementwise,
    ReduceRows,
    Copy,
    LstmStep,
    GridSample,
    GatherRows,
    RotateEquirect,
}

const COMMON: &str = include_str!("../../shaders/common.wgsl");
const VEC4_LOADS: &str = include_str!("../../shaders/vec4_loads.wgsl");
const CONV2D_SUBGROUP: &str = include_str!("../../shaders/conv2d_subgroup.wgsl");
const CONV2D_WITHOUT_SUBGROUPS: &str = include_str!("../../shaders/conv2d_without_subgroups.wgsl");
const BROADCAST8: &str = include_str!("../../shaders/broadcast8.wgsl");
const LSTM_STEP_SUBGROUP: &str = include_str!("../../shaders/lstm_step_subgroup.wgsl");
const LSTM_STEP_WITHOUT_SUBGROUPS: &str =
    include_str!("../../shaders/lstm_step_without_subgroups.wgsl");

impl Kernel {
    pub const ALL: [Kernel; 11] = [
        Kernel::Conv2d,
        Kernel::DepthwiseConv2d,
        Kernel::MaxPool2d,
        Kernel::Resize,
        Kernel::Elementwise,
        Kernel::ReduceRows,
        Kernel::Copy,
        Kernel::LstmStep,
        Kernel::GridSample,
        Kernel::GatherRows,
        Kernel::RotateEquirect,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Conv2d => "conv2d",
            Kernel::DepthwiseConv2d => "depthwise_conv2d",
            Kernel::MaxPool2d => "maxpool2d",
            Kernel::Resize => "resize",
            Kernel::Elementwise => "elementwise",
            Kernel::ReduceRows => "reduce_rows",
            Kernel::Copy => "copy",
            Kernel::LstmStep => "lstm_step",
            Kernel::GridSample => "grid_sample",
            Kernel::GatherRows => "gather_rows",
            Kernel::RotateEquirect => "rotate_equirect",
        }
    }

    fn body(self) -> &'static str {
        match self {
            Kernel::Conv2d => include_str!("../../shaders/conv2d.wgsl"),
            Kernel::DepthwiseConv2d => include_str!("../../shaders/depthwise_conv2d.wgsl"),
            Kernel::MaxPool2d => include_str!("../../shaders/maxpool2d.wgsl"),
            Kernel::Resize => include_str!("../../shaders/resize.wgsl"),
            Kernel::Elementwise => include_str!("../../shaders/elementwise.wgsl"),
            Kernel::ReduceRows => include_str!("../../shaders/reduce_rows.wgsl"),
            Kernel::Copy => include_str!("../../shaders/copy.wgsl"),
            Kernel::LstmStep => include_str!("../../shaders/lstm_step.wgsl"),
            Kernel::GridSample => include_str!("../../shaders/grid_sample.wgsl"),
            Kernel::GatherRows => include_str!("../../shaders/gather_rows.wgsl"),
            Kernel::RotateEquirect => include_str!("../../shaders/rotate_equirect.wgsl"),
        }
    }

    /// The full WGSL text: the shared preludes, then the kernel. `subgroups` picks the
    /// variant for devices with subgroup operations on subgroups of at least 8 lanes.
    pub fn source(self, subgroups: bool) -> String {
        let preludes: &[&str] = match (self, subgroups) {
            (Kernel::Conv2d, true) => &[VEC4_LOADS, BROADCAST8, CONV2D_SUBGROUP],
            (Kernel::Conv2d, false) => &[VEC4_LOADS, CONV2D_WITHOUT_SUBGROUPS],
            (Kernel::DepthwiseConv2d, _) => &[VEC4_LOADS],
            (Kernel::LstmStep, true) => &[BROADCAST8, LSTM_STEP_SUBGROUP],
            (Kernel::LstmStep, false) => &[LSTM_STEP_WITHOUT_SUBGROUPS],
            _ => &[],
        };
        format!("{COMMON}\n{}\n{}", preludes.join("\n"), self.body())
    }

    pub(crate) fn create_pipeline(
        self,
        device: &wgpu::Device,
        subgroups: bool,
    ) -> wgpu::ComputePipeline {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(self.name()),
            source: wgpu::ShaderSource::Wgsl(self.source(subgroups).into()),
        });
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(self.name()),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        })
    }
}

/// Padding mode of one axis, as PyTorch names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PadMode {
    /// Zeros for convolutions; "outside" (-inf) for max pooling.
    #[default]
    Zeros,
    /// Wrap around: index -1 reads the last element.
    Circular,
    /// Mirror without repeating the edge: index -1 reads index 1.
    Reflect,
}

impl PadMode {
    pub(crate) fn code(self) -> u32 {
        match self {
            PadMode::Zeros => 0,
            PadMode::Circular => 1,
            PadMode::Reflect => 2,
        }
    }
}

/// A sliding window over the two spatial axes (H, W): convolution or pooling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Window2d {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    /// Padding on both sides of each axis.
    pub pad: [usize; 2],
    pub mode: [PadMode; 2],
}

/// Mirror of `Window` in shaders/common.wgsl, the first member of the Params of the
/// kernels that slide one.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct WindowParams {
    k_h: u32,
    k_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: i32,
    pad_w: i32,
    mode_h: u32,
    mode_w: u32,
}

impl Window2d {
    pub fn params(&self) -> WindowParams {
        WindowParams {
            k_h: self.kernel[0] as u32,
            k_w: self.kernel[1] as u32,
            stride_h: self.stride[0] as u32,
            stride_w: self.stride[1] as u32,
            pad_h: self.pad[0] as i32,
            pad_w: self.pad[1] as i32,
            mode_h: self.mode[0].code(),
            mode_w: self.mode[1].code(),
        }
    }

    pub fn taps(&self) -> usize {
        self.kernel[0] * self.kernel[1]
    }
}

/// Activation fused into a kernel's epilogue.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Activation {
    #[default]
    Identity,
    Relu,
    /// PReLU with one slope per channel, or one slope shared by all channels.
    Prelu(Vec<f32>),
    Elu {
        alpha: f32,
    },
    Sigmoid,
    Tanh,
}

impl Activation {
    pub(crate) fn code(&self) -> u32 {
        match self {
            Activation::Identity => 0,
            Activation::Relu => 1,
            Activation::Prelu(_) => 2,
            Activation::Elu { .. } => 3,
            Activation::Sigmoid => 4,
            Activation::Tanh => 5,
        }
    }

    pub(crate) fn elu_alpha(&self) -> f32 {
        match self {
            Activation::Elu { alpha } => *alpha,
            _ => 1.0,
        }
    }

    /// Per-channel PReLU slopes expanded to `channels` (a shared slope is repeated).
    pub(crate) fn slopes(&self, channels: usize, node: &str) -> Result<Vec<f32>> {
        match self {
            Activation::Prelu(a) if a.len() == 1 => Ok(vec![a[0]; channels]),
            Activation::Prelu(a) if a.len() == channels => Ok(a.clone()),
            Activation::Prelu(a) => Err(Error::shape(
                node,
                format!("PReLU has {} slopes for {channels} channels", a.len()),
            )),
            _ => Ok(Vec::new()),
        }
    }
}

/// Where a binding's bytes live; resolved to buffers when the graph is compiled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Buf {
    /// A graph tensor (input, intermediate or output).
    Tensor(usize),
    /// A constant (weights) uploaded once.
    Const(usize),
    /// The private working memory of the node with this index (not shared).
    Scratch(usize),
    /// A placeholder for a binding the kernel does not read in this configuration.
    Dummy,
}

/// A byte range of a buffer bound to one storage slot.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Binding {
    pub buf: Buf,
    pub offset: u64,
    pub size: u64,
}

/// One unit of recorded GPU work.
#[derive(Clone, Debug)]
pub(crate) enum Pass {
    Dispatch {
        kernel: Kernel,
        params: Vec<u8>,
        /// Storage bindings 1.. in order (binding 0 is the params uniform).
        bindings: Vec<Binding>,
        workgroups: [u32; 3],
    },
    /// A plain buffer copy (no binding-size limit).
    Copy {
        src: Buf,
        src_offset: u64,
        dst: Buf,
        dst_offset: u64,
        size: u64,
    },
}

/// The device facts that pass planning depends on.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Limits {
    pub max_binding: u64,
    pub alignment: u64,
}

impl Limits {
    /// Most f32 elements a window starting anywhere can hold after alignment.
    pub fn window_elems(&self) -> u64 {
        (self.max_binding - self.alignment) / 4
    }

    /// Binds elements `start .. start + len` of `buf`; returns the binding and the
    /// element index of `start` inside it.
    pub fn window(&self, buf: Buf, start: u64, len: u64) -> (Binding, u32) {
        let start_bytes = start * 4;
        let offset = start_bytes / self.alignment * self.alignment;
        let size = (start_bytes + len.max(1) * 4 - offset).next_multiple_of(16);
        (
            Binding { buf, offset, size },
            ((start_bytes - offset) / 4) as u32,
        )
    }
}

/// A binding of the whole of a small buffer (weights, per-channel values).
pub(crate) fn whole(buf: Buf, elems: usize) -> Binding {
    Binding {
        buf,
        offset: 0,
        size: ((elems.max(1) * 4) as u64).next_multiple_of(16),
    }
}

pub(crate) const DUMMY: Binding = Binding {
    buf: Buf::Dummy,
    offset: 0,
    size: 16,
};

/// Spreads `groups` workgroups over x and y (65535 per dimension).
pub(crate) fn spread(groups: u64, node: &str) -> Result<[u32; 2]> {
    const MAX: u64 = 65535;
    let x = groups.clamp(1, MAX);
    let y = groups.div_ceil(x);
    if y > MAX {
        return Err(Error::shape(
            node,
            format!("{groups} workgroups exceed one dispatch"),
        ));
    }
    Ok([x as u32, y as u32])
}

/// Number of items per window so that `per_item` elements each fit one binding.
pub(crate) fn items_per_window(
    limits: &Limits,
    per_item: u64,
    node: &str,
    what: &'static str,
) -> Result<u64> {
    let n = limits.window_elems() / per_item.max(1);
    if n == 0 {
        return Err(Error::TooLarge {
            tensor: node.to_string(),
            bytes: per_item * 4,
            limit: limits.max_binding,
            why: what,
        });
    }
    Ok(n)
}

pub(crate) fn dispatch(
    kernel: Kernel,
    params: &impl bytemuck::Pod,
    bindings: Vec<Binding>,
    workgroups: [u32; 3],
) -> Pass {
    Pass::Dispatch {
        kernel,
        params: bytemuck::bytes_of(params).to_vec(),
        bindings,
        workgroups,
    }
}

/// A window of whole channel planes shared by a per-channel kernel's input and output.
pub(crate) struct PlaneWindow {
    pub input: Binding,
    pub in_base: u32,
    pub output: Binding,
    pub out_base: u32,
    /// First channel of the window (within its batch item) and the channel count.
    pub first: u64,
    pub channels: u64,
    /// The same range in a tensor shaped like the output (a residual), if asked.
    pub like_output: Option<(Binding, u32)>,
}

/// Splits `batch x channels` planes into windows that fit one binding each.
pub(crate) fn plane_windows(
    limits: &Limits,
    node: &str,
    (input, output, like_output): (Buf, Buf, Option<Buf>),
    batch: usize,
    channels: usize,
    in_plane: usize,
    out_plane: usize,
) -> Result<Vec<PlaneWindow>> {
    let (c, ip, op) = (channels as u64, in_plane as u64, out_plane as u64);
    let step = items_per_window(
        limits,
        ip.max(op),
        node,
        "one channel plane must fit a binding",
    )?;
    let mut windows = Vec::new();
    for b in 0..batch as u64 {
        for first in (0..c).step_by(step as usize) {
            let n = step.min(c - first);
            let (ib, in_base) = limits.window(input, (b * c + first) * ip, n * ip);
            let (ob, out_base) = limits.window(output, (b * c + first) * op, n * op);
            windows.push(PlaneWindow {
                input: ib,
                in_base,
                output: ob,
                out_base,
                first,
                channels: n,
                like_output: like_output.map(|r| limits.window(r, (b * c + first) * op, n * op)),
            });
        }
    }
    Ok(windows)
}

/// The passes of a kernel that maps each `in_plane`-element channel plane of `input`
/// to an `out_plane`-element plane of `output`, one lane per output element, one
/// channel per workgroup row: one dispatch per window of planes, `params` per window.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plane_passes<P: bytemuck::Pod>(
    limits: &Limits,
    node: &str,
    kernel: Kernel,
    (input, output): (Buf, Buf),
    batch: usize,
    channels: usize,
    (in_plane, out_plane): (usize, usize),
    params: impl Fn(&PlaneWindow) -> P,
) -> Result<Vec<Pass>> {
    let [wx, wy] = spread((out_plane as u64).div_ceil(64), node)?;
    let windows = plane_windows(
        limits,
        node,
        (input, output, None),
        batch,
        channels,
        in_plane,
        out_plane,
    )?;
    Ok(windows
        .iter()
        .map(|win| {
            dispatch(
                kernel,
                &params(win),
                vec![win.input, win.output],
                [wx, wy, win.channels as u32],
            )
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::Kernel;

    /// Every shader, in each variant, parses and validates with naga, the compiler
    /// wgpu itself uses.
    #[test]
    fn every_shader_validates() {
        for kernel in Kernel::ALL {
            for subgroups in [false, true] {
                let source = kernel.source(subgroups);
                let module = naga::front::wgsl::parse_str(&source)
                    .unwrap_or_else(|e| panic!("{}: {}", kernel.name(), e.emit_to_string(&source)));
                let capabilities = if subgroups {
                    naga::valid::Capabilities::SUBGROUP
                } else {
                    naga::valid::Capabilities::empty()
                };
                naga::valid::Validator::new(naga::valid::ValidationFlags::all(), capabilities)
                    .subgroup_stages(naga::valid::ShaderStages::COMPUTE)
                    .subgroup_operations(naga::valid::SubgroupOperationSet::all())
                    .validate(&module)
                    .unwrap_or_else(|e| {
                        panic!("{} (subgroups: {subgroups}): {e:?}", kernel.name())
                    });
            }
        }
    }
}
