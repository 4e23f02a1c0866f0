//! `pano-gpu complete`: DPC over panoramas and their sparse depth.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

use pano_gpu::io::{DepthMap, PngDepth, RgbImage};
use pano_gpu::models::dpc::Dpc;
use pano_gpu::{Gpu, WeightSource};

use crate::args::{
    DepthOutputs, GravityArgs, MaxRange, Panoramas, TtaArgs, parse_size, parse_unit, read_panorama,
};
use crate::batch;

/// Dense depth (metres) from RGB plus optional sparse depth with DPC.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    panoramas: Panoramas,
    /// Sparse depth registered to the image, same size: float EXR in metres (channel
    /// Y, Z, depth or R, else the first) or 16-bit PNG (see --sparse-unit); 0 = no
    /// sample; a map with a sample that is not finite or beyond --max-range is
    /// refused. With --out-dir, a folder holding each image's map under the image's
    /// name or view (NAME, NAME_depth; .exr or .png). Without it: pure prediction.
    #[arg(long)]
    sparse: Option<PathBuf>,
    #[command(flatten)]
    range: MaxRange,
    /// Encoding of a 16-bit sparse PNG: mm, cm, m, metres per step, matterport,
    /// stanford or structured3d.
    #[arg(long, default_value = "mm")]
    sparse_unit: String,
    /// Write the network's depth as it is. By default, with --sparse, the depth is
    /// anchored to the samples: scaled towards them (a few outliers among them count
    /// less), the correction spreading over the surfaces they lie on
    /// (pano_gpu::sparse::anchor).
    #[arg(long, requires = "sparse")]
    no_anchor: bool,
    /// DPC weights (safetensors, docs/networks/dpc.md's key names).
    #[arg(long)]
    weights: PathBuf,
    #[command(flatten)]
    out: DepthOutputs,
    /// Input size HxW, for weights made for another size than docs/networks/dpc.md's l = 2H.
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
        sparse,
        sparse_unit,
        range: MaxRange { max_range },
        no_anchor,
        weights,
        out,
        size,
        gravity,
        tta,
    } = args;
    let jobs = out.jobs(&images)?;
    let sparse_png = parse_unit(&sparse_unit)?;
    if let Some(path) = &sparse {
        batch::check_map_arg("--sparse", path, out.out_dir.as_deref())?;
    }
    let w = pano_gpu::Weights::load(&weights)?;
    let mut config = Dpc::config_of(&w)?;
    if let Some(s) = size {
        config.size = parse_size(&s)?;
    }
    let size = config.size;
    let gpu = Gpu::from_env()?;
    let views = tta.views(size[1], gravity.tilt())?;
    let net = Dpc::new(&gpu, &WeightSource::file(&w), &config, gravity.tilt())?;
    batch::run(
        &jobs,
        out.overwrite,
        &DepthOutputs::KINDS,
        |job| {
            let rgb = read_panorama(&job.input, false)?;
            let sparse_tensor = match &sparse {
                Some(path) => {
                    let path = batch::map_for(job, path, "sparse map")?;
                    read_sparse(&path, sparse_png, max_range, &rgb, size)?
                }
                None => pano_gpu::HostTensor::zeros(&[1, 1, size[0], size[1]]),
            };
            Ok((rgb, sparse_tensor))
        },
        |(rgb, sparse_tensor)| {
            let rgb_tensor = rgb.to_tensor(size);
            let depth = TtaArgs::depth(&views, &[&rgb_tensor, &sparse_tensor], |x| {
                net.predict(x[0], x[1])
            })?;
            let depth = DepthMap::from_tensor(&depth);
            let samples =
                (sparse.is_some() && !no_anchor).then(|| DepthMap::from_tensor(&sparse_tensor));
            Ok((rgb, depth, samples))
        },
        // Anchoring runs on the CPU, beside the next image's network.
        |job, (rgb, depth, samples)| match samples {
            Some(samples) => out.write(
                pano_gpu::sparse::anchor::anchor(&depth, &samples)?,
                &rgb,
                job,
            ),
            None => out.write(depth, &rgb, job),
        },
    )?;
    Ok(())
}

/// A sparse map registered to `rgb` (same size), as the model's `[1, 1, H, W]` input;
/// samples beyond `max_range` are refused.
fn read_sparse(
    path: &Path,
    png: PngDepth,
    max_range: f32,
    rgb: &RgbImage,
    size: [usize; 2],
) -> Result<pano_gpu::HostTensor> {
    let map = DepthMap::read(path, png)?;
    if (map.width, map.height) != (rgb.width, rgb.height) {
        bail!(
            "{}: the sparse depth is {}x{}, the image {}x{}: they must be registered at the same size",
            path.display(),
            map.width,
            map.height,
            rgb.width,
            rgb.height
        );
    }
    Ok(map.to_sparse_tensor(path, size, max_range)?)
}
