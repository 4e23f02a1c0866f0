//! `pano-gpu convert`: PyTorch checkpoints to safetensors.

use std::path::PathBuf;

use anyhow::Result;

use crate::batch::check_outputs;

/// Convert a PyTorch checkpoint (.pth/.pt: zip or legacy format, the authors'
/// {'kwargs', 'state_dict'} or a bare state dict, DataParallel's `module.` prefix)
/// into the safetensors the other commands read, after checking every tensor
/// against the model it belongs to. No Python needed.
#[derive(clap::Args)]
pub struct Args {
    checkpoint: PathBuf,
    /// The safetensors file to write.
    #[arg(short, long)]
    output: PathBuf,
    /// Store f16 (half the size) instead of f32.
    #[arg(long)]
    half: bool,
    /// Replace the output file if it exists.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        checkpoint,
        output,
        half,
        overwrite,
    } = args;
    use pano_gpu::checkpoint::{self, Storage};
    check_outputs(
        &checkpoint,
        std::slice::from_ref(&output),
        overwrite,
        &["safetensors"],
    )?;
    let storage = if half { Storage::F16 } else { Storage::F32 };
    let c = checkpoint::convert(&checkpoint, &output, storage)?;
    println!(
        "{}: {} ({} tensors, {:.1} M parameters) -> {}",
        checkpoint.display(),
        c.identity.describe(),
        c.tensors,
        c.parameters as f64 / 1e6,
        output.display()
    );
    if !c.dropped.is_empty() {
        println!(
            "left out {} entries that are not weights (e.g. {})",
            c.dropped.len(),
            c.dropped[0]
        );
    }
    Ok(())
}
