//! `pano-gpu shaders`: the WGSL each kernel tier compiles, one file per pipeline
//! variant, exactly as compiled.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use pano_gpu::Tier;

/// Write every WGSL module a kernel tier compiles, exactly as compiled, one file per
/// pipeline variant (NAME.wgsl; NAME.subgroups.wgsl where devices with subgroups get
/// another), e.g. for a GPU compiler's statistics.
#[derive(clap::Args)]
pub struct Args {
    /// The tier: gpu (GPUs) or cpu (CPU drivers such as llvmpipe).
    #[arg(long, value_parser = parse_tier)]
    tier: Tier,
    /// Output folder (created if missing).
    #[arg(short, long)]
    output: PathBuf,
    /// Replace files that exist.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: Args) -> Result<()> {
    let variants = pano_gpu::kernels::variants(args.tier);
    let path = |name: &str| args.output.join(format!("{name}.wgsl"));
    if !args.overwrite
        && let Some(p) = variants.iter().map(|(n, _)| path(n)).find(|p| p.exists())
    {
        bail!("{} exists (pass --overwrite to replace it)", p.display());
    }
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    for (name, source) in &variants {
        pano_gpu::io::write_file(&path(name), source.as_bytes())?;
    }
    println!(
        "wrote {} {} tier modules to {}",
        variants.len(),
        args.tier.name(),
        args.output.display()
    );
    Ok(())
}

fn parse_tier(name: &str) -> Result<Tier, String> {
    Tier::parse(name).ok_or_else(|| format!("{name}: use gpu or cpu"))
}
