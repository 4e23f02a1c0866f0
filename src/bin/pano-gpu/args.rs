//! What several commands share: their output and gravity options, reading panoramas,
//! checking outputs, parsing sizes, units and frames, JSON reports.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use pano_gpu::HostTensor;
use pano_gpu::geometry::Axes;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::io::{DepthMap, PngDepth, RgbImage};
use pano_gpu::models::tta::{YawView, yaw_averaged_depth, yaw_averaged_mesh};

use crate::batch;

/// The panoramas `depth`, `complete` and `layout` run over.
#[derive(clap::Args)]
pub struct Panoramas {
    /// Equirectangular panorama(s): PNG (8 or 16 bits) or JPEG, 2:1; files,
    /// folders or glob patterns (several need --out-dir).
    #[arg(required = true)]
    pub images: Vec<String>,
}

/// Where `depth` and `complete` write their depth map.
#[derive(clap::Args)]
pub struct DepthOutputs {
    /// Output file(s), by extension: .exr (float, metres, channel Y), .png (16-bit,
    /// see --unit), .ply (coloured point cloud, see --axes). Repeat for several. With
    /// --out-dir, suffixes of each input's name (e.g. -o .exr -o _cloud.ply).
    #[arg(short, long, required = true)]
    pub output: Vec<PathBuf>,
    /// Run over several inputs, writing their outputs into this folder.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Also write a colour-mapped preview PNG.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Resize the depth back to the input image's size (bilinear).
    #[arg(long)]
    resize_back: bool,
    /// 16-bit PNG encoding: mm (default), cm, m, metres per step, or a dataset's
    /// (matterport: 1/4000 m, stanford: 1/512 m with 65535 = none, structured3d: mm).
    #[arg(long, default_value = "mm")]
    unit: String,
    /// Frame of the point cloud: network (Z up, image centre along -Y), y-up (OpenGL
    /// and glTF viewers) or z-up-x-forward (ROS).
    #[arg(long, default_value = "network", value_parser = parse_axes)]
    axes: Axes,
    /// Replace output files that exist.
    #[arg(long)]
    pub overwrite: bool,
}

/// The camera's tilt against gravity (e.g. from an IMU): the panorama is levelled inside
/// the network's graph and the results are turned back into the camera's frame.
#[derive(clap::Args)]
pub struct GravityArgs {
    /// Roll, degrees: rotation about the axis through the image's centre.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    roll: f32,
    /// Pitch, degrees: rotation about the axis through the image's right quarter.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pitch: f32,
}

/// Test-time yaw averaging for `depth`, `complete` and `layout`.
#[derive(clap::Args)]
pub struct TtaArgs {
    /// Run the network on N evenly spaced turns of the panorama about the vertical
    /// axis and on their mirror images (2N runs), and average the results turned back
    /// (depth in log space; a mesh's ranges along its vertices' rays); 0: one run. Not
    /// with --roll / --pitch (the turns are about the camera's axis, not gravity's).
    #[arg(long, default_value_t = 0, value_name = "N")]
    tta: usize,
}

impl TtaArgs {
    /// The views to run at `width` columns: the image alone without --tta.
    pub fn views(&self, width: usize, tilt: Tilt) -> Result<Vec<YawView>> {
        if self.tta == 0 {
            return Ok(vec![YawView {
                shift: 0,
                mirror: false,
            }]);
        }
        if !tilt.is_level() {
            bail!(
                "--tta turns the panorama about the camera's vertical axis: give it a level one, without --roll / --pitch"
            );
        }
        Ok(YawView::views(self.tta, width)?)
    }

    /// The layout network's `predict` on `rgb` over `views`, averaged; one view runs as
    /// it is.
    pub fn mesh(
        views: &[YawView],
        rgb: &HostTensor,
        mut predict: impl FnMut(&HostTensor) -> pano_gpu::Result<TriangleMesh>,
    ) -> Result<TriangleMesh> {
        if let [
            YawView {
                shift: 0,
                mirror: false,
            },
        ] = views
        {
            return Ok(predict(rgb)?);
        }
        Ok(yaw_averaged_mesh(views, rgb, predict)?)
    }

    /// `predict` on `inputs` over `views`, averaged; one view runs as it is.
    pub fn depth(
        views: &[YawView],
        inputs: &[&HostTensor],
        mut predict: impl FnMut(&[&HostTensor]) -> pano_gpu::Result<HostTensor>,
    ) -> Result<HostTensor> {
        if let [
            YawView {
                shift: 0,
                mirror: false,
            },
        ] = views
        {
            return Ok(predict(inputs)?);
        }
        Ok(yaw_averaged_depth(views, inputs, |seen| {
            predict(&seen.iter().collect::<Vec<_>>())
        })?)
    }
}

impl GravityArgs {
    pub fn tilt(&self) -> Tilt {
        Tilt {
            roll_deg: self.roll,
            pitch_deg: self.pitch,
        }
    }
}

impl DepthOutputs {
    pub const KINDS: [&'static str; 3] = ["exr", "png", "ply"];

    /// The runs asked for (see [`batch::jobs`]); the unit is checked before any work.
    pub fn jobs(&self, images: &[String]) -> Result<Vec<batch::Job>> {
        parse_unit(&self.unit)?;
        batch::jobs(
            images,
            self.out_dir.as_deref(),
            &self.output,
            self.preview.as_deref(),
            self.overwrite,
            &Self::KINDS,
        )
    }

    /// Writes the depth map to the job's outputs, by extension, and the preview;
    /// returns what it wrote.
    pub fn write(&self, depth: DepthMap, rgb: &RgbImage, job: &batch::Job) -> Result<Vec<String>> {
        let unit = parse_unit(&self.unit)?;
        let depth = if self.resize_back {
            depth.resized([rgb.height, rgb.width])
        } else {
            depth
        };
        let mut wrote = Vec::new();
        for path in &job.outputs {
            match batch::extension(path).as_str() {
                "exr" => depth.write_exr(path)?,
                "png" => depth.write_png16(path, unit)?,
                "ply" => depth.write_ply(path, rgb, self.axes)?,
                _ => unreachable!("checked by batch::jobs"),
            }
            wrote.push(format!("wrote {}", path.display()));
        }
        if let Some(path) = &job.preview {
            depth.write_preview(path)?;
            wrote.push(format!("wrote {}", path.display()));
        }
        Ok(wrote)
    }
}

/// A panorama; not 2:1 is an error unless `any_aspect`.
pub fn read_panorama(path: &Path, any_aspect: bool) -> Result<RgbImage> {
    let rgb = RgbImage::read(path)?;
    if !any_aspect {
        rgb.check_equirectangular(path)?;
    }
    Ok(rgb)
}

/// The farthest depth a depth map the user gives is read as holding (`simulate`,
/// `eval depth`, `layout --depth`, `complete --sparse`).
#[derive(clap::Args)]
pub struct MaxRange {
    /// Metres: a depth map's pixels beyond this, like those not finite or not above 0,
    /// hold no depth (datasets mark "no depth" with 0, 65535 in Stanford2D3D's PNGs,
    /// 1e10 in 3D60's and Pano3D's EXRs, inf or NaN).
    #[arg(long, default_value_t = pano_gpu::io::DEFAULT_MAX_RANGE, value_parser = parse_max_range)]
    pub max_range: f32,
}

fn parse_max_range(s: &str) -> Result<f32, String> {
    s.parse::<f32>()
        .ok()
        .filter(|r| r.is_finite() && *r > 0.0)
        .ok_or_else(|| format!("{s}: a positive number of metres"))
}

/// A dense depth map, every pixel without a valid depth set to 0 ("no depth"); the
/// share of those is said on stderr, and a map with no valid depth at all is an error.
pub fn read_dense_depth(path: &Path, png: PngDepth, max_range: f32) -> Result<DepthMap> {
    let mut map = DepthMap::read(path, png)?;
    let invalid = map.hold_to_range(max_range, &path.display().to_string())?;
    if invalid.count() > 0 {
        eprintln!("{}: {invalid}", path.display());
    }
    Ok(map)
}

pub fn parse_unit(unit: &str) -> Result<PngDepth> {
    PngDepth::parse(unit).with_context(|| {
        format!(
            "unit {unit:?}: use mm, cm, m, a positive number of metres per step, matterport, stanford or structured3d"
        )
    })
}

pub fn parse_axes(name: &str) -> Result<Axes, String> {
    Axes::parse(name).ok_or_else(|| format!("{name}: use network, y-up or z-up-x-forward"))
}

pub fn parse_size(s: &str) -> Result<[usize; 2]> {
    let parsed = s
        .split_once('x')
        .and_then(|(h, w)| Some([h.parse().ok()?, w.parse().ok()?]));
    match parsed {
        Some([h, w]) if h > 0 && w > 0 => Ok([h, w]),
        _ => bail!("size {s:?}: expected HxW, e.g. 256x512"),
    }
}

/// A report on stdout as indented JSON (every `--json` of the commands).
pub fn print_json(report: &serde_json::Value) {
    let text = serde_json::to_string_pretty(report).expect("a Value always serialises");
    println!("{text}");
}
