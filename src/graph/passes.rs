//! What a node becomes on a device: [`Pass`]es, each a dispatch of one shader over
//! bound windows of its tensors (so that tensors larger than one storage binding are
//! processed in several passes) or a plain buffer copy; and the window arithmetic the
//! kernels plan them with.

use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};

/// Where a binding's bytes live; resolved to buffers when the graph is compiled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Buf {
    /// A graph tensor (input, intermediate or output).
    Tensor(usize),
    /// A constant (weights) uploaded once.
    Const(usize),
    /// The same constant read as rgba32float texels, [`TEXELS_PER_ROW`] a row, through
    /// `shaders/texels.wgsl`: a texel fetch gathers for all of a CPU driver's SIMD lanes
    /// at once, where a storage load loops over them (llvmpipe: about 6x the bytes per
    /// second). Bound as a sampled texture, uploaded as one for every constant a pass
    /// binds so; the constant's storage buffer is then made only where something else
    /// reads it as one.
    Texels(usize),
    /// Working memory private to the node being run: one buffer, which every node
    /// that needs it uses in turn, sized for the largest need (`Op::scratch`).
    Scratch,
    /// Texels private to the node being run, laid out as [`Buf::Texels`]: a texture per
    /// role, which the nodes that copy a tensor into it (`copy::to_texels`) use in
    /// turn, sized for the largest (a binding's `size`: the bytes it holds).
    ScratchTexels(TexelScratch),
    /// A placeholder for a binding the kernel does not read in this configuration.
    Dummy,
    /// A slot the shader does not declare (a kernel on another's bindings that needs
    /// fewer): nothing is bound there.
    Unbound,
}

/// What a node copies into texels ([`Buf::ScratchTexels`]): a convolution may read
/// both its input and its weights so.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TexelScratch {
    Input,
    Weights,
}

impl TexelScratch {
    pub(crate) const ALL: [TexelScratch; 2] = [TexelScratch::Input, TexelScratch::Weights];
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
        shader: &'static Shader,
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

/// Texels per row of a constant read as a texture ([`Buf::Texels`]): within the
/// 2048 that every device's 2-D textures reach; mirrored by `shaders/texels.wgsl`.
pub(crate) const TEXELS_PER_ROW: u64 = 1024;

/// The device facts that pass planning depends on.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Limits {
    pub max_binding: u64,
    pub alignment: u64,
    /// Rows of the largest 2-D texture ([`Buf::Texels`] holds `TEXELS_PER_ROW` x 4 floats
    /// a row).
    pub max_texture_rows: u64,
    /// Which kernels plan the heavy ops.
    pub tier: Tier,
    /// Whether kernels may unpack halves held two a float ([`crate::Gpu::halves`]).
    pub halves: bool,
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

/// Binds the constant `buf` (`elems` floats) as texels ([`Buf::Texels`]), or says
/// that the device's textures cannot hold it.
pub(crate) fn texels(limits: &Limits, buf: Buf, elems: u64, node: &str) -> Result<Binding> {
    let Buf::Const(c) = buf else {
        unreachable!("only constants are read as texels")
    };
    let rows = texel_rows(elems);
    if rows > limits.max_texture_rows {
        return Err(Error::TooLarge {
            tensor: node.to_string(),
            bytes: elems * 4,
            limit: limits.max_texture_rows * TEXELS_PER_ROW * 16,
            why: "the weights this kernel reads as a texture must fit the device's largest 2-D texture",
        });
    }
    Ok(Binding {
        buf: Buf::Texels(c),
        offset: 0,
        size: 0,
    })
}

/// Rows of the texture holding `elems` floats as texels.
pub(crate) fn texel_rows(elems: u64) -> u64 {
    elems.div_ceil(4 * TEXELS_PER_ROW).max(1)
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

pub(crate) const UNBOUND: Binding = Binding {
    buf: Buf::Unbound,
    offset: 0,
    size: 0,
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
    shader: &'static Shader,
    params: &impl bytemuck::Pod,
    bindings: Vec<Binding>,
    workgroups: [u32; 3],
) -> Pass {
    Pass::Dispatch {
        shader,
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
/// to an `out_plane`-element plane of `output`, `lanes_per_plane` lanes per plane (one
/// per output element, or per run of them), one channel per workgroup row: one
/// dispatch per window of planes, `params` per window.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plane_passes<P: bytemuck::Pod>(
    limits: &Limits,
    node: &str,
    shader: &'static Shader,
    (input, output): (Buf, Buf),
    batch: usize,
    channels: usize,
    (in_plane, out_plane): (usize, usize),
    lanes_per_plane: usize,
    params: impl Fn(&PlaneWindow) -> P,
) -> Result<Vec<Pass>> {
    let [wx, wy] = spread((lanes_per_plane as u64).div_ceil(64), node)?;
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
                shader,
                &params(win),
                vec![win.input, win.output],
                [wx, wy, win.channels as u32],
            )
        })
        .collect())
}
