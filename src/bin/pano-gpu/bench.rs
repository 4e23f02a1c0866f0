//! `pano-gpu bench`: the kernels' and the models' figures, as tables or JSON.

use anyhow::{Context, Result};
use serde_json::{Value, json};

use pano_gpu::Gpu;
use pano_gpu::bench::RandomWeights;

use crate::args::{parse_size, print_json};

/// Benchmarks (figures, not tests).
#[derive(clap::Args)]
pub struct Args {
    /// GFLOP/s, GB/s and roofline share of the kernels on the models' shapes, beside
    /// the driver's copy and FMA ceilings measured in the same run.
    #[arg(long)]
    kernels: bool,
    /// The networks to run with seeded random weights (no files needed):
    /// slicenet, dpc, layout or all (the default without --kernels).
    #[arg(long)]
    model: Option<String>,
    /// Input size HxW of the networks.
    #[arg(long, default_value = "512x1024")]
    res: String,
    /// With --model: also list the N slowest nodes.
    #[arg(long, default_value_t = 0)]
    nodes: usize,
    /// With --kernels: only the kernels whose name contains this text (the ceilings
    /// always run), e.g. "depthwise".
    #[arg(long)]
    only: Option<String>,
    /// With --model: draw the random weights as halves, as the shipped files and
    /// `convert --half` hold them (the LSTM then reads its recurrent weights packed,
    /// two halves a float), instead of floats as the authors' checkpoints hold them.
    #[arg(long)]
    half_weights: bool,
    /// Timed runs per benchmark (the median is reported).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        kernels,
        model,
        res,
        nodes,
        only,
        half_weights,
        runs,
        json,
    } = args;
    let gpu = Gpu::from_env()?;
    if !kernels || model.is_some() {
        let models = match model.as_deref().unwrap_or("all") {
            "all" => pano_gpu::models::Model::ALL.to_vec(),
            name => vec![pano_gpu::models::Model::parse(name).with_context(|| {
                format!("--model {name}: available: slicenet, dpc, layout, all")
            })?],
        };
        let size = parse_size(&res)?;
        let weights = if half_weights {
            RandomWeights::Halves
        } else {
            RandomWeights::Floats
        };
        bench_models(&gpu, &models, size, weights, runs, nodes, json);
        if !kernels {
            return Ok(());
        }
    }
    let report = pano_gpu::bench::kernels(&gpu, runs, only.as_deref(), |name| {
        eprintln!("benchmarking {name} ...")
    })
    .context("kernel benchmark")?;
    if let Some(text) = &only
        && report
            .kernels
            .iter()
            .all(|r| r.name.starts_with("ceiling:"))
    {
        anyhow::bail!("--only {text:?}: no kernel benchmark's name contains it");
    }
    let adapter = adapter_name(&gpu);
    let ceilings = report.ceilings;
    if json {
        let rows: Vec<serde_json::Value> = report
            .kernels
            .iter()
            .map(|r| {
                serde_json::json!({
                    "name": r.name,
                    "gflop": r.flops as f64 / 1e9,
                    "mb": r.bytes as f64 / 1e6,
                    "median_s": r.seconds,
                    "best_s": r.best_seconds,
                    "median_gflops": r.gflops(),
                    "best_gflops": r.best_gflops(),
                    "median_gbps": r.gbps(),
                    "roofline_share": r.roofline_share(&ceilings),
                    "timer": r.timer,
                })
            })
            .collect();
        let report = json!({
            "adapter": adapter,
            "tier": gpu.tier().name(),
            "copy_ceiling_gbps": ceilings.copy_gbps,
            "fma_ceiling_gflops": ceilings.fma_gflops,
            "kernels": rows,
        });
        print_json(&report);
    } else {
        println!("adapter: {adapter}, {} tier", gpu.tier().name());
        println!(
            "ceilings measured now: copy {:.2} GB/s, FMA {:.2} GFLOP/s",
            ceilings.copy_gbps, ceilings.fma_gflops
        );
        println!(
            "{:<58} {:>7} {:>8} {:>10} {:>8} {:>7} {:>9}",
            "kernel", "GFLOP", "MB", "median ms", "GFLOP/s", "GB/s", "roofline"
        );
        for r in &report.kernels {
            println!(
                "{:<58} {:>7.3} {:>8.1} {:>10.2} {:>8.2} {:>7.2} {:>8.0}%",
                r.name,
                r.flops as f64 / 1e9,
                r.bytes as f64 / 1e6,
                r.seconds * 1e3,
                r.gflops(),
                r.gbps(),
                100.0 * r.roofline_share(&ceilings)
            );
        }
        if let Some(r) = report.kernels.first() {
            println!(
                "timer: {}; roofline: the lower of the FMA ceiling and the copy ceiling x FLOP per byte",
                r.timer
            );
        }
    }
    Ok(())
}

/// Runs each model's benchmark and prints it; a model that cannot run at `size` is
/// reported with the reason and the others still run.
pub fn bench_models(
    gpu: &Gpu,
    models: &[pano_gpu::models::Model],
    size: [usize; 2],
    weights: RandomWeights,
    runs: usize,
    nodes: usize,
    json: bool,
) {
    let adapter = adapter_name(gpu);
    let values = weights.name();
    let mut rows = Vec::new();
    if !json {
        println!(
            "adapter: {adapter}, {} tier, random weights as {values}",
            gpu.tier().name()
        );
    }
    for &m in models {
        let [h, w] = size;
        let result = pano_gpu::bench::model(gpu, m, size, weights, runs, |stage| {
            eprintln!("{} {h}x{w}: {stage} ...", m.name())
        });
        match result {
            Ok(b) if json => rows.push(model_bench_json(&b)),
            Ok(b) => print_model_bench(&b, nodes),
            Err(e) if json => rows.push(json!({
                "model": m.name(),
                "res": format!("{h}x{w}"),
                "error": e.to_string(),
            })),
            Err(e) => println!("{} cannot run at {h}x{w}: {e}", m.name()),
        }
    }
    if json {
        let report = json!({
            "adapter": adapter,
            "tier": gpu.tier().name(),
            "weights": values,
            "models": rows,
        });
        print_json(&report);
    }
}

fn model_bench_json(b: &pano_gpu::bench::ModelBench) -> Value {
    let parts: Vec<Value> = b
        .parts
        .iter()
        .map(|p| json!({"part": p.name, "gpu_s": p.seconds, "gflop": p.flops as f64 / 1e9}))
        .collect();
    json!({
        "model": b.name,
        "res": format!("{}x{}", b.size[0], b.size[1]),
        "gflop": b.flops as f64 / 1e9,
        "gpu_s": b.seconds,
        "wall_s": b.wall_seconds,
        "build_s": b.build_seconds,
        "parts": parts,
        "peak_gpu_bytes": b.peak_bytes(),
        "activation_bytes": b.peak_activation_bytes,
        "weight_bytes": b.weight_bytes,
        "scratch_bytes": b.scratch_bytes,
    })
}

fn print_model_bench(b: &pano_gpu::bench::ModelBench, nodes: usize) {
    let mib = |bytes: u64| bytes as f64 / (1 << 20) as f64;
    let rate = |flops: u64, s: f64| flops as f64 / s.max(1e-12) / 1e9;
    println!(
        "{} {}x{}: {:.1} GFLOP",
        b.name,
        b.size[0],
        b.size[1],
        b.flops as f64 / 1e9
    );
    println!(
        "  GPU time {:.3} s ({:.2} GFLOP/s), wall {:.3} s per run, build {:.1} s",
        b.seconds,
        rate(b.flops, b.seconds),
        b.wall_seconds,
        b.build_seconds
    );
    for p in &b.parts {
        println!(
            "  {:<10} {:>8.3} s {:>8.1} GFLOP {:>7.2} GFLOP/s",
            p.name,
            p.seconds,
            p.flops as f64 / 1e9,
            rate(p.flops, p.seconds)
        );
    }
    println!(
        "  GPU memory {:.0} MiB: activations {:.0} (peak, shared buffers), weights {:.0}, scratch {:.0}",
        mib(b.peak_bytes()),
        mib(b.peak_activation_bytes),
        mib(b.weight_bytes),
        mib(b.scratch_bytes)
    );
    for t in b.slowest.iter().take(nodes) {
        println!(
            "  {:>9.2} ms {:>7.2} GFLOP/s  {}",
            t.seconds * 1e3,
            rate(t.flops, t.seconds),
            t.label
        );
    }
}

/// The adapter's name and backend, as every report names it.
fn adapter_name(gpu: &Gpu) -> String {
    format!("{} ({:?})", gpu.info().name, gpu.info().backend)
}
