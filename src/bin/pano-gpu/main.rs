//! The pano-gpu command line: one module per command, each with its `Args` and `run`.

use anyhow::Result;
use clap::{Parser, Subcommand};

use pano_gpu::Gpu;

mod args;
mod batch;
mod bench;
mod complete;
mod convert;
mod depth;
mod eval;
mod layout;
mod shaders;
mod simulate;
mod synth;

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
    /// Dense depth (metres) from equirectangular panoramas with SliceNet.
    Depth(depth::Args),
    /// Dense depth (metres) from RGB plus optional sparse depth with DPC.
    Complete(complete::Args),
    /// Sparse depth as a sensor would give it, from a dense depth map.
    Simulate(simulate::Args),
    /// A closed 3D room mesh (metres) from each panorama with Deep3DLayout.
    Layout(layout::Args),
    /// The papers' metrics against ground truth: depth maps or room layouts, one file
    /// or matching folders (files paired by name without extension).
    Eval {
        #[command(subcommand)]
        what: eval::Eval,
    },
    /// Convert a PyTorch checkpoint (.pth/.pt: zip or legacy format, the authors'
    /// {'kwargs', 'state_dict'} or a bare state dict, DataParallel's `module.` prefix)
    /// into the safetensors the other commands read, after checking every tensor
    /// against the model it belongs to. No Python needed.
    Convert(convert::Args),
    /// Synthetic furnished rooms and their panoramas, ray cast: per scene NAME.png
    /// (RGB), NAME_depth.exr (range, metres), NAME_layout.obj (the room's closed
    /// bounding surfaces, network axes, camera at the origin) and NAME.json (the
    /// parameters). Deterministic for a seed.
    Synth(synth::Args),
    /// Benchmarks (figures, not tests).
    Bench(bench::Args),
    /// Write every WGSL module a kernel tier compiles, exactly as compiled, one file
    /// per pipeline variant.
    Shaders(shaders::Args),
}

fn main() -> Result<()> {
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { pano_gpu::gpu::quiet_headless_vulkan() };
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    match Cli::parse().command {
        Command::Info => println!("{}", Gpu::from_env()?.describe()),
        Command::Depth(args) => depth::run(args)?,
        Command::Complete(args) => complete::run(args)?,
        Command::Simulate(args) => simulate::run(args)?,
        Command::Layout(args) => layout::run(args)?,
        Command::Eval { what } => eval::evaluate(what)?,
        Command::Convert(args) => convert::run(args)?,
        Command::Synth(args) => synth::run(args)?,
        Command::Bench(args) => bench::run(args)?,
        Command::Shaders(args) => shaders::run(args)?,
    }
    Ok(())
}
