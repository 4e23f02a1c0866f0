//! The pano-gpu command line.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use pano_gpu::Gpu;

#[derive(Parser)]
#[command(
    name = "pano-gpu",
    version,
    about = "Indoor 360° panoramas to depth and room layout on any GPU wgpu reaches"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the adapter, backend, driver and the limits and features pano-gpu uses.
    Info,
    /// Benchmarks (figures, not tests).
    Bench {
        /// GFLOP/s of the convolution and matrix kernels on ResNet-like shapes.
        #[arg(long)]
        kernels: bool,
        /// Timed runs per benchmark (the median is reported).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    match cli.command {
        Command::Info => {
            let gpu = Gpu::from_env()?;
            println!("{}", gpu.describe());
        }
        Command::Bench {
            kernels,
            runs,
            json,
        } => {
            anyhow::ensure!(kernels, "choose what to benchmark: --kernels");
            let gpu = Gpu::from_env()?;
            let results =
                pano_gpu::bench::kernels(&gpu, runs, |name| eprintln!("benchmarking {name} ..."))
                    .context("kernel benchmark")?;
            let adapter = format!("{} ({:?})", gpu.info().name, gpu.info().backend);
            if json {
                let rows: Vec<String> = results
                    .iter()
                    .map(|r| {
                        format!(
                            "    {{\"name\": {:?}, \"gflop\": {:.3}, \"median_s\": {:.6}, \"best_s\": {:.6}, \"median_gflops\": {:.2}, \"best_gflops\": {:.2}, \"timer\": {:?}}}",
                            r.name,
                            r.flops as f64 / 1e9,
                            r.seconds,
                            r.best_seconds,
                            r.gflops(),
                            r.best_gflops(),
                            r.timer
                        )
                    })
                    .collect();
                println!(
                    "{{\n  \"adapter\": {adapter:?},\n  \"kernels\": [\n{}\n  ]\n}}",
                    rows.join(",\n")
                );
            } else {
                println!("adapter: {adapter}");
                println!(
                    "{:<48} {:>7} {:>10} {:>10} {:>8} {:>8}",
                    "kernel", "GFLOP", "median ms", "best ms", "GFLOP/s", "best"
                );
                for r in &results {
                    println!(
                        "{:<48} {:>7.3} {:>10.2} {:>10.2} {:>8.2} {:>8.2}",
                        r.name,
                        r.flops as f64 / 1e9,
                        r.seconds * 1e3,
                        r.best_seconds * 1e3,
                        r.gflops(),
                        r.best_gflops()
                    );
                }
                if let Some(r) = results.first() {
                    println!("timer: {}", r.timer);
                }
            }
        }
    }
    Ok(())
}
