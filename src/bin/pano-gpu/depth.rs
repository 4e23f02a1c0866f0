//! `pano-gpu depth`: SliceNet over panoramas.

use std::path::PathBuf;

use anyhow::Result;

use pano_gpu::io::DepthMap;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::{Gpu, WeightSource};

use crate::args::{DepthOutputs, GravityArgs, Panoramas, TtaArgs, parse_size, read_panorama};
use crate::batch;

/// Dense depth (metres) from equirectangular panoramas with SliceNet.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    panoramas: Panoramas,
    /// SliceNet weights (safetensors, the authors' key names).
    #[arg(long)]
    weights: PathBuf,
    #[command(flatten)]
    out: DepthOutputs,
    /// Accept an input that is not 2:1 (it is resized to the model's size anyway).
    #[arg(long)]
    any_aspect: bool,
    /// Input size HxW, for weights made for another size than 256x512 or 512x1024.
    #[arg(long)]
    size: Option<String>,
    #[command(flatten)]
    gravity: GravityArgs,
    #[command(flatten)]
    tta: TtaArgs,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        panoramas: Panoramas { images },
        weights,
        out,
        any_aspect,
        size,
        gravity,
        tta,
    } = args;
    let jobs = out.jobs(&images)?;
    let gpu = Gpu::from_env()?;
    let tilt = gravity.tilt();
    // Built at the first image, so that a bad single input fails before.
    let mut net = None;
    batch::run(
        &jobs,
        out.overwrite,
        &DepthOutputs::KINDS,
        |job| read_panorama(&job.input, any_aspect),
        |rgb| {
            if net.is_none() {
                let w = pano_gpu::Weights::load(&weights)?;
                let mut config = SliceNet::config_of(&w)?;
                if let Some(s) = &size {
                    config = config.at_size(parse_size(s)?)?;
                }
                net = Some(SliceNet::new(&gpu, &WeightSource::file(&w), &config, tilt)?);
            }
            let net = net.as_ref().expect("built above");
            let [h, w] = net.size();
            let views = tta.views(w, tilt)?;
            let depth = TtaArgs::depth(&views, &[&rgb.to_tensor([h, w])], |x| net.predict(x[0]))?;
            Ok((rgb, DepthMap::from_tensor(&depth)))
        },
        |job, (rgb, depth)| out.write(depth, &rgb, job),
    )?;
    Ok(())
}
