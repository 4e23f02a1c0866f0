// Temporary micro-benchmark (not committed).
use std::time::Instant;
use wgpu::util::DeviceExt;

fn main() {
    let gpu = pano_gpu::Gpu::from_env().unwrap();
    let dev = gpu.device();
    let q = gpu.queue();
    let args: Vec<String> = std::env::args().collect();
    let file = &args[1];
    let groups: u32 = args[2].parse().unwrap();
    let flops_per_inv: f64 = args[3].parse().unwrap();
    let wg: f64 = args[4].parse().unwrap();
    let src = std::fs::read_to_string(file).unwrap();
    let m = dev.create_shader_module(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(src.into()) });
    let p = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor { label: None, layout: None, module: &m, entry_point: Some("main"), compilation_options: Default::default(), cache: None });
    let n = 16 << 20;
    let data: Vec<f32> = (0..n).map(|i| (i % 7) as f32 * 0.1).collect();
    let a = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::cast_slice(&data), usage: wgpu::BufferUsages::STORAGE });
    let u = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::cast_slice(&data[..16384]), usage: wgpu::BufferUsages::UNIFORM });
    let o = dev.create_buffer(&wgpu::BufferDescriptor { label: None, size: 64 << 20, usage: wgpu::BufferUsages::STORAGE, mapped_at_creation: false });
    let layout = p.get_bind_group_layout(0);
    let mut entries = vec![];
    let bufs = [&a, &u, &o];
    for (i, b) in bufs.iter().enumerate() {
        entries.push(wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() });
    }
    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &entries });
    for it in 0..3 {
        let mut e = dev.create_command_encoder(&Default::default());
        {
            let mut pass = e.begin_compute_pass(&Default::default());
            pass.set_pipeline(&p);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(groups, 1, 1);
        }
        let t = Instant::now();
        q.submit([e.finish()]);
        dev.poll(wgpu::PollType::wait_indefinitely()).unwrap();
        let s = t.elapsed().as_secs_f64();
        if it > 0 {
            println!("{file}: {:.3} ms, {:.2} GFLOP/s", s * 1e3, flops_per_inv * wg * groups as f64 / s / 1e9);
        }
    }
}
