//! `pano-gpu simulate`: sparse depth as a sensor would give it.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use pano_gpu::io::{DepthMap, RgbImage};

use crate::args::{MaxRange, parse_size, parse_unit, read_dense_depth};
use crate::batch::{check_outputs, extension};

/// Sparse depth as a sensor would give it, from a dense depth map.
#[derive(clap::Args)]
pub struct Args {
    /// The room: dense depth (float EXR in metres, or 16-bit PNG, see
    /// --depth-unit) or a triangle mesh (.obj, metres, camera frame).
    source: PathBuf,
    /// Encoding of a 16-bit input PNG: mm (default), cm, m, metres per step, or a
    /// dataset's (matterport: 1/4000 m, stanford: 1/512 m, structured3d: mm).
    #[arg(long, default_value = "mm")]
    depth_unit: String,
    #[command(flatten)]
    range: MaxRange,
    /// Size HxW of the sparse map made from a mesh (a depth map gives its own).
    #[arg(long, default_value = "512x1024")]
    size: String,
    /// Keep each valid pixel with this probability.
    #[arg(long, conflicts_with_all = ["lidar", "features"])]
    bernoulli: Option<f64>,
    /// A LiDAR head, e.g. beams=16,vfov=30,step=0.2,yaw=0,pitch=0,roll=0,
    /// noise=0.01,x=0,y=0,z=0.3 (degrees; metres: 3D noise sigma and the position
    /// in the camera frame, Z up), range=100 (metres from the head: farther returns
    /// are lost); repeat for several heads.
    #[arg(long, conflicts_with = "features")]
    lidar: Vec<String>,
    /// Depth at up to N keypoints of --image (difference of Gaussians, as SfM).
    #[arg(long, requires = "image")]
    features: Option<usize>,
    /// The panorama the depth belongs to, for --features.
    #[arg(long)]
    image: Option<PathBuf>,
    /// --features contrast threshold (on [0, 1] intensities).
    #[arg(long, default_value_t = 0.1)]
    contrast: f32,
    /// --features edge threshold (principal-curvature ratio).
    #[arg(long, default_value_t = 5.0)]
    edge: f32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output: .exr (metres) or .png (16-bit, see --unit).
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long, default_value = "mm")]
    unit: String,
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        source,
        depth_unit,
        range: MaxRange { max_range },
        size,
        bernoulli,
        lidar,
        features,
        image,
        contrast,
        edge,
        seed,
        output,
        unit,
        overwrite,
    } = args;
    check_outputs(
        &source,
        std::slice::from_ref(&output),
        overwrite,
        &["exr", "png"],
    )?;
    if let Some(image) = &image {
        check_outputs(
            image,
            std::slice::from_ref(&output),
            overwrite,
            &["exr", "png"],
        )?;
    }
    let scene = if extension(&source) == "obj" {
        let mesh = pano_gpu::geometry::mesh::TriangleMesh::read_obj(&source)?;
        Some(pano_gpu::geometry::raycast::Scene::from_mesh(&mesh)?)
    } else {
        None
    };
    // Nothing is sampled where the room has no valid depth, a mesh's as a map's.
    let dense = match &scene {
        Some(scene) => {
            let [h, w] = parse_size(&size)?;
            let mut cast = DepthMap::of_scene(scene, w, h);
            cast.keep_valid(max_range);
            cast
        }
        None => read_dense_depth(&source, parse_unit(&depth_unit)?, max_range)?,
    };
    let sparse = if let Some(p) = bernoulli {
        anyhow::ensure!(
            (0.0..=1.0).contains(&p),
            "--bernoulli {p}: a probability in [0, 1]"
        );
        pano_gpu::sparse::bernoulli(&dense, p, seed)
    } else if let Some(max_points) = features {
        let rgb = RgbImage::read(image.as_deref().expect("clap requires --image"))?;
        let params = pano_gpu::sparse::features::FeatureParams {
            max_points,
            contrast_threshold: contrast,
            edge_threshold: edge,
            ..Default::default()
        };
        pano_gpu::sparse::feature_points(&dense, &rgb, &params)?
    } else {
        anyhow::ensure!(
            !lidar.is_empty(),
            "choose a pattern: --bernoulli P, --lidar SPEC or --features N --image IMG"
        );
        let heads = lidar
            .iter()
            .map(|s| parse_lidar(s))
            .collect::<Result<Vec<_>>>()?;
        let room = match &scene {
            Some(scene) => pano_gpu::sparse::Room::Mesh(scene, [dense.height, dense.width]),
            None => pano_gpu::sparse::Room::Depth(&dense),
        };
        pano_gpu::sparse::lidar(room, &heads, seed)?
    };
    match extension(&output).as_str() {
        "exr" => sparse.write_exr(&output)?,
        _ => sparse.write_png16(&output, parse_unit(&unit)?)?,
    }
    println!(
        "wrote {} ({}x{}, {:.2}% of pixels with a sample)",
        output.display(),
        sparse.width,
        sparse.height,
        100.0 * pano_gpu::sparse::coverage(&sparse)
    );
    Ok(())
}

fn parse_lidar(spec: &str) -> Result<pano_gpu::sparse::LidarHead> {
    let mut head = pano_gpu::sparse::LidarHead::default();
    for item in spec.split(',').filter(|s| !s.is_empty()) {
        let (key, value) = item
            .split_once('=')
            .with_context(|| format!("--lidar {spec}: {item} is not key=value"))?;
        let v: f32 = value
            .parse()
            .with_context(|| format!("--lidar {spec}: {value} is not a number"))?;
        match key {
            "beams" => head.beams = v as usize,
            "vfov" => head.vfov_deg = v,
            "step" => head.azimuth_step_deg = v,
            "yaw" => head.yaw_deg = v,
            "pitch" => head.pitch_deg = v,
            "roll" => head.roll_deg = v,
            "noise" => head.noise_m = v,
            "range" => head.range_m = v,
            "x" => head.position.x = v,
            "y" => head.position.y = v,
            "z" => head.position.z = v,
            other => bail!(
                "--lidar {spec}: unknown key {other} (beams, vfov, step, yaw, pitch, roll, noise, range, x, y, z)"
            ),
        }
    }
    anyhow::ensure!(
        head.azimuth_step_deg > 0.0,
        "--lidar {spec}: step must be positive"
    );
    anyhow::ensure!(head.range_m > 0.0, "--lidar {spec}: range must be positive");
    Ok(head)
}
