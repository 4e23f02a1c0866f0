//! Kernel benchmarks (`pano-gpu bench --kernels`): GFLOP/s of the convolution and
//! matrix kernels on the shapes that dominate the models, timed by GPU timestamps
//! where the adapter has them, else by wall clock around submit-and-wait.

use std::time::Instant;

use crate::error::Result;
use crate::gpu::Gpu;
use crate::graph::{Conv2d, Executable, Graph, RunOptions};
use crate::kernels::{Activation, PadMode};
use crate::tensor::HostTensor;

/// One measured kernel.
#[derive(Clone, Debug)]
pub struct KernelBench {
    pub name: String,
    pub flops: u64,
    /// Median seconds per run of the measured node.
    pub seconds: f64,
    /// Fastest run (the least disturbed by other load on the machine).
    pub best_seconds: f64,
    /// "gpu timestamps" or "wall clock".
    pub timer: &'static str,
}

impl KernelBench {
    /// GFLOP/s of the median run.
    pub fn gflops(&self) -> f64 {
        self.flops as f64 / self.seconds / 1e9
    }

    /// GFLOP/s of the fastest run.
    pub fn best_gflops(&self) -> f64 {
        self.flops as f64 / self.best_seconds / 1e9
    }
}

/// Deterministic pseudo-random values in [-1, 1) (no RNG dependency needed here).
pub(crate) fn seeded_values(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

struct ConvShape {
    name: &'static str,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
}

const CONV_SHAPES: [ConvShape; 3] = [
    ConvShape {
        name: "conv2d 3x3 256->256 at 64x128",
        cin: 256,
        cout: 256,
        h: 64,
        w: 128,
        k: 3,
        stride: 1,
    },
    ConvShape {
        name: "conv2d 1x1 1024->256 at 32x64",
        cin: 1024,
        cout: 256,
        h: 32,
        w: 64,
        k: 1,
        stride: 1,
    },
    ConvShape {
        name: "conv2d 7x7 s2 3->64 from 512x1024",
        cin: 3,
        cout: 64,
        h: 512,
        w: 1024,
        k: 7,
        stride: 2,
    },
];

/// Runs every kernel benchmark `runs` times after one warm-up run.
pub fn kernels(gpu: &Gpu, runs: usize, mut progress: impl FnMut(&str)) -> Result<Vec<KernelBench>> {
    let mut results = Vec::new();
    for s in &CONV_SHAPES {
        progress(s.name);
        let mut g = Graph::new();
        let x = g.input("x", &[1, s.cin, s.h, s.w])?;
        let weight = seeded_values(1, s.cout * s.cin * s.k * s.k);
        let bias = seeded_values(2, s.cout);
        let conv = Conv2d {
            weight: &weight,
            weight_shape: [s.cout, s.cin, s.k, s.k],
            bias: Some(&bias),
            stride: [s.stride; 2],
            padding: [s.k / 2; 2],
            pad_mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Relu,
            ..Default::default()
        };
        let y = g.conv2d("conv", x, &conv)?;
        g.output(y);
        let input = HostTensor::new(&[1, s.cin, s.h, s.w], seeded_values(3, s.cin * s.h * s.w));
        results.push(time_graph(gpu, g, s.name, &input, runs)?);
    }
    let name = "linear 1024x1024 * 1024x1024 (matmul 1024^3)";
    progress(name);
    let mut g = Graph::new();
    let x = g.input("x", &[1024, 1024])?;
    let weight = seeded_values(4, 1024 * 1024);
    let y = g.linear("linear", x, &weight, None, Activation::Identity)?;
    g.output(y);
    let input = HostTensor::new(&[1024, 1024], seeded_values(5, 1024 * 1024));
    results.push(time_graph(gpu, g, name, &input, runs)?);

    let name = "matmul of two activations 1024^3 (attention)";
    progress(name);
    let mut g = Graph::new();
    let x = g.input("x", &[1024, 1024])?;
    let y = g.matmul("matmul", x, x, true, 1.0)?;
    g.output(y);
    results.push(time_graph(gpu, g, name, &input, runs)?);
    Ok(results)
}

/// Times a one-node graph over input "x": median of `runs`.
fn time_graph(
    gpu: &Gpu,
    graph: Graph,
    name: &str,
    input: &HostTensor,
    runs: usize,
) -> Result<KernelBench> {
    let flops = graph.flops();
    let exe = Executable::new(gpu, graph)?;
    let profile = gpu.has_timestamps();
    let options = RunOptions { taps: &[], profile };
    exe.run(&[("x", input)], &options)?;
    let mut times = Vec::new();
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let out = exe.run(&[("x", input)], &options)?;
        let wall = start.elapsed().as_secs_f64();
        times.push(if profile {
            out.node_times.iter().map(|t| t.seconds).sum()
        } else {
            wall
        });
    }
    times.sort_by(f64::total_cmp);
    Ok(KernelBench {
        name: name.to_string(),
        flops,
        seconds: times[times.len() / 2],
        best_seconds: times[0],
        timer: if profile {
            "gpu timestamps"
        } else {
            "wall clock"
        },
    })
}

/// One model benchmark: end-to-end GPU time and its split into parts.
#[derive(Clone, Debug)]
pub struct ModelBench {
    pub name: String,
    pub flops: u64,
    /// Median of the runs: (part, seconds).
    pub parts: Vec<(String, f64)>,
    pub seconds: f64,
    /// Wall-clock seconds of a whole run (upload, submission, read-back), median.
    pub wall_seconds: f64,
    pub peak_activation_bytes: u64,
    pub weight_bytes: u64,
    /// The nodes of the median run, slowest first.
    pub slowest: Vec<crate::graph::NodeTime>,
}

/// SliceNet-ResNet50 at `size` with seeded random weights: `runs` timed runs after a
/// warm-up, per part (encoder, slicing, LSTM, decoder) from the nodes' labels.
pub fn slicenet(gpu: &Gpu, size: [usize; 2], runs: usize) -> Result<ModelBench> {
    let weights = crate::models::slicenet::random_weights(size, 7);
    let net = crate::models::slicenet::SliceNet::build_for(gpu, &weights, size)?;
    let exe = net.executable();
    let input = HostTensor::new(
        &[1, 3, size[0], size[1]],
        seeded_values(11, 3 * size[0] * size[1])
            .iter()
            .map(|v| v.abs())
            .collect(),
    );
    let part = |label: &str| -> &'static str {
        if label.starts_with("slicing_module") {
            "slicing"
        } else if label.starts_with("bi_rnn") {
            "lstm"
        } else if label.starts_with("decoder") || label == "output" {
            "decoder"
        } else {
            "encoder"
        }
    };
    let options = RunOptions {
        taps: &[],
        profile: gpu.has_timestamps(),
    };
    exe.run(&[("rgb", &input)], &options)?;
    struct Sample {
        gpu: f64,
        wall: f64,
        parts: Vec<(String, f64)>,
        nodes: Vec<crate::graph::NodeTime>,
    }
    let mut samples = Vec::new();
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let out = exe.run(&[("rgb", &input)], &options)?;
        let wall = start.elapsed().as_secs_f64();
        let mut parts: Vec<(String, f64)> = ["encoder", "slicing", "lstm", "decoder"]
            .iter()
            .map(|p| (p.to_string(), 0.0))
            .collect();
        for t in &out.node_times {
            let p = part(&t.label);
            parts
                .iter_mut()
                .find(|(n, _)| n == p)
                .expect("known part")
                .1 += t.seconds;
        }
        let gpu = if out.node_times.is_empty() {
            wall
        } else {
            parts.iter().map(|p| p.1).sum()
        };
        let mut nodes = out.node_times;
        nodes.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
        samples.push(Sample {
            gpu,
            wall,
            parts,
            nodes,
        });
    }
    let mut walls: Vec<f64> = samples.iter().map(|s| s.wall).collect();
    walls.sort_by(f64::total_cmp);
    samples.sort_by(|a, b| a.gpu.total_cmp(&b.gpu));
    let median = samples.swap_remove(samples.len() / 2);
    let memory = exe.memory();
    Ok(ModelBench {
        name: format!("SliceNet-ResNet50 {}x{}", size[0], size[1]),
        flops: exe.graph().flops(),
        parts: median.parts,
        seconds: median.gpu,
        wall_seconds: walls[walls.len() / 2],
        peak_activation_bytes: memory.activation_bytes,
        weight_bytes: memory.weight_bytes,
        slowest: median.nodes,
    })
}
