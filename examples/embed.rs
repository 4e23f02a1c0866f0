//! Embedding pano-gpu in a native application that owns its wgpu device: the host
//! creates the device, hands it to pano-gpu, runs the shipped SliceNet on the example
//! panorama, and consumes the depth on the same device with a compute shader of its
//! own (the mean depth, here), without reading the depth map back: only the host's
//! 4-byte result crosses to the CPU. The same depth read back to the host agrees.
//!
//!     cargo run --release --example embed

use pano_gpu::io::RgbImage;
use pano_gpu::wgpu;
use pano_gpu::{Gpu, GpuOptions, RunOptions, SliceNet};

/// The host's own kernel: the mean of `depth` into `result[0]`, one workgroup.
const MEAN: &str = r#"
@group(0) @binding(0) var<storage, read> depth: array<f32>;
@group(0) @binding(1) var<storage, read_write> result: array<f32>;
var<workgroup> partial: array<f32, 256>;

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) lane: u32) {
    let n = arrayLength(&depth);
    var sum = 0.0;
    for (var i = lane; i < n; i += 256u) {
        sum += depth[i];
    }
    partial[lane] = sum;
    workgroupBarrier();
    if (lane == 0u) {
        var total = 0.0;
        for (var j = 0u; j < 256u; j++) {
            total += partial[j];
        }
        result[0] = total / f32(n);
    }
}
"#;

fn main() -> anyhow::Result<()> {
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { pano_gpu::gpu::quiet_headless_vulkan() };
    // The host application's device (any adapter; lavapipe on machines without a GPU).
    let instance = wgpu::Instance::new(pano_gpu::instance_descriptor());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))?;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("host"),
        required_limits: adapter.limits(),
        ..Default::default()
    }))?;
    println!("host device: {}", adapter.get_info().name);

    // pano-gpu on the host's device (the adapter's kernel tier); the device stays
    // usable by the host.
    let gpu = Gpu::from_device(
        device.clone(),
        queue.clone(),
        adapter.get_info(),
        &GpuOptions::default(),
    )?;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let net = SliceNet::load(
        &gpu,
        &root.join("weights/slicenet_synth_256x512.safetensors"),
    )?;
    let [h, w] = net.size();
    let rgb = RgbImage::read(&root.join("examples/synthetic_room.png"))?.to_tensor([h, w]);
    let exe = net.executable();
    exe.run(
        &[("rgb", &rgb)],
        &RunOptions::default().outputs_on_device(true),
    )?;
    let depth = exe.buffer_of(net.output()).expect("the network's output");

    // The host's own pass over pano-gpu's output buffer.
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("mean"),
        source: wgpu::ShaderSource::Wgsl(MEAN.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("mean"),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let result = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("mean"),
        size: 4,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("mean read-back"),
        size: 4,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("mean"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: depth,
                    offset: 0,
                    size: wgpu::BufferSize::new((h * w * 4) as u64),
                }),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: result.as_entire_binding(),
            },
        ],
    });
    let mut encoder = device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
    encoder.copy_buffer_to_buffer(&result, 0, &staging, 0, 4);
    queue.submit([encoder.finish()]);
    staging
        .slice(..)
        .map_async(wgpu::MapMode::Read, |r| r.expect("mapped"));
    device.poll(wgpu::PollType::wait_indefinitely())?;
    let bytes = staging.slice(..).get_mapped_range()?;
    let mean = f32::from_le_bytes(bytes[..4].try_into()?);

    // The same depth read back to the host, to show both agree.
    let host_mean = net.predict(&rgb)?.data.iter().sum::<f32>() / (h * w) as f32;
    println!("mean depth on the device: {mean:.4} m; read back and averaged: {host_mean:.4} m");
    anyhow::ensure!(
        (mean - host_mean).abs() <= 1e-4 * host_mean.abs().max(1.0),
        "the device-side mean disagrees with the read-back depth"
    );
    Ok(())
}
