//! Compiling a [`Graph`] for a device and running it: the memory plan (tensors share
//! buffers when their lifetimes do not overlap), the bind groups made once, and runs
//! that record every dispatch into one command buffer and one submission.

use std::collections::HashMap;
use std::num::NonZeroU64;
use std::sync::{Arc, Mutex, mpsc};

use super::buffers::{Buffers, MemoryReport, uploaded};
use super::memory::{MemoryPlan, plan_memory};
use super::passes::{Binding, Buf, Limits, Pass};
use super::{Graph, NodeIo, TensorId};
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::tensor::HostTensor;

/// GPU time of one node, from timestamp queries.
#[derive(Clone, Debug)]
pub struct NodeTime {
    /// The node's label (e.g. a module path such as `feature_extractor.encoder.conv1.1`).
    pub label: String,
    /// GPU seconds between the start and the end of the node's compute pass.
    pub seconds: f64,
    /// The node's floating-point operations (multiply-adds count two).
    pub flops: u64,
}

/// What a run reads back: the outputs (unless left on the device) and taps. Built
/// from `RunOptions::default()` with its setters, e.g.
/// `RunOptions::default().taps(&["encoder.conv1"])`.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub struct RunOptions<'a> {
    /// Tensors (node labels or input names) to read back after they are computed.
    pub taps: &'a [&'a str],
    /// Measure per-node GPU time (where the adapter has timestamp queries).
    pub profile: bool,
    /// Leave the outputs on the device, not read back (`RunOutput::outputs` is empty):
    /// use them through [`Executable::buffer`] until the next run.
    pub outputs_on_device: bool,
}

impl<'a> RunOptions<'a> {
    /// These options reading back `taps` too.
    pub fn taps(mut self, taps: &'a [&'a str]) -> Self {
        self.taps = taps;
        self
    }

    /// These options measuring per-node GPU time, or not.
    pub fn profile(mut self, profile: bool) -> Self {
        self.profile = profile;
        self
    }

    /// These options leaving the outputs on the device, or not.
    pub fn outputs_on_device(mut self, on_device: bool) -> Self {
        self.outputs_on_device = on_device;
        self
    }
}

/// What [`Executable::run`] read back.
#[derive(Clone, Debug, Default)]
pub struct RunOutput {
    /// The graph's outputs by tensor name (a node's label); empty where
    /// [`RunOptions::outputs_on_device`] was set.
    pub outputs: HashMap<String, HostTensor>,
    /// The tapped tensors ([`RunOptions::taps`]), by the names they were asked by.
    pub taps: HashMap<String, HostTensor>,
    /// Empty unless profiling was asked and the adapter supports it.
    pub node_times: Vec<NodeTime>,
}

impl RunOutput {
    /// The one output of a graph that has one (a programming error otherwise).
    pub fn into_single_output(self) -> HostTensor {
        let mut outputs = self.outputs.into_values();
        match (outputs.next(), outputs.next()) {
            (Some(output), None) => output,
            _ => panic!("a graph with one output, read back"),
        }
    }
}

enum Recorded {
    Dispatch {
        pipeline: Arc<wgpu::ComputePipeline>,
        bind_group: wgpu::BindGroup,
        workgroups: [u32; 3],
    },
    Copy {
        src: wgpu::Buffer,
        src_offset: u64,
        dst: wgpu::Buffer,
        dst_offset: u64,
        size: u64,
    },
}

/// A graph compiled for one device: buffers allocated, weights uploaded, ready to run.
pub struct Executable {
    device: wgpu::Device,
    queue: wgpu::Queue,
    graph: Graph,
    /// The buffer holding each tensor (reshapes share their source's).
    buffer_of: Vec<Option<wgpu::Buffer>>,
    nodes: Vec<Vec<Recorded>>,
    query_sets: Vec<wgpu::QuerySet>,
    timestamp_period: f32,
    memory: MemoryReport,
    health: crate::gpu::DeviceHealth,
    /// The read-back buffers of past runs, by tensor, taken by a run and given back
    /// once read: a run after the first allocates none.
    staging: Mutex<HashMap<TensorId, wgpu::Buffer>>,
}

/// Most queries in one query set (wgpu's limit).
const QUERIES_PER_SET: usize = 4096;

impl Executable {
    /// Plans memory, allocates the buffers and uploads the weights, binds every pass
    /// and records the dispatches of a run.
    pub fn new(gpu: &Gpu, mut graph: Graph) -> Result<Self> {
        gpu.health().check()?;
        let scope = ErrorScope::push(gpu.device());
        let plan = plan_memory(&graph);
        let limits = Limits {
            max_binding: gpu.max_binding(),
            alignment: gpu.binding_alignment().max(16),
            max_texture_rows: gpu.limits().max_texture_dimension_2d.into(),
            tier: gpu.tier(),
            halves: gpu.halves(),
        };
        // Planned first: how the passes bind each constant decides how it is uploaded.
        let planned = plan_passes(&limits, &graph, &plan)?;
        let buffers = Buffers::allocate(gpu, &graph, &plan, &limits, &planned)?;
        // The host copies of the weights are not needed once uploaded.
        graph.constants = Vec::new();
        let nodes = record(gpu, &buffers, planned);
        let memory = buffers.report(&graph, &plan);
        // The uploads leave the host now, so their staging copies are freed (and fail,
        // if they do, in this scope rather than in the first run's).
        gpu.queue().submit([]);
        let allocated = memory.activation_bytes
            + memory.weight_bytes
            + memory.scratch_bytes
            + memory.texel_scratch_bytes;
        scope.pop(gpu.health(), "the graph's buffers", allocated)?;
        Ok(Self {
            device: gpu.device().clone(),
            queue: gpu.queue().clone(),
            query_sets: timestamp_queries(gpu, graph.nodes.len()),
            graph,
            buffer_of: buffers.buffer_of,
            nodes,
            timestamp_period: gpu.queue().get_timestamp_period(),
            memory,
            health: gpu.health().clone(),
            staging: Mutex::default(),
        })
    }

    /// The bytes the compiled graph holds on the device, as the memory plan decided.
    pub fn memory(&self) -> MemoryReport {
        self.memory
    }

    /// The graph it was compiled from (its weights no longer on the host).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The GPU buffer holding the tensor named `name` (a node label or an input), for
    /// use on the same device without a read-back. Outputs keep their values until the
    /// next run; other tensors share buffers.
    pub fn buffer(&self, name: &str) -> Option<&wgpu::Buffer> {
        self.graph.tensor(name).and_then(|t| self.buffer_of(t))
    }

    /// The GPU buffer holding tensor `t`, as [`Executable::buffer`]; `None` for a
    /// tensor of another graph.
    pub fn buffer_of(&self, t: TensorId) -> Option<&wgpu::Buffer> {
        self.buffer_of.get(t.0).and_then(Option::as_ref)
    }

    /// The graph's outputs, in the order they were marked: handles for
    /// [`Executable::buffer_of`] that stay the same whatever the nodes are called.
    pub fn outputs(&self) -> &[TensorId] {
        &self.graph.outputs
    }

    /// Uploads the inputs, runs every node in one submission and reads back the
    /// outputs and the requested taps.
    pub fn run(&self, inputs: &[(&str, &HostTensor)], options: &RunOptions) -> Result<RunOutput> {
        for &(name, data) in inputs {
            let id = self
                .graph
                .tensor(name)
                .filter(|id| self.graph.inputs.contains(id))
                .ok_or_else(|| Error::UnknownTensor(format!("{name} (not an input)")))?;
            self.graph.check_input(id, data)?;
        }
        let mut uploads = Vec::new();
        for &id in &self.graph.inputs {
            let name = &self.graph.tensors[id.0].name;
            let Some(&(_, data)) = inputs.iter().find(|(n, _)| n == name) else {
                return Err(Error::Input {
                    name: name.clone(),
                    message: "not given".into(),
                });
            };
            uploads.push((id, data));
        }
        let mut tap_ids: Vec<TensorId> = Vec::new();
        for &name in options.taps {
            let id = self
                .graph
                .tensor(name)
                .ok_or_else(|| Error::UnknownTensor(name.to_string()))?;
            tap_ids.push(id);
        }
        let profile = options.profile && !self.query_sets.is_empty();
        self.health.check()?;
        let scope = ErrorScope::push(&self.device);
        for (id, data) in uploads {
            let buffer = self.buffer_of[id.0].as_ref().expect("inputs have buffers");
            self.queue
                .write_buffer(buffer, 0, bytemuck::cast_slice(&data.data));
        }

        let mut encoder = self.device.create_command_encoder(&Default::default());
        let mut readbacks: Vec<(String, TensorId, wgpu::Buffer, bool)> = Vec::new();
        let mut read_back = |encoder: &mut wgpu::CommandEncoder, id: TensorId, is_tap: bool| {
            let info = &self.graph.tensors[id.0];
            let size = info.len() as u64 * 4;
            let kept = self.lock_staging().remove(&id);
            let staging = kept.unwrap_or_else(|| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&info.name),
                    size,
                    usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                    mapped_at_creation: false,
                })
            });
            let src = self.buffer_of[id.0]
                .as_ref()
                .expect("every tensor has a buffer");
            encoder.copy_buffer_to_buffer(src, 0, &staging, 0, size);
            readbacks.push((info.name.clone(), id, staging, is_tap));
        };
        // Inputs and constants are there from the start; node outputs after their node.
        for &id in &tap_ids {
            let root = self.root(id);
            if self.graph.inputs.contains(&root) || self.graph.tensors[root.0].constant.is_some() {
                read_back(&mut encoder, id, true);
            }
        }
        for (i, (node, recorded)) in self.graph.nodes.iter().zip(&self.nodes).enumerate() {
            let timestamp_writes = profile.then(|| wgpu::ComputePassTimestampWrites {
                query_set: &self.query_sets[2 * i / QUERIES_PER_SET],
                beginning_of_pass_write_index: Some((2 * i % QUERIES_PER_SET) as u32),
                end_of_pass_write_index: Some((2 * i % QUERIES_PER_SET) as u32 + 1),
            });
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(&node.label),
                    timestamp_writes,
                });
                for r in recorded {
                    if let Recorded::Dispatch {
                        pipeline,
                        bind_group,
                        workgroups: [x, y, z],
                    } = r
                    {
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, bind_group, &[]);
                        pass.dispatch_workgroups(*x, *y, *z);
                    }
                }
            }
            for r in recorded {
                if let Recorded::Copy {
                    src,
                    src_offset,
                    dst,
                    dst_offset,
                    size,
                } = r
                {
                    encoder.copy_buffer_to_buffer(src, *src_offset, dst, *dst_offset, *size);
                }
            }
            // A tapped tensor is copied out now, before a later node reuses its buffer.
            let tapped: Vec<TensorId> = tap_ids
                .iter()
                .copied()
                .filter(|&t| self.root(t) == node.output)
                .collect();
            for t in tapped {
                read_back(&mut encoder, t, true);
            }
        }
        if !options.outputs_on_device {
            for &id in &self.graph.outputs {
                read_back(&mut encoder, id, false);
            }
        }
        let timestamps = profile.then(|| {
            let n = 2 * self.graph.nodes.len();
            let size = (n * 8) as u64;
            let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            for (s, set) in self.query_sets.iter().enumerate() {
                let count = (n - s * QUERIES_PER_SET).min(QUERIES_PER_SET) as u32;
                encoder.resolve_query_set(
                    set,
                    0..count,
                    &resolve,
                    (s * QUERIES_PER_SET * 8) as u64,
                );
            }
            let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps read-back"),
                size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            encoder.copy_buffer_to_buffer(&resolve, 0, &staging, 0, size);
            staging
        });
        self.queue.submit([encoder.finish()]);

        let mut out = RunOutput::default();
        let mut pending = Vec::new();
        for (name, id, staging, is_tap) in readbacks {
            pending.push((map_read(&staging), name, id, staging, is_tap));
        }
        let ts_pending = timestamps.map(|b| (map_read(&b), b));
        let polled = self.device.poll(wgpu::PollType::wait_indefinitely());
        self.health.check()?;
        polled.map_err(|e| Error::Gpu(format!("waiting for the run: {e}")))?;
        let read_back_bytes = pending.iter().map(|p| p.3.size()).sum();
        scope.pop(&self.health, "the run's read-back buffers", read_back_bytes)?;
        for (rx, name, id, staging, is_tap) in pending {
            let data = read_mapped(rx, &staging)?;
            self.lock_staging().insert(id, staging);
            let tensor = HostTensor::new(
                &self.graph.tensors[id.0].shape,
                bytemuck::cast_slice(&data).to_vec(),
            );
            if is_tap {
                out.taps.insert(name, tensor);
            } else {
                out.outputs.insert(name, tensor);
            }
        }
        if let Some((rx, staging)) = ts_pending {
            let raw = read_mapped(rx, &staging)?;
            let ticks: &[u64] = bytemuck::cast_slice(&raw);
            let ns = f64::from(self.timestamp_period);
            out.node_times = self
                .graph
                .nodes
                .iter()
                .enumerate()
                .map(|(i, node)| NodeTime {
                    label: node.label.clone(),
                    seconds: ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * ns * 1e-9,
                    flops: node.flops,
                })
                .collect();
        }
        Ok(out)
    }

    fn lock_staging(&self) -> std::sync::MutexGuard<'_, HashMap<TensorId, wgpu::Buffer>> {
        self.staging.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn root(&self, t: TensorId) -> TensorId {
        self.graph.tensors[t.0].alias_of.unwrap_or(t)
    }
}

/// Every node's passes for this device's binding limits.
fn plan_passes(limits: &Limits, graph: &Graph, plan: &MemoryPlan) -> Result<Vec<Vec<Pass>>> {
    graph
        .nodes
        .iter()
        .enumerate()
        .map(|(i, node)| {
            let io = NodeIo {
                input: Buf::Tensor(node.inputs[0].0),
                output: Buf::Tensor(node.output.0),
                output_len: graph.tensors[node.output.0].len(),
                scratch: Buf::Scratch,
                in_place: plan.in_place[i],
            };
            node.op.plan(limits, &node.label, &io)
        })
        .collect()
}

/// Binds the passes to the buffers: their parameter blocks in one uniform buffer, one
/// bind group per dispatch.
fn record(gpu: &Gpu, buffers: &Buffers, planned: Vec<Vec<Pass>>) -> Vec<Vec<Recorded>> {
    let align = u64::from(gpu.limits().min_uniform_buffer_offset_alignment);
    let mut params_bytes = Vec::new();
    let mut params_at = Vec::new();
    for pass in planned.iter().flatten() {
        if let Pass::Dispatch { params, .. } = pass {
            params_bytes.resize(
                (params_bytes.len() as u64).next_multiple_of(align) as usize,
                0,
            );
            params_at.push((params_bytes.len() as u64, params.len() as u64));
            params_bytes.extend_from_slice(params);
        }
    }
    params_bytes.resize(params_bytes.len().max(16).next_multiple_of(16), 0);
    let params_buffer = uploaded(
        gpu,
        "kernel params",
        &params_bytes,
        wgpu::BufferUsages::UNIFORM,
    );
    let mut params_at = params_at.into_iter();
    let mut bind = |pass: Pass| match pass {
        Pass::Dispatch {
            shader,
            bindings,
            workgroups,
            ..
        } => {
            let (offset, size) = params_at.next().expect("one params block per dispatch");
            let pipeline = gpu.pipeline(shader);
            let bound: Vec<(u32, Binding)> = (1..)
                .zip(bindings)
                .filter(|(_, b)| b.buf != Buf::Unbound)
                .collect();
            let resolved: Vec<Resource> = bound
                .iter()
                .map(|(_, b)| match b.buf {
                    Buf::Texels(_) | Buf::ScratchTexels(_) => {
                        Resource::Texels(buffers.texels(b.buf))
                    }
                    buf => Resource::Buffer(buffers.resolve(buf)),
                })
                .collect();
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &params_buffer,
                    offset,
                    size: NonZeroU64::new(size),
                }),
            }];
            entries.extend(
                bound
                    .iter()
                    .zip(&resolved)
                    .map(|((slot, b), resource)| entry(*slot, b, resource)),
            );
            let bind_group = gpu.device().create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(shader.name),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
            Recorded::Dispatch {
                pipeline,
                bind_group,
                workgroups,
            }
        }
        Pass::Copy {
            src,
            src_offset,
            dst,
            dst_offset,
            size,
        } => Recorded::Copy {
            src: buffers.resolve(src),
            src_offset,
            dst: buffers.resolve(dst),
            dst_offset,
            size,
        },
    };
    planned
        .into_iter()
        .map(|passes| passes.into_iter().map(&mut bind).collect())
        .collect()
}

/// Query sets for two timestamps per node, where the adapter has them.
fn timestamp_queries(gpu: &Gpu, nodes: usize) -> Vec<wgpu::QuerySet> {
    if !gpu.has_timestamps() {
        return Vec::new();
    }
    (0..(2 * nodes).div_ceil(QUERIES_PER_SET))
        .map(|i| {
            let count = (2 * nodes - i * QUERIES_PER_SET).min(QUERIES_PER_SET);
            gpu.device().create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("node times"),
                ty: wgpu::QueryType::Timestamp,
                count: count as u32,
            })
        })
        .collect()
}

/// What one slot of a dispatch binds.
enum Resource {
    Buffer(wgpu::Buffer),
    Texels(wgpu::TextureView),
}

fn entry<'a>(binding: u32, b: &Binding, resource: &'a Resource) -> wgpu::BindGroupEntry<'a> {
    let resource = match resource {
        Resource::Buffer(buffer) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer,
            offset: b.offset,
            // Windows are rounded up to 16 bytes; never past the buffer's end.
            size: NonZeroU64::new(b.size.min(buffer.size() - b.offset)),
        }),
        Resource::Texels(view) => wgpu::BindingResource::TextureView(view),
    };
    wgpu::BindGroupEntry { binding, resource }
}

type MapResult = mpsc::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>;

fn map_read(buffer: &wgpu::Buffer) -> MapResult {
    let (tx, rx) = mpsc::channel();
    buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    rx
}

fn read_mapped(rx: MapResult, buffer: &wgpu::Buffer) -> Result<Vec<u8>> {
    rx.recv()
        .map_err(|_| Error::Gpu("read-back was dropped".into()))?
        .map_err(|e| Error::Gpu(format!("read-back failed: {e}")))?;
    let data = buffer
        .slice(..)
        .get_mapped_range()
        .map_err(|e| Error::Gpu(format!("read-back mapping: {e}")))?
        .to_vec();
    buffer.unmap();
    Ok(data)
}

/// Validation and out-of-memory errors of a block of wgpu calls, as a `Result`.
/// Scopes nest: `validation` (pushed last) is declared first so that an early return
/// drops it first.
struct ErrorScope {
    validation: wgpu::ErrorScopeGuard,
    out_of_memory: wgpu::ErrorScopeGuard,
}

impl ErrorScope {
    fn push(device: &wgpu::Device) -> Self {
        let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
        Self {
            validation,
            out_of_memory,
        }
    }

    /// The block's error, named with the adapter: running out of memory first (the
    /// validation errors that follow it are its consequences), with the `bytes` the
    /// block allocated for `what`; a lost device says so.
    fn pop(self, health: &crate::gpu::DeviceHealth, what: &'static str, bytes: u64) -> Result<()> {
        let validation = pollster::block_on(self.validation.pop());
        let oom = pollster::block_on(self.out_of_memory.pop());
        match oom.or(validation) {
            Some(e) => Err(health.error(e, what, bytes)),
            None => Ok(()),
        }
    }
}
