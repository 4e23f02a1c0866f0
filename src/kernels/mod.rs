//! The ops: one module per op beside its shader in `shaders/`. Each module adds the
//! op's builder methods to [`Graph`](crate::graph::Graph) (its shape rules and how it
//! lowers to nodes), mirrors its shader's `Params` struct field by field
//! (`#[repr(C)]`, `Pod`) and plans each node's passes: dispatches over bound windows
//! of its tensors, so that tensors larger than one storage binding are processed in
//! several passes. A new op is one module, one shader and one line in [`SHADERS`].

pub(crate) mod ceiling;
pub mod conv2d;
pub(crate) mod copy;
pub(crate) mod elementwise;
pub mod lstm;
pub(crate) mod matmul;
pub(crate) mod mesh;
pub(crate) mod pool;
pub(crate) mod reduce_rows;
pub mod resize;
pub(crate) mod rotate;

use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
pub use matmul::Major;

const COMMON: &str = include_str!("../../shaders/common.wgsl");
pub(crate) const VEC4_LOADS: &str = include_str!("../../shaders/vec4_loads.wgsl");
/// The main input `src` as a storage buffer, for [`VEC4_LOADS`].
pub(crate) const INPUT_BUFFER: &str = include_str!("../../shaders/input_buffer.wgsl");
pub(crate) const BROADCAST8: &str = include_str!("../../shaders/broadcast8.wgsl");
pub(crate) const TEXELS: &str = include_str!("../../shaders/texels.wgsl");

/// Every shader the kernels dispatch: the one table of them.
pub const SHADERS: [&Shader; 28] = [
    &conv2d::CONV2D,
    &conv2d::CONV2D_TEXELS,
    &conv2d::CONV2D_X2,
    &conv2d::CONV2D_X2_TEXELS,
    &conv2d::CONV2D_X4,
    &conv2d::CONV2D_X4_TEXELS,
    &conv2d::CONV2D_NARROW_TEXELS,
    &conv2d::CONV2D_TILED,
    &conv2d::CONV2D_SPLIT_SUM,
    &conv2d::DEPTHWISE_CONV2D,
    &conv2d::DEPTHWISE_CONV2D_STRIPS,
    &conv2d::DEPTHWISE_CONV2D_TILED,
    &pool::MAXPOOL2D,
    &pool::MAXPOOL2D_RUNS,
    &resize::RESIZE,
    &elementwise::ELEMENTWISE,
    &elementwise::ELEMENTWISE_IN_PLACE,
    &reduce_rows::REDUCE_ROWS,
    &copy::COPY,
    &copy::TO_TEXELS,
    &lstm::LSTM_STEP,
    &lstm::LSTM_STEP_HALVES,
    &lstm::LSTM_STEP_TILED,
    &mesh::GRID_SAMPLE,
    &mesh::GATHER_ROWS,
    &mesh::GATHER_ROWS_VEC4,
    &rotate::ROTATE_EQUIRECT,
    &ceiling::CEILING,
];

/// Every pipeline variant the kernels of `tier` compile, as `(name, WGSL)`: each of its
/// shaders as a device without usable subgroups compiles it (`{shader}`) and, where
/// that differs, as one with them (`{shader}.subgroups`).
pub fn variants(tier: Tier) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for shader in SHADERS.iter().filter(|s| s.tiers.contains(&tier)) {
        let plain = (shader.source)(false);
        let with_subgroups = (shader.source)(true);
        if with_subgroups != plain {
            out.push((format!("{}.subgroups", shader.name), with_subgroups));
        }
        out.push((shader.name.to_string(), plain));
    }
    out
}

/// A shader's full WGSL text: the shared prelude `common.wgsl`, then `preludes`, then
/// the kernel's own `body`.
pub(crate) fn wgsl(preludes: &[&str], body: &str) -> String {
    format!("{COMMON}\n{}\n{body}", preludes.join("\n"))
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
    /// Padding before the first row / column of each axis (the shaders' offset).
    pub pad: [usize; 2],
    /// Padding after the last row / column: `pad`, or one more where TensorFlow's SAME
    /// padding puts the odd one there.
    pub pad_end: [usize; 2],
    pub mode: [PadMode; 2],
}

/// Output size of `window` sliding over `[h, w]`: a clear error when the padding
/// does not fit its mode (reflect needs pad < size, circular pad <= size) or the
/// window does not fit the padded input.
pub(crate) fn slide(label: &str, [h, w]: [usize; 2], window: &Window2d) -> Result<[usize; 2]> {
    let mut out = [0; 2];
    for (axis, size) in [h, w].into_iter().enumerate() {
        let (k, s) = (window.kernel[axis], window.stride[axis]);
        let (p, p_end) = (window.pad[axis], window.pad_end[axis]);
        let mode = window.mode[axis];
        let fits = match mode {
            PadMode::Zeros => true,
            PadMode::Circular => p.max(p_end) <= size,
            PadMode::Reflect => p.max(p_end) < size,
        };
        let name = ["height", "width"][axis];
        if !fits {
            return Err(Error::shape(
                label,
                format!(
                    "{mode:?} padding of {} needs a larger {name} than {size}",
                    p.max(p_end)
                ),
            ));
        }
        out[axis] = (size + p + p_end)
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
    /// None: `x`.
    #[default]
    Identity,
    /// `max(x, 0)`.
    Relu,
    /// PReLU with one slope per channel, or one slope shared by all channels.
    Prelu(Vec<f32>),
    /// `x` above 0, else `alpha * (exp(x) - 1)`.
    Elu {
        /// The scale of the negative side (PyTorch's default: 1).
        alpha: f32,
    },
    /// `1 / (1 + exp(-x))`, in (0, 1).
    Sigmoid,
    /// `tanh(x)`, in (-1, 1).
    Tanh,
    /// `min(max(x, 0), 6)` (EfficientNet-Lite).
    Relu6,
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
            Activation::Relu6 => 6,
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

#[cfg(test)]
mod tests {
    use super::SHADERS;

    /// Every shader, in each variant, parses and validates with naga, the compiler
    /// wgpu itself uses.
    #[test]
    fn every_shader_validates() {
        for shader in SHADERS {
            for subgroups in [false, true] {
                let source = (shader.source)(subgroups);
                let module = naga::front::wgsl::parse_str(&source)
                    .unwrap_or_else(|e| panic!("{}: {}", shader.name, e.emit_to_string(&source)));
                // unpack2x16float: what the devices that run the halves variants grant.
                let halves = naga::valid::Capabilities::SHADER_FLOAT16_IN_FLOAT32;
                let capabilities = if subgroups {
                    naga::valid::Capabilities::SUBGROUP | halves
                } else {
                    halves
                };
                naga::valid::Validator::new(naga::valid::ValidationFlags::all(), capabilities)
                    .subgroup_stages(naga::valid::ShaderStages::COMPUTE)
                    .subgroup_operations(naga::valid::SubgroupOperationSet::all())
                    .validate(&module)
                    .unwrap_or_else(|e| panic!("{} (subgroups: {subgroups}): {e:?}", shader.name));
            }
        }
    }
}
