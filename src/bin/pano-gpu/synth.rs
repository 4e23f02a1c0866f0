//! `pano-gpu synth`: synthetic rooms and their panoramas.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::args::parse_size;

/// Synthetic furnished rooms and their panoramas, ray cast: per scene NAME.png
/// (RGB), NAME_depth.exr (range, metres), NAME_layout.obj (the room's closed
/// bounding surfaces, network axes, camera at the origin) and NAME.json (the
/// parameters). Deterministic for a seed.
#[derive(clap::Args)]
pub struct Args {
    /// Number of scenes.
    #[arg(long)]
    count: usize,
    /// Panorama size HxW (2:1).
    #[arg(long, default_value = "256x512")]
    res: String,
    /// Seed of the set: sets with different seeds share no scene.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Index of the first scene (to extend a set).
    #[arg(long, default_value_t = 0)]
    start: u64,
    /// Output folder (created if missing).
    #[arg(short, long)]
    output: PathBuf,
    /// Replace files that exist.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: Args) -> Result<()> {
    let size = parse_size(&args.res)?;
    synth(
        args.count,
        size,
        args.seed,
        args.start,
        &args.output,
        args.overwrite,
    )
}

/// `pano-gpu synth`: scenes are generated on all cores one after another while a
/// second thread encodes and writes the previous ones.
fn synth(
    count: usize,
    size: [usize; 2],
    seed: u64,
    start: u64,
    dir: &Path,
    overwrite: bool,
) -> Result<()> {
    use pano_gpu::synth;
    let stems: Vec<(u64, String)> = (start..start + count as u64)
        .map(|i| (i, format!("room_{i:06}")))
        .collect();
    if !overwrite {
        for (_, stem) in &stems {
            if let Some(p) = synth::paths(dir, stem).iter().find(|p| p.exists()) {
                bail!("{} exists (pass --overwrite to replace it)", p.display());
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let bar = indicatif::ProgressBar::new(count as u64);
    let started = std::time::Instant::now();
    std::thread::scope(|s| -> Result<()> {
        let (send, receive) = std::sync::mpsc::sync_channel::<(String, synth::Sample)>(2);
        let writer = s.spawn(move || -> Result<()> {
            for (stem, sample) in receive {
                sample.write(dir, &stem)?;
            }
            Ok(())
        });
        for (i, stem) in &stems {
            let sample = synth::generate(synth::scene_seed(seed, *i), size)
                .with_context(|| format!("scene {stem} (seed {seed})"))?;
            if send.send((stem.clone(), sample)).is_err() {
                break;
            }
            bar.inc(1);
        }
        drop(send);
        writer.join().expect("the writer does not panic")
    })?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{count} scenes at {}x{} in {}: {seconds:.1} s, {:.2} scenes/s",
        size[0],
        size[1],
        dir.display(),
        count as f64 / seconds
    );
    Ok(())
}
