//! The buffers a compiled graph owns: the memory plan's shared activation buffers, the
//! uploaded weights and the nodes' working memory, and what they add up to.

use super::Graph;
use super::memory::MemoryPlan;
use super::passes::{Buf, Limits};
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
    /// Number of shared activation buffers.
    pub buffers: usize,
}

/// The buffers of a compiled graph: the plan's shared activation buffers, the
/// uploaded constants, the nodes' working memory.
pub(super) struct Buffers {
    slots: Vec<wgpu::Buffer>,
    constants: Vec<wgpu::Buffer>,
    scratch: Option<wgpu::Buffer>,
    dummy: wgpu::Buffer,
    /// The buffer holding each tensor.
    pub(super) buffer_of: Vec<Option<wgpu::Buffer>>,
}

impl Buffers {
    /// Allocates the plan's buffers and uploads the graph's constants.
    pub(super) fn allocate(
        gpu: &Gpu,
        graph: &Graph,
        plan: &MemoryPlan,
        limits: &Limits,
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
        let constants: Vec<wgpu::Buffer> = graph
            .constants
            .iter()
            .map(|values| {
                let mut bytes = bytemuck::cast_slice::<f32, u8>(values).to_vec();
                bytes.resize(bytes.len().max(1).next_multiple_of(16), 0);
                // COPY_SRC: constant tensors can be tapped.
                let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
                uploaded(gpu, "weights", &bytes, usage)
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
                    Some(c) => Some(constants[c].clone()),
                    None => slot.map(|s| slots[s].clone()),
                }
            })
            .collect();
        Ok(Self {
            slots,
            constants,
            scratch,
            dummy: storage("unused binding", 16, wgpu::BufferUsages::empty()),
            buffer_of,
        })
    }

    pub(super) fn resolve(&self, buf: Buf) -> wgpu::Buffer {
        match buf {
            Buf::Tensor(t) => self.buffer_of[t]
                .clone()
                .expect("every tensor has a buffer"),
            Buf::Const(c) => self.constants[c].clone(),
            Buf::Scratch => self
                .scratch
                .clone()
                .expect("the node asked for scratch memory"),
            Buf::Dummy => self.dummy.clone(),
            Buf::Unbound => unreachable!("nothing is bound to an unbound slot"),
        }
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
            weight_bytes: self.constants.iter().map(wgpu::Buffer::size).sum(),
            scratch_bytes: self.scratch.as_ref().map_or(0, wgpu::Buffer::size),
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
