//! `pano-gpu layout`: Deep3DLayout over panoramas, optionally fitted to depth.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use pano_gpu::geometry::Axes;
use pano_gpu::geometry::fit::fit_to_depth;
use pano_gpu::io::{DepthMap, PngDepth, RgbImage};
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::{Gpu, WeightSource};

use crate::args::{
    GravityArgs, MaxRange, Panoramas, TtaArgs, parse_axes, parse_size, parse_unit,
    read_dense_depth, read_panorama,
};
use crate::batch;
use crate::batch::extension;

/// A closed 3D room mesh (metres) from each panorama with Deep3DLayout.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    panoramas: Panoramas,
    /// Deep3DLayout weights (safetensors, the authors' key names).
    #[arg(long)]
    weights: PathBuf,
    /// Output file(s), by extension: a mesh in .obj, .ply or .glb (binary glTF),
    /// PyTorch3D vertex order, in the frame of --axes; or the mesh's depth map seen
    /// from the camera at the image's size, .exr (metres) or .png (16-bit, --unit).
    /// With --out-dir, suffixes of each input's name (e.g. -o .obj -o _depth.exr).
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// Run over several inputs, writing their outputs into this folder.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// Frame of the mesh: network (the network's own: camera at the origin, Z up,
    /// image centre along -Y), y-up (OpenGL and glTF viewers) or z-up-x-forward (ROS).
    #[arg(long, default_value = "network", value_parser = parse_axes)]
    axes: Axes,
    /// Encoding of a 16-bit depth PNG: mm (default), cm, m, metres per step, or a
    /// dataset's (matterport, stanford, structured3d).
    #[arg(long, default_value = "mm")]
    unit: String,
    /// Accept an input that is not 2:1.
    #[arg(long)]
    any_aspect: bool,
    /// Input size HxW and icosphere level (e.g. 128x256:2); default: the weights'
    /// metadata, else the published 512x1024 on level 3.
    #[arg(long)]
    config: Option<String>,
    /// Fit the mesh to a depth map of the same view: its walls, floor and ceiling moved
    /// to the distances the depth gives, the network's shape kept
    /// (pano_gpu::geometry::fit). A map registered to the image (2:1, any size): float
    /// EXR in metres or 16-bit PNG (see --depth-unit); pixels without a valid depth
    /// (see --max-range) count as unknown. With --out-dir, a folder holding each
    /// image's map under the image's name or view (NAME, NAME_depth; .exr or .png).
    #[arg(long, conflicts_with = "depth_weights")]
    depth: Option<PathBuf>,
    #[command(flatten)]
    range: MaxRange,
    /// Encoding of a 16-bit --depth PNG: mm, cm, m, metres per step, matterport,
    /// stanford or structured3d.
    #[arg(long, default_value = "mm", requires = "depth")]
    depth_unit: String,
    /// Fit the mesh to the depth these SliceNet weights predict from the same image
    /// (as --depth does with a given map). The shipped layout network's walls stand
    /// far off without it: weights/layout_synth_256x512.md.
    #[arg(long)]
    depth_weights: Option<PathBuf>,
    #[command(flatten)]
    gravity: GravityArgs,
    #[command(flatten)]
    tta: TtaArgs,
    /// Replace output files that exist.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        panoramas: Panoramas { images },
        weights,
        output,
        out_dir,
        axes,
        unit,
        any_aspect,
        config,
        depth,
        depth_unit,
        range: MaxRange { max_range },
        depth_weights,
        gravity,
        tta,
        overwrite,
    } = args;
    const KINDS: [&str; 5] = ["obj", "ply", "glb", "exr", "png"];
    let unit = parse_unit(&unit)?;
    let depth_png = parse_unit(&depth_unit)?;
    if let Some(path) = &depth {
        batch::check_map_arg("--depth", path, out_dir.as_deref())?;
    }
    if (depth.is_some() || depth_weights.is_some()) && !gravity.tilt().is_level() {
        bail!(
            "fitting the mesh to depth needs a level camera: level the panorama first \
             (pano-gpu's meshes and depth of a tilted camera are in the camera's frame)"
        );
    }
    let jobs = batch::jobs(
        &images,
        out_dir.as_deref(),
        &output,
        None,
        overwrite,
        &KINDS,
    )?;
    let w = pano_gpu::Weights::load(&weights)?;
    let mut network = Deep3DLayout::config_of(&w)?;
    if let Some(c) = config {
        let (size, level) = c
            .split_once(':')
            .context("--config HxW:LEVEL, e.g. 512x1024:3")?;
        network.size = parse_size(size)?;
        network.level = level.parse().context("--config: the level is a number")?;
    }
    let size = network.size;
    let views = tta.views(size[1], gravity.tilt())?;
    let gpu = Gpu::from_env()?;
    let net = Deep3DLayout::new(&gpu, &WeightSource::file(&w), &network, gravity.tilt())?;
    let depth_net = match &depth_weights {
        Some(path) => {
            let w = pano_gpu::Weights::load(path)?;
            let config = SliceNet::config_of(&w)?;
            Some(SliceNet::new(
                &gpu,
                &WeightSource::file(&w),
                &config,
                gravity.tilt(),
            )?)
        }
        None => None,
    };
    batch::run(
        &jobs,
        overwrite,
        &KINDS,
        |job| {
            let rgb = read_panorama(&job.input, any_aspect)?;
            let given = match &depth {
                Some(path) => {
                    let path = batch::map_for(job, path, "depth map")?;
                    Some(read_depth(&path, depth_png, max_range)?)
                }
                None => None,
            };
            Ok((rgb, given))
        },
        |(rgb, given)| {
            let mesh = TtaArgs::mesh(&views, &rgb.to_tensor(size), |x| net.predict(x))?;
            if let Some(problem) = mesh.closedness_problem() {
                bail!("the predicted mesh is not a closed surface: {problem}; nothing written");
            }
            let depth = match &depth_net {
                Some(d) => Some(DepthMap::from_tensor(&d.predict(&rgb.to_tensor(d.size()))?)),
                None => given,
            };
            Ok((rgb, mesh, depth))
        },
        // The fit runs on the CPU, beside the next image's networks.
        |job, (rgb, mesh, depth)| {
            let mesh = match depth {
                Some(d) => {
                    let fitted = fit_to_depth(&mesh, &d.metres, d.width)?;
                    if let Some(problem) = fitted.closedness_problem() {
                        bail!(
                            "the mesh fitted to the depth is not a closed surface: {problem}; nothing written"
                        );
                    }
                    fitted
                }
                None => mesh,
            };
            write_layout(&mesh, &rgb, job, axes, unit)
        },
    )?;
    Ok(())
}

/// A depth map of a panorama's view: 2:1, as every equirectangular map; pixels without
/// a valid depth are 0 (unknown to the fit).
fn read_depth(path: &Path, png: PngDepth, max_range: f32) -> Result<DepthMap> {
    let map = read_dense_depth(path, png, max_range)?;
    anyhow::ensure!(
        map.width == 2 * map.height,
        "{}: the depth map is {}x{}, not an equirectangular 2:1 map",
        path.display(),
        map.width,
        map.height
    );
    Ok(map)
}

/// Writes a room mesh to the job's outputs: meshes by extension, and `.exr` / `.png`
/// the mesh's depth map seen from the camera at the image's size; returns what it wrote.
fn write_layout(
    mesh: &pano_gpu::geometry::mesh::TriangleMesh,
    rgb: &RgbImage,
    job: &batch::Job,
    axes: Axes,
    unit: PngDepth,
) -> Result<Vec<String>> {
    let mut depth = None;
    let mut wrote = Vec::new();
    for path in &job.outputs {
        match extension(path).as_str() {
            kind @ ("exr" | "png") => {
                let depth = match &depth {
                    Some(d) => d,
                    None => depth.insert(DepthMap::of_scene(
                        &pano_gpu::geometry::raycast::Scene::from_mesh(mesh)?,
                        rgb.width,
                        rgb.height,
                    )),
                };
                if kind == "exr" {
                    depth.write_exr(path)?;
                } else {
                    depth.write_png16(path, unit)?;
                }
                wrote.push(format!(
                    "wrote {} (the mesh's depth, {}x{})",
                    path.display(),
                    depth.width,
                    depth.height
                ));
            }
            _ => {
                mesh.write(path, axes)?;
                wrote.push(format!(
                    "wrote {} ({} vertices, {} faces)",
                    path.display(),
                    mesh.verts.len(),
                    mesh.faces.len()
                ));
            }
        }
    }
    Ok(wrote)
}
