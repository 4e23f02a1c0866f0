//! Kernel benchmarks (`pano-gpu bench --kernels`): GFLOP/s and GB/s of the kernels on
//! the shapes that dominate the models, beside the driver's own copy and FMA ceilings
//! measured in the same run, timed by GPU timestamps where the adapter has them, else
//! by wall clock around submit-and-wait.

use std::time::Instant;

use crate::error::Result;
use crate::geometry::gravity::Tilt;
use crate::gpu::{Gpu, Tier};
use crate::graph::{Executable, Graph, RunOptions};
use crate::kernels::ceiling::Ceiling;
use crate::kernels::conv2d::Conv2d;
use crate::kernels::lstm::LstmLayer;
use crate::kernels::{Activation, PadMode};
use crate::layers::attention;
use crate::models::deep3dlayout::Deep3DLayout;
use crate::models::dpc::Dpc;
use crate::models::slicenet::SliceNet;
use crate::models::{self, Model, Network};
use crate::tensor::{HostTensor, round_to_halves, seeded_values};
use crate::weights::WeightSource;

/// One measured kernel.
#[derive(Clone, Debug)]
pub struct KernelBench {
    /// The kernel and its shape, e.g. `conv2d 3x3 256->256 at 64x128`.
    pub name: String,
    /// Floating-point operations of one run (multiply-adds count two).
    pub flops: u64,
    /// Bytes one run must move at the least: every node's inputs read and output
    /// written once, the weights read once.
    pub bytes: u64,
    /// Median seconds per run of the measured nodes.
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

    /// GB/s moved by the median run.
    pub fn gbps(&self) -> f64 {
        self.bytes as f64 / self.seconds / 1e9
    }

    /// The median run's share of its roofline under `ceilings`: of the FMA ceiling or
    /// of what the copy ceiling lets through at this kernel's FLOP per byte, whichever
    /// is lower; for a kernel without FLOPs, its GB/s over the copy's.
    pub fn roofline_share(&self, ceilings: &Ceilings) -> f64 {
        if self.flops == 0 {
            return self.gbps() / ceilings.copy_gbps;
        }
        let intensity = self.flops as f64 / self.bytes.max(1) as f64;
        let bound = ceilings.fma_gflops.min(intensity * ceilings.copy_gbps);
        self.gflops() / bound
    }
}

/// The driver's ceilings, measured in the same run as the kernels.
#[derive(Clone, Copy, Debug)]
pub struct Ceilings {
    /// GB/s of a vec4 copy (bytes read plus bytes written), median.
    pub copy_gbps: f64,
    /// GFLOP/s of register-only FMA chains, median.
    pub fma_gflops: f64,
}

/// The kernel rows and the ceilings they are read against.
#[derive(Clone, Debug)]
pub struct KernelReport {
    /// The driver's ceilings measured before the kernels.
    pub ceilings: Ceilings,
    /// The ceiling probes themselves first, then every kernel.
    pub kernels: Vec<KernelBench>,
}

struct ConvShape {
    name: &'static str,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    groups: usize,
}

const CONV_SHAPES: [ConvShape; 5] = [
    ConvShape {
        name: "conv2d 3x3 256->256 at 64x128",
        cin: 256,
        cout: 256,
        h: 64,
        w: 128,
        k: 3,
        stride: 1,
        groups: 1,
    },
    ConvShape {
        name: "conv2d 1x1 1024->256 at 32x64",
        cin: 1024,
        cout: 256,
        h: 32,
        w: 64,
        k: 1,
        stride: 1,
        groups: 1,
    },
    ConvShape {
        name: "conv2d 7x7 s2 3->64 from 512x1024",
        cin: 3,
        cout: 64,
        h: 512,
        w: 1024,
        k: 7,
        stride: 2,
        groups: 1,
    },
    // DPC's layer-1 gates at 1024x2048 (memory-bound: 2 FLOP per tap).
    ConvShape {
        name: "depthwise 3x3 64 channels at 256x512",
        cin: 64,
        cout: 64,
        h: 256,
        w: 512,
        k: 3,
        stride: 1,
        groups: 64,
    },
    ConvShape {
        name: "depthwise 7x7 64 channels at 256x512",
        cin: 64,
        cout: 64,
        h: 256,
        w: 512,
        k: 7,
        stride: 1,
        groups: 64,
    },
];

/// Runs the ceiling probes, then every kernel benchmark whose name contains `only`
/// (all without it), each `runs` times after one warm-up run; `progress` hears each
/// name as it starts.
pub fn kernels(
    gpu: &Gpu,
    runs: usize,
    only: Option<&str>,
    mut progress: impl FnMut(&str),
) -> Result<KernelReport> {
    let mut probes = Vec::new();
    // 8 Mi floats (32 MiB) copied, the size of the depthwise rows' input and output,
    // where a binding holds them.
    let len = (8usize << 20).min(gpu.max_binding() as usize / 4 / 1024 * 1024);
    for (name, ceiling, len) in [
        ("ceiling: copy (vec4 loads and stores)", Ceiling::Copy, len),
        (
            "ceiling: FMA chains (4 vec4 chains a lane)",
            Ceiling::Fma { iterations: 1024 },
            1 << 18,
        ),
    ] {
        progress(name);
        let mut g = Graph::new();
        let x = g.input("x", &[len])?;
        let y = g.ceiling("probe", x, ceiling)?;
        g.output(y);
        let input = HostTensor::new(&[len], seeded_values(6, len));
        probes.push(time_graph(gpu, g, name, &input, runs, None)?);
    }
    let ceilings = Ceilings {
        copy_gbps: probes[0].gbps(),
        fma_gflops: probes[1].gflops(),
    };
    let mut results = probes;
    let mut wanted = |name: &str| {
        let yes = only.is_none_or(|o| name.contains(o));
        if yes {
            progress(name);
        }
        yes
    };
    for s in CONV_SHAPES.iter().filter(|s| wanted(s.name)) {
        let mut g = Graph::new();
        let x = g.input("x", &[1, s.cin, s.h, s.w])?;
        let weight = seeded_values(1, s.cout * s.cin / s.groups * s.k * s.k);
        let bias = seeded_values(2, s.cout);
        let conv = Conv2d {
            weight: &weight,
            weight_shape: [s.cout, s.cin / s.groups, s.k, s.k],
            bias: Some(&bias),
            stride: [s.stride; 2],
            groups: s.groups,
            padding: [s.k / 2; 2],
            padding_end: None,
            pad_mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Relu,
            ..Default::default()
        };
        let y = g.conv2d("conv", x, &conv)?;
        g.output(y);
        let input = HostTensor::new(&[1, s.cin, s.h, s.w], seeded_values(3, s.cin * s.h * s.w));
        results.push(time_graph(gpu, g, s.name, &input, runs, None)?);
    }
    let square = HostTensor::new(&[1024, 1024], seeded_values(5, 1024 * 1024));
    let name = "linear 1024x1024 * 1024x1024 (matmul 1024^3)";
    if wanted(name) {
        let mut g = Graph::new();
        let x = g.input("x", &[1024, 1024])?;
        let weight = seeded_values(4, 1024 * 1024);
        let y = g.linear("linear", x, &weight, None, Activation::Identity)?;
        g.output(y);
        results.push(time_graph(gpu, g, name, &square, runs, None)?);
    }
    let name = "matmul of two activations 1024^3 (attention)";
    if wanted(name) {
        let mut g = Graph::new();
        let x = g.input("x", &[1024, 1024])?;
        let y = g.matmul("matmul", x, x, true, 1.0)?;
        g.output(y);
        results.push(time_graph(gpu, g, name, &square, runs, None)?);
    }
    for (name, weights) in [
        (LSTM_ROW, RandomWeights::Floats),
        (LSTM_HALVES_ROW, RandomWeights::Halves),
    ] {
        if wanted(name) {
            results.push(lstm_recurrence(gpu, name, weights, runs)?);
        }
    }
    for (model, tokens) in [
        ("DPC", attention_input::<Dpc>("attention:encoded")?),
        (
            "Deep3DLayout stage 1",
            attention_input::<Deep3DLayout>("p2m.stages.1:encoded")?,
        ),
    ] {
        let [len, e] = tokens;
        let name = format!("attention layer L={len} E={e} ({model} at 512x1024)");
        if !wanted(&name) {
            continue;
        }
        let source = WeightSource::random(8);
        let mut g = Graph::new();
        let x = g.input("x", &[len, e])?;
        // Both networks' published layer: 4 heads, feed-forward width 2048.
        let y = attention::prenorm_encoder_layer(&mut g, &source.root().pp("layer"), x, 4, 2048)?;
        g.output(y);
        let input = HostTensor::new(&[len, e], seeded_values(9, len * e));
        results.push(time_graph(gpu, g, &name, &input, runs, None)?);
    }
    Ok(KernelReport {
        ceilings,
        kernels: results,
    })
}

const LSTM_ROW: &str = "LSTM recurrence H=512, 512 steps (SliceNet at 256x512)";
const LSTM_HALVES_ROW: &str = "LSTM recurrence H=512, 512 steps, weights halves";

/// SliceNet's first LSTM layer at 256x512 (512 steps, H = 512, 1024 features in):
/// the recurrence alone, its recurrent weights `weights`.
fn lstm_recurrence(
    gpu: &Gpu,
    name: &str,
    weights: RandomWeights,
    runs: usize,
) -> Result<KernelBench> {
    let (steps, input, h) = (512, 1024, 512);
    let w_ih = seeded_values(20, 4 * h * input);
    let mut w_hh = seeded_values(21, 4 * h * h);
    if weights == RandomWeights::Halves {
        round_to_halves(&mut w_hh);
    }
    let bias = seeded_values(22, 4 * h);
    let layer = LstmLayer {
        hidden: h,
        weight_ih: [&w_ih, &w_ih],
        weight_hh: [&w_hh, &w_hh],
        bias_ih: [&bias, &bias],
        bias_hh: [&bias, &bias],
    };
    let mut g = Graph::new();
    let x = g.input("x", &[steps, input])?;
    let y = g.lstm_bidirectional("lstm", x, &layer)?;
    g.output(y);
    let input = HostTensor::new(&[steps, input], seeded_values(23, steps * input));
    let mut bench = time_graph(gpu, g, name, &input, runs, Some("lstm"))?;
    // Both directions' W_hh once (8 MiB as floats: it stays in the CPU's caches across
    // steps, as measured: counting it at every step put the row at 7x the copy
    // ceiling), and per step the input projections read and the outputs written.
    let packed = weights == RandomWeights::Halves && gpu.tier() == Tier::Cpu && gpu.halves();
    let w_hh_bytes = 2 * 4 * h * h * if packed { 2 } else { 4 };
    bench.bytes = (w_hh_bytes + steps * (8 * h + 2 * h) * 4) as u64;
    Ok(bench)
}

/// The `[L, E]` shape of tensor `name`, the attention layer's input, in network `N`'s
/// graph at 512x1024.
fn attention_input<N: Network>(name: &str) -> Result<[usize; 2]> {
    let (graph, _) = random_network::<N>([512, 1024], RandomWeights::Floats)?;
    let id = graph
        .tensor(name)
        .ok_or_else(|| crate::error::Error::shape(name, "no such tensor in the network"))?;
    match *graph.shape(id) {
        [l, e] => Ok([l, e]),
        ref s => Err(crate::error::Error::shape(
            name,
            format!("expected [L, E], got {s:?}"),
        )),
    }
}

/// Times graph `graph` over input "x": median of `runs`, of the node labelled `only`
/// where given and the adapter has timestamps (else of the whole graph, whose FLOPs
/// are then counted), and the bytes its nodes and weights move at the least.
fn time_graph(
    gpu: &Gpu,
    graph: Graph,
    name: &str,
    input: &HostTensor,
    runs: usize,
    only: Option<&str>,
) -> Result<KernelBench> {
    let profile = gpu.has_timestamps();
    let counted = |label: &str| !profile || only.is_none_or(|o| o == label);
    let flops = graph
        .nodes
        .iter()
        .filter(|n| counted(&n.label))
        .map(|n| n.flops)
        .sum();
    let bytes = graph.least_traffic_bytes();
    let exe = Executable::new(gpu, graph)?;
    let options = RunOptions::default().profile(profile);
    exe.run(&[("x", input)], &options)?;
    let mut times = Vec::new();
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let out = exe.run(&[("x", input)], &options)?;
        let wall = start.elapsed().as_secs_f64();
        times.push(if profile {
            out.node_times
                .iter()
                .filter(|t| counted(&t.label))
                .map(|t| t.seconds)
                .sum()
        } else {
            wall
        });
    }
    times.sort_by(f64::total_cmp);
    Ok(KernelBench {
        name: name.to_string(),
        flops,
        bytes,
        seconds: times[times.len() / 2],
        best_seconds: times[0],
        timer: if profile {
            "gpu timestamps"
        } else {
            "wall clock"
        },
    })
}

/// The published network `N` at `size` with seeded random weights, and seeded inputs:
/// RGB in [0, 1], sparse depth at about 2% of the pixels (the speed does not depend on
/// the values).
fn random_network<N: Network>(
    size: [usize; 2],
    weights: RandomWeights,
) -> Result<(Graph, Vec<(&'static str, HostTensor)>)> {
    let config = N::published(size)?;
    let source = match weights {
        RandomWeights::Floats => WeightSource::random(7),
        RandomWeights::Halves => WeightSource::random_halves(7),
    };
    let graph = models::graph::<N>(&source, &config, Tilt::default())?;
    let inputs = N::inputs(&config)
        .into_iter()
        .enumerate()
        .map(|(i, input)| {
            let n = input.shape.iter().product();
            let values = seeded_values(11 + i as u64, n).into_iter();
            let values = if input.depth {
                let sample = |v: f32| {
                    if v.abs() < 0.02 {
                        1.0 + 4.0 * v.abs()
                    } else {
                        0.0
                    }
                };
                values.map(sample).collect()
            } else {
                values.map(f32::abs).collect()
            };
            (input.name, HostTensor::new(&input.shape, values))
        })
        .collect();
    Ok((graph, inputs))
}

/// GPU time and work of one part of a model.
#[derive(Clone, Debug)]
pub struct PartTime {
    /// The part, as the network names it ([`Network::PARTS`]).
    pub name: String,
    /// GPU seconds of its nodes in one run (wall clock is not split into parts: 0
    /// without timestamps).
    pub seconds: f64,
    /// Floating-point operations of its nodes (multiply-adds count two).
    pub flops: u64,
}

/// One model benchmark: end-to-end GPU time and its split into parts.
#[derive(Clone, Debug)]
pub struct ModelBench {
    /// The network's CLI name ([`Model::name`]).
    pub name: String,
    /// The input panorama's `[height, width]` in pixels.
    pub size: [usize; 2],
    /// Floating-point operations of one run (multiply-adds count two).
    pub flops: u64,
    /// The parts of the median run, in graph order.
    pub parts: Vec<PartTime>,
    /// Median seconds of a run on the GPU: the sum of the parts' GPU times, or the
    /// wall clock where the adapter has no timestamps.
    pub seconds: f64,
    /// Wall-clock seconds of a whole run (upload, submission, read-back), median.
    pub wall_seconds: f64,
    /// Seconds to build the graph and upload the weights.
    pub build_seconds: f64,
    /// Bytes of the shared activation buffers: the peak the memory plan needs
    /// ([`crate::MemoryReport::activation_bytes`]).
    pub peak_activation_bytes: u64,
    /// Bytes of weights and other constants on the device.
    pub weight_bytes: u64,
    /// Bytes of the nodes' shared working memory, buffers and textures
    /// ([`crate::MemoryReport::scratch_bytes`], `texel_scratch_bytes`).
    pub scratch_bytes: u64,
    /// The nodes of the median run, slowest first.
    pub slowest: Vec<crate::graph::NodeTime>,
}

impl ModelBench {
    /// Activations, weights and scratch: the GPU memory the model holds.
    pub fn peak_bytes(&self) -> u64 {
        self.peak_activation_bytes + self.weight_bytes + self.scratch_bytes
    }
}

/// The values of a benchmark's seeded random weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RandomWeights {
    /// Floats, as the authors' checkpoints hold them.
    Floats,
    /// Rounded to halves, as the shipped files and `convert --half` hold them.
    Halves,
}

impl RandomWeights {
    /// What the values are, as reports name them: `floats` or `halves`.
    pub fn name(self) -> &'static str {
        match self {
            RandomWeights::Floats => "floats",
            RandomWeights::Halves => "halves",
        }
    }
}

/// `model` at `size` with seeded random `weights`: `runs` timed runs after a warm-up,
/// split into the model's parts by the nodes' labels. A size the model cannot take is
/// an error naming the reason. `progress` hears of each stage.
pub fn model(
    gpu: &Gpu,
    model: Model,
    size: [usize; 2],
    weights: RandomWeights,
    runs: usize,
    progress: impl FnMut(&str),
) -> Result<ModelBench> {
    match model {
        Model::SliceNet => network::<SliceNet>(gpu, size, weights, runs, progress),
        Model::Dpc => network::<Dpc>(gpu, size, weights, runs, progress),
        Model::Layout => network::<Deep3DLayout>(gpu, size, weights, runs, progress),
    }
}

fn network<N: Network>(
    gpu: &Gpu,
    size: [usize; 2],
    weights: RandomWeights,
    runs: usize,
    mut progress: impl FnMut(&str),
) -> Result<ModelBench> {
    let start = Instant::now();
    progress(&format!(
        "building with random weights as {}",
        weights.name()
    ));
    let (graph, inputs) = random_network::<N>(size, weights)?;
    let exe = Executable::new(gpu, graph)?;
    let build_seconds = start.elapsed().as_secs_f64();
    let inputs: Vec<(&str, &HostTensor)> = inputs.iter().map(|(n, t)| (*n, t)).collect();
    let options = RunOptions::default().profile(gpu.has_timestamps());
    progress("warm-up run");
    exe.run(&inputs, &options)?;
    struct Sample {
        gpu: f64,
        wall: f64,
        parts: Vec<PartTime>,
        nodes: Vec<crate::graph::NodeTime>,
    }
    let mut samples = Vec::new();
    let runs = runs.max(1);
    for i in 0..runs {
        progress(&format!("run {}/{runs}", i + 1));
        let start = Instant::now();
        let out = exe.run(&inputs, &options)?;
        let wall = start.elapsed().as_secs_f64();
        let mut parts: Vec<PartTime> = N::PARTS
            .iter()
            .map(|(p, _)| PartTime {
                name: p.to_string(),
                seconds: 0.0,
                flops: 0,
            })
            .collect();
        for t in &out.node_times {
            let p = N::part_of(&t.label);
            let part = parts.iter_mut().find(|x| x.name == p).expect("known part");
            part.seconds += t.seconds;
            part.flops += t.flops;
        }
        let gpu = if out.node_times.is_empty() {
            wall
        } else {
            parts.iter().map(|p| p.seconds).sum()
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
        name: N::MODEL.name().to_string(),
        size,
        flops: exe.graph().flops(),
        parts: median.parts,
        seconds: median.gpu,
        wall_seconds: walls[walls.len() / 2],
        build_seconds,
        peak_activation_bytes: memory.activation_bytes,
        weight_bytes: memory.weight_bytes,
        scratch_bytes: memory.scratch_bytes + memory.texel_scratch_bytes,
        slowest: median.nodes,
    })
}
