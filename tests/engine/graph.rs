//! The graph executor: memory reuse, taps, profiling, errors for bad graphs and bad
//! inputs, and host-owned devices.

use pano_gpu::{
    Activation, Conv2d, Error, Executable, Gpu, GpuOptions, Graph, HostTensor, Major, PadMode,
    RunOptions,
};

use crate::common::{gpu, random};

/// x -> a = relu(x) -> b = a * x -> c = b + a -> d = relu(c) -> e = d + x: x and a are
/// read late, so a plan that reused their buffers too early would give wrong values.
fn chain() -> (Graph, HostTensor, [Vec<f32>; 5]) {
    let shape = [1, 3, 17, 19];
    let x = HostTensor::new(&shape, random(101, 3 * 17 * 19));
    let mut g = Graph::new();
    let xi = g.input("x", &shape).unwrap();
    let a = g.activation("a", xi, Activation::Relu).unwrap();
    let b = g.mul("b", a, xi).unwrap();
    let c = g.add("c", b, a).unwrap();
    let d = g.activation("d", c, Activation::Relu).unwrap();
    let e = g.add("e", d, xi).unwrap();
    g.output(e);
    let av: Vec<f32> = x.data.iter().map(|v| v.max(0.0)).collect();
    let bv: Vec<f32> = av.iter().zip(&x.data).map(|(a, x)| a * x).collect();
    let cv: Vec<f32> = bv.iter().zip(&av).map(|(b, a)| b + a).collect();
    let dv: Vec<f32> = cv.iter().map(|v| v.max(0.0)).collect();
    let ev: Vec<f32> = dv.iter().zip(&x.data).map(|(d, x)| d + x).collect();
    (g, x, [av, bv, cv, dv, ev])
}

#[test]
fn buffers_are_reused_without_clobbering_live_tensors() {
    let (g, x, [.., want]) = chain();
    let exe = Executable::new(gpu(), g).unwrap();
    let mem = exe.memory();
    assert!(
        mem.activation_bytes < mem.unshared_bytes,
        "no reuse: {mem:?}"
    );
    // x, a and one temporary are live at once at most, plus the output.
    assert!(mem.buffers <= 4, "{mem:?}");
    let out = exe.run(&[("x", &x)], &RunOptions::default()).unwrap();
    assert_eq!(out.outputs["e"].data, want);
}

#[test]
fn taps_read_back_intermediate_tensors() {
    let (g, x, [av, bv, cv, dv, _]) = chain();
    let exe = Executable::new(gpu(), g).unwrap();
    let options = RunOptions::default().taps(&["a", "b", "c", "d", "x"]);
    let out = exe.run(&[("x", &x)], &options).unwrap();
    assert_eq!(out.taps["a"].data, av);
    assert_eq!(out.taps["b"].data, bv);
    assert_eq!(out.taps["c"].data, cv);
    assert_eq!(out.taps["d"].data, dv);
    assert_eq!(out.taps["x"].data, x.data);
    let bad = RunOptions::default().taps(&["no.such.module"]);
    assert!(
        matches!(exe.run(&[("x", &x)], &bad), Err(Error::UnknownTensor(n)) if n == "no.such.module")
    );
}

/// Constant tensors (position encodings, icospheres) are inputs to nodes and can be
/// tapped like any other tensor.
#[test]
fn constant_tensors_feed_nodes_and_can_be_tapped() {
    let mut g = Graph::new();
    let input = g.input("x", &[2, 3]).unwrap();
    let c = g
        .constant("pe", &[2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        .unwrap();
    let y = g.add("y", input, c).unwrap();
    g.output(y);
    let exe = Executable::new(gpu(), g).unwrap();
    let ones = HostTensor::new(&[2, 3], vec![1.0; 6]);
    let options = RunOptions::default().taps(&["pe"]);
    let out = exe.run(&[("x", &ones)], &options).unwrap();
    assert_eq!(out.taps["pe"].data, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert_eq!(out.outputs["y"].data, [2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
}

#[test]
fn profiling_times_every_node() {
    let (g, x, _) = chain();
    let exe = Executable::new(gpu(), g).unwrap();
    let options = RunOptions::default().profile(true);
    let out = exe.run(&[("x", &x)], &options).unwrap();
    if gpu().has_timestamps() {
        let labels: Vec<&str> = out.node_times.iter().map(|t| t.label.as_str()).collect();
        assert_eq!(labels, ["a", "b", "c", "d", "e"]);
        assert!(
            out.node_times
                .iter()
                .all(|t| t.seconds.is_finite() && t.seconds >= 0.0)
        );
        assert!(out.node_times.iter().map(|t| t.seconds).sum::<f64>() > 0.0);
    } else {
        assert!(out.node_times.is_empty());
    }
}

#[test]
fn bad_inputs_are_reported() {
    let (g, x, _) = chain();
    let exe = Executable::new(gpu(), g).unwrap();
    let wrong = HostTensor::zeros(&[1, 3, 17, 18]);
    let err = exe
        .run(&[("x", &wrong)], &RunOptions::default())
        .unwrap_err();
    assert!(
        matches!(&err, Error::Input { name, .. } if name == "x"),
        "{err}"
    );
    assert!(err.to_string().contains("[1, 3, 17, 19]"), "{err}");
    let err = exe.run(&[], &RunOptions::default()).unwrap_err();
    assert!(
        matches!(&err, Error::Input { name, .. } if name == "x"),
        "{err}"
    );
    let err = exe
        .run(&[("x", &x), ("y", &x)], &RunOptions::default())
        .unwrap_err();
    assert!(matches!(err, Error::UnknownTensor(_)));
}

#[test]
fn sizes_a_graph_cannot_take_fail_when_it_is_built() {
    let mut g = Graph::new();
    let x = g.input("x", &[1, 2, 2, 5]).unwrap();
    let w = vec![0.0; 3 * 2 * 9];
    let conv = Conv2d {
        weight: &w,
        weight_shape: [3, 2, 3, 3],
        ..Default::default()
    };
    let err = g.conv2d("encoder.conv1", x, &conv).unwrap_err();
    assert!(
        matches!(&err, Error::Shape { node, .. } if node == "encoder.conv1"),
        "{err}"
    );
    assert!(
        err.to_string().contains("smaller than the 3x3 window"),
        "{err}"
    );
    let reflect = Conv2d {
        padding: [2, 1],
        padding_end: None,
        pad_mode: [PadMode::Reflect, PadMode::Circular],
        ..conv.clone()
    };
    let err = g.conv2d("reflect", x, &reflect).unwrap_err();
    assert!(
        err.to_string()
            .contains("Reflect padding of 2 needs a larger height than 2"),
        "{err}"
    );
    let wrong_weights = Conv2d {
        weight_shape: [3, 4, 3, 3],
        ..conv.clone()
    };
    assert!(g.conv2d("w", x, &wrong_weights).is_err());
    let y = g.input("y", &[1, 2, 3, 5]).unwrap();
    assert!(g.concat("cat", &[x, y], 3).is_err());
    assert!(g.add("sum", x, y).is_err());
    assert!(g.matmul("mm", x, y, false, 1.0).is_err());
    // Features-major products and softmax: shapes that do not fit are named.
    let a_t = g.input("a_t", &[2, 5, 3]).unwrap();
    let b = g.input("b", &[2, 4, 6]).unwrap();
    let err = g
        .product("p", a_t, b, false, Major::Rows)
        .unwrap_err()
        .to_string();
    assert!(err.contains("cannot multiply A [2, 3, 5]"), "{err}");
    let flat = g.input("flat", &[12]).unwrap();
    assert!(g.scaled_softmax_transposed("s", flat, 1.0).is_err());
    let majors = [Major::Features, Major::Rows];
    let err = g
        .linear_major("l", a_t, majors, &[0.0; 10], None, Activation::Identity)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("a features-major input is [in, rows]"),
        "{err}"
    );
    assert!(g.reshape("view", x, &[7]).is_err());
    assert!(g.input("x", &[1]).is_err(), "duplicate names are refused");
}

/// A host application's own device: accepted when it has what the kernels need,
/// refused up front with the limit named when not.
#[test]
fn host_devices_are_checked_up_front() {
    let info = gpu().info().clone();
    let instance = wgpu::Instance::new(pano_gpu::instance_descriptor());
    let adapter = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .find(|a| a.get_info().name == info.name)
        .expect("the test adapter");
    let request = |limits: wgpu::Limits| {
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            required_limits: limits,
            ..Default::default()
        }))
        .expect("device")
    };
    let small = wgpu::Limits {
        max_storage_buffer_binding_size: 1 << 20,
        ..wgpu::Limits::default()
    };
    let (device, queue) = request(small);
    let err = Gpu::from_device(device, queue, info.clone(), &GpuOptions::default())
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("max_storage_buffer_binding_size"),
        "{err}"
    );

    let (device, queue) = request(adapter.limits());
    let host = Gpu::from_device(device, queue, info, &GpuOptions::default()).expect("accepted");
    let (g, x, [.., want]) = chain();
    let exe = Executable::new(&host, g).unwrap();
    let out = exe.run(&[("x", &x)], &RunOptions::default()).unwrap();
    assert_eq!(out.outputs["e"].data, want);
    let buffer = exe.buffer("e").expect("outputs stay on the device");
    assert!(buffer.size() >= (x.len() * 4) as u64);
    // Left on the device: nothing read back, the buffer holds the result.
    let on_device = RunOptions::default().outputs_on_device(true);
    let doubled = HostTensor::new(&x.shape, x.data.iter().map(|v| 2.0 * v).collect());
    let out = exe.run(&[("x", &doubled)], &on_device).unwrap();
    assert!(out.outputs.is_empty());
    let staging = host
        .device()
        .create_buffer(&pano_gpu::wgpu::BufferDescriptor {
            label: None,
            size: (x.len() * 4) as u64,
            usage: pano_gpu::wgpu::BufferUsages::COPY_DST | pano_gpu::wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
    let mut encoder = host.device().create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, (x.len() * 4) as u64);
    host.queue().submit([encoder.finish()]);
    staging
        .slice(..)
        .map_async(pano_gpu::wgpu::MapMode::Read, |r| r.unwrap());
    host.device()
        .poll(pano_gpu::wgpu::PollType::wait_indefinitely())
        .unwrap();
    let got: Vec<f32> =
        bytemuck::cast_slice(&staging.slice(..).get_mapped_range().unwrap()).to_vec();
    let again = exe.run(&[("x", &doubled)], &RunOptions::default()).unwrap();
    assert_eq!(got, again.outputs["e"].data);
    assert_ne!(got, want, "the buffer holds the new run's result");
}

/// A lost device (here destroyed) makes the next run an error naming the adapter and
/// the loss, not a panic or a hang; so does building on it.
#[test]
fn a_lost_device_is_an_error() {
    let gpu = Gpu::from_env().unwrap();
    let (g, x, _) = chain();
    let exe = Executable::new(&gpu, g).unwrap();
    gpu.device().destroy();
    for err in [
        exe.run(&[("x", &x)], &RunOptions::default()).unwrap_err(),
        Executable::new(&gpu, chain().0)
            .err()
            .expect("no graph on a lost device"),
    ] {
        assert!(matches!(err, Error::DeviceLost { .. }), "{err:?}");
        let text = err.to_string();
        assert!(
            text.contains(&gpu.info().name) && text.contains("Destroyed"),
            "{text}"
        );
    }
}
