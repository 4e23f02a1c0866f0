//! The buffers a compiled graph owns: the memory plan's shared activation buffers, the
//! uploaded weights and the nodes' working memory, and what they add up to.

use std::collections::HashSet;

use super::Graph;
use super::memory::MemoryPlan;
use super::passes::{Buf, Limits, Pass, TEXELS_PER_ROW, TexelScratch, texel_rows};
use crate::error::{Error, Result};
use crate::gpu::Gpu;

/// What the memory plan decided.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MemoryReport {
    /// Bytes of the shared activation buffers: the peak the plan needs.
    pub activation_bytes: u64,
    /// Bytes every activation would take without sharing.
    pub unshared_bytes: u64,
    /// Bytes of weights and other constants.
    pub weight_bytes: u64,
    /// Bytes of the working memory the nodes use in turn (recurrent state, partial
    /// sums of split reductions).
    pub scratch_bytes: u64,
    /// Bytes of the textures the nodes copy tensors into in turn, to read them as
    /// texels (a convolution's input, a matrix product's runtime operand).
    pub texel_scratch_bytes: u64,
    /// Number of shared activation buffers.
    pub buffers: usize,
}

/// The buffers of a compiled graph: the plan's shared activation buffers, the
/// uploaded constants, the nodes' working memory.
pub(super) struct Buffers {
    slots: Vec<wgpu::Buffer>,
    /// Each constant as a buffer, where something binds it as one.
    constants: Vec<Option<wgpu::Buffer>>,
    /// Each constant as texels, where a pass reads it so ([`Buf::Texels`]).
    texels: Vec<Option<(wgpu::Texture, wgpu::TextureView)>>,
    scratch: Option<wgpu::Buffer>,
    /// The texels the nodes copy tensors into in turn ([`Buf::ScratchTexels`]), by
    /// [`TexelScratch`].
    scratch_texels: Vec<Option<(wgpu::Texture, wgpu::TextureView)>>,
    dummy: wgpu::Buffer,
    /// The buffer holding each tensor.
    pub(super) buffer_of: Vec<Option<wgpu::Buffer>>,
}

impl Buffers {
    /// Allocates the plan's buffers and uploads the graph's constants as the
    /// `planned` passes bind them.
    pub(super) fn allocate(
        gpu: &Gpu,
        graph: &Graph,
        plan: &MemoryPlan,
        limits: &Limits,
        planned: &[Vec<Pass>],
    ) -> Result<Self> {
        let device = gpu.device();
        let max_buffer = gpu.limits().max_buffer_size;
        if let Some(info) = graph
            .tensors
            .iter()
            .find(|t| t.len() as u64 * 4 > max_buffer)
        {
            return Err(Error::TooLarge {
                tensor: info.name.clone(),
                bytes: info.len() as u64 * 4,
                limit: max_buffer,
                why: "no buffer of the adapter can hold it",
            });
        }
        let storage = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::STORAGE | usage,
                mapped_at_creation: false,
            })
        };
        let copies = wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
        let slots: Vec<wgpu::Buffer> = plan
            .sizes
            .iter()
            .enumerate()
            .map(|(i, &size)| storage(&format!("activations {i}"), size, copies))
            .collect();
        // How the passes read each constant: as texels, as a buffer (bindings, copies,
        // constant tensors). One read as both is uploaded both ways, one read by no
        // pass on this device (another tier's form of the same weights) not at all.
        let (mut read_as_texels, mut read_as_buffer) = (HashSet::new(), HashSet::new());
        let mut scratch_texel_bytes = [0; TexelScratch::ALL.len()];
        let mut note = |buf: Buf| match buf {
            Buf::Texels(c) => {
                read_as_texels.insert(c);
            }
            Buf::Const(c) => {
                read_as_buffer.insert(c);
            }
            _ => {}
        };
        for pass in planned.iter().flatten() {
            match pass {
                Pass::Dispatch { bindings, .. } => {
                    for b in bindings {
                        note(b.buf);
                        if let Buf::ScratchTexels(role) = b.buf {
                            let bytes = &mut scratch_texel_bytes[role as usize];
                            *bytes = (*bytes).max(b.size);
                        }
                    }
                }
                Pass::Copy { src, dst, .. } => {
                    note(*src);
                    note(*dst);
                }
            }
        }
        read_as_buffer.extend(graph.tensors.iter().filter_map(|t| t.constant));
        let constants: Vec<Option<wgpu::Buffer>> = graph
            .constants
            .iter()
            .enumerate()
            .map(|(c, values)| {
                read_as_buffer.contains(&c).then(|| {
                    let mut bytes = bytemuck::cast_slice::<f32, u8>(values).to_vec();
                    bytes.resize(bytes.len().max(1).next_multiple_of(16), 0);
                    // COPY_SRC: constant tensors can be tapped.
                    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
                    uploaded(gpu, "weights", &bytes, usage)
                })
            })
            .collect();
        let constant_textures = graph
            .constants
            .iter()
            .enumerate()
            .map(|(c, values)| {
                read_as_texels
                    .contains(&c)
                    .then(|| constant_texels(gpu, values))
            })
            .collect();
        let scratch_texels = scratch_texel_bytes
            .iter()
            .map(|&bytes| {
                (bytes > 0).then(|| {
                    let usage = wgpu::TextureUsages::STORAGE_BINDING;
                    texels(gpu, "working texels", bytes / 4, usage)
                })
            })
            .collect();
        let scratch_elems = graph
            .nodes
            .iter()
            .map(|node| node.op.scratch(limits))
            .max()
            .unwrap_or(0);
        let scratch = (scratch_elems > 0).then(|| {
            let size = (scratch_elems as u64 * 4).next_multiple_of(16);
            storage("working memory", size, wgpu::BufferUsages::empty())
        });
        let buffer_of = graph
            .tensors
            .iter()
            .zip(&plan.slot_of)
            .map(|(info, slot)| {
                let root = info.alias_of.map_or(info, |r| &graph.tensors[r.0]);
                match root.constant {
                    Some(c) => constants[c].clone(),
                    None => slot.map(|s| slots[s].clone()),
                }
            })
            .collect();
        Ok(Self {
            slots,
            constants,
            texels: constant_textures,
            scratch,
            scratch_texels,
            dummy: storage("unused binding", 16, wgpu::BufferUsages::empty()),
            buffer_of,
        })
    }

    pub(super) fn resolve(&self, buf: Buf) -> wgpu::Buffer {
        match buf {
            Buf::Tensor(t) => self.buffer_of[t]
                .clone()
                .expect("every tensor has a buffer"),
            Buf::Const(c) => self.constants[c]
                .clone()
                .expect("a constant bound as a buffer is uploaded as one"),
            Buf::Scratch => self
                .scratch
                .clone()
                .expect("the node asked for scratch memory"),
            Buf::Dummy => self.dummy.clone(),
            Buf::Texels(_) | Buf::ScratchTexels(_) => {
                unreachable!("texels are bound as a texture")
            }
            Buf::Unbound => unreachable!("nothing is bound to an unbound slot"),
        }
    }

    /// The texture a [`Buf::Texels`] or [`Buf::ScratchTexels`] binding binds.
    pub(super) fn texels(&self, buf: Buf) -> wgpu::TextureView {
        let texture = match buf {
            Buf::Texels(c) => self.texels[c].as_ref(),
            Buf::ScratchTexels(role) => self.scratch_texels[role as usize].as_ref(),
            _ => unreachable!("only texels are bound as a texture"),
        };
        texture
            .map(|(_, view)| view.clone())
            .expect("texels bound by a pass are allocated")
    }

    pub(super) fn report(&self, graph: &Graph, plan: &MemoryPlan) -> MemoryReport {
        let unshared_bytes = graph
            .tensors
            .iter()
            .filter(|t| t.alias_of.is_none() && t.constant.is_none())
            .map(|t| t.len() as u64 * 4)
            .sum();
        MemoryReport {
            activation_bytes: self.slots.iter().map(wgpu::Buffer::size).sum(),
            unshared_bytes,
            weight_bytes: self
                .constants
                .iter()
                .flatten()
                .map(wgpu::Buffer::size)
                .sum::<u64>()
                + self.texels.iter().flatten().map(texel_bytes).sum::<u64>(),
            scratch_bytes: self.scratch.as_ref().map_or(0, wgpu::Buffer::size),
            texel_scratch_bytes: self.scratch_texels.iter().flatten().map(texel_bytes).sum(),
            buffers: plan.sizes.len(),
        }
    }
}

/// A buffer holding `bytes`, written through the queue: unlike a buffer mapped at
/// creation, a failed allocation (out of memory, a lost device) then surfaces in the
/// error scope instead of panicking in wgpu.
pub(super) fn uploaded(
    gpu: &Gpu,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    let buffer = gpu.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.len() as u64,
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    gpu.queue().write_buffer(&buffer, 0, bytes);
    buffer
}

/// An rgba32float texture for `elems` floats, [`TEXELS_PER_ROW`] texels a row, that
/// kernels sample and the queue writes, and that `usage` adds to.
fn texels(
    gpu: &Gpu,
    label: &str,
    elems: u64,
    usage: wgpu::TextureUsages,
) -> (wgpu::Texture, wgpu::TextureView) {
    let texture = gpu.device().create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: texel_extent(elems),
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST | usage,
        view_formats: &[],
    });
    let view = texture.create_view(&Default::default());
    (texture, view)
}

fn texel_extent(elems: u64) -> wgpu::Extent3d {
    wgpu::Extent3d {
        width: TEXELS_PER_ROW as u32,
        height: texel_rows(elems) as u32,
        depth_or_array_layers: 1,
    }
}

/// Bytes of a texture made by [`texels`].
fn texel_bytes((texture, _): &(wgpu::Texture, wgpu::TextureView)) -> u64 {
    u64::from(texture.height()) * TEXELS_PER_ROW * 16
}

/// `values` as texels ([`texels`]), the last row padded with zeros.
fn constant_texels(gpu: &Gpu, values: &[f32]) -> (wgpu::Texture, wgpu::TextureView) {
    let size = texel_extent(values.len() as u64);
    let row_floats = 4 * TEXELS_PER_ROW as usize;
    let mut padded = values.to_vec();
    padded.resize(size.height as usize * row_floats, 0.0);
    let made = texels(
        gpu,
        "weights as texels",
        values.len() as u64,
        wgpu::TextureUsages::empty(),
    );
    gpu.queue().write_texture(
        made.0.as_image_copy(),
        bytemuck::cast_slice(&padded),
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(row_floats as u32 * 4),
            rows_per_image: Some(size.height),
        },
        size,
    );
    made
}
