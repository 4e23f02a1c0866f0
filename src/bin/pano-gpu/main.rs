//! The pano-gpu command line.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use pano_gpu::Gpu;
use pano_gpu::WeightSource;
use pano_gpu::geometry::Axes;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::io::{DepthMap, PngDepth, RgbImage};
use pano_gpu::models::Network;
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::dpc::Dpc;
use pano_gpu::models::slicenet::SliceNet;

mod batch;
mod bench;
mod eval;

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

/// Where `depth` and `complete` write their depth map.
#[derive(clap::Args)]
struct DepthOutputs {
    /// Output file(s), by extension: .exr (float, metres, channel Y), .png (16-bit,
    /// see --unit), .ply (coloured point cloud, see --axes). Repeat for several. With
    /// --out-dir, suffixes of each input's name (e.g. -o .exr -o _cloud.ply).
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// Run over several inputs, writing their outputs into this folder.
    #[arg(long)]
    out_dir: Option<PathBuf>,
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
    overwrite: bool,
}

/// The camera's tilt against gravity (e.g. from an IMU): the panorama is levelled inside
/// the network's graph and the results are turned back into the camera's frame.
#[derive(clap::Args)]
struct GravityArgs {
    /// Roll, degrees: rotation about the axis through the image's centre.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    roll: f32,
    /// Pitch, degrees: rotation about the axis through the image's right quarter.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pitch: f32,
}

impl GravityArgs {
    fn tilt(&self) -> Tilt {
        Tilt {
            roll_deg: self.roll,
            pitch_deg: self.pitch,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Print the adapter, backend, driver and the limits and features pano-gpu uses.
    Info,
    /// Dense depth (metres) from equirectangular panoramas with SliceNet.
    Depth {
        /// Equirectangular panorama(s): PNG (8 or 16 bits) or JPEG, 2:1; files,
        /// folders or glob patterns (several need --out-dir).
        #[arg(required = true)]
        images: Vec<String>,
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
    },
    /// Dense depth (metres) from RGB plus optional sparse depth with DPC.
    Complete {
        /// Equirectangular panorama(s): PNG (8 or 16 bits) or JPEG, 2:1; files,
        /// folders or glob patterns (several need --out-dir).
        #[arg(required = true)]
        images: Vec<String>,
        /// Sparse depth registered to the image, same size: float EXR in metres (channel
        /// Y, Z, depth or R, else the first) or 16-bit PNG (see --sparse-unit); 0 = no
        /// sample. With --out-dir, a folder holding each image's map under the image's
        /// name (any of .exr, .png). Without it: pure prediction.
        #[arg(long)]
        sparse: Option<PathBuf>,
        /// Encoding of a 16-bit sparse PNG: mm, cm, m, metres per step, matterport,
        /// stanford or structured3d.
        #[arg(long, default_value = "mm")]
        sparse_unit: String,
        /// DPC weights (safetensors, dpc.md's key names).
        #[arg(long)]
        weights: PathBuf,
        #[command(flatten)]
        out: DepthOutputs,
        /// Input size HxW, for weights made for another size than dpc.md's l = 2H.
        #[arg(long)]
        size: Option<String>,
        #[command(flatten)]
        gravity: GravityArgs,
    },
    /// Sparse depth as a sensor would give it, from a dense depth map.
    Simulate {
        /// The room: dense depth (float EXR in metres, or 16-bit PNG, see
        /// --depth-unit) or a triangle mesh (.obj, metres, camera frame).
        source: PathBuf,
        /// Encoding of a 16-bit input PNG: mm (default), cm, m, metres per step, or a
        /// dataset's (matterport: 1/4000 m, stanford: 1/512 m, structured3d: mm).
        #[arg(long, default_value = "mm")]
        depth_unit: String,
        /// Size HxW of the sparse map made from a mesh (a depth map gives its own).
        #[arg(long, default_value = "512x1024")]
        size: String,
        /// Keep each valid pixel with this probability.
        #[arg(long, conflicts_with_all = ["lidar", "features"])]
        bernoulli: Option<f64>,
        /// A LiDAR head, e.g. beams=16,vfov=30,step=0.2,yaw=0,pitch=0,roll=0,
        /// noise=0.01,x=0,y=0,z=0.3 (degrees; metres: 3D noise sigma and the position
        /// in the camera frame, Z up); repeat for several heads.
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
    },
    /// A closed 3D room mesh (metres) from each panorama with Deep3DLayout.
    Layout {
        /// Equirectangular panorama(s): PNG (8 or 16 bits) or JPEG, 2:1; files,
        /// folders or glob patterns (several need --out-dir).
        #[arg(required = true)]
        images: Vec<String>,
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
        #[command(flatten)]
        gravity: GravityArgs,
        /// Replace output files that exist.
        #[arg(long)]
        overwrite: bool,
    },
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
    Convert {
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
    },
    /// Synthetic furnished rooms and their panoramas, ray cast: per scene NAME.png
    /// (RGB), NAME_depth.exr (range, metres), NAME_layout.obj (the room's closed
    /// bounding surfaces, network axes, camera at the origin) and NAME.json (the
    /// parameters). Deterministic for a seed.
    Synth {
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
    },
    /// Benchmarks (figures, not tests).
    Bench {
        /// GFLOP/s of the convolution and matrix kernels on ResNet-like shapes.
        #[arg(long)]
        kernels: bool,
        /// The networks to run with seeded random weights (no files needed):
        /// slicenet, dpc, layout or all (the default without --kernels).
        #[arg(long)]
        model: Option<String>,
        /// Input size HxW of the networks.
        #[arg(long, default_value = "512x1024")]
        res: String,
        /// With --model: also list the N slowest nodes.
        #[arg(long, default_value_t = 0)]
        nodes: usize,
        /// Timed runs per benchmark (the median is reported).
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// Mesa's Vulkan device-select layer connects to the desktop's Wayland display to
/// order the GPUs, and libwayland prints "error: XDG_RUNTIME_DIR is invalid or not set"
/// where there is none (headless machines, CI). pano-gpu picks its adapter itself, so
/// without a desktop session the layer is turned off, unless the user asked for it
/// (`MESA_VK_DEVICE_SELECT`) or said otherwise (`NODEVICE_SELECT`).
fn quiet_headless_vulkan() {
    let set = |k: &str| std::env::var_os(k).is_some();
    if !set("XDG_RUNTIME_DIR") && !set("NODEVICE_SELECT") && !set("MESA_VK_DEVICE_SELECT") {
        // SAFETY: first thing in main, before any other thread exists.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

/// A report on stdout as indented JSON (every `--json` of the commands).
fn print_json(report: &serde_json::Value) {
    let text = serde_json::to_string_pretty(report).expect("a Value always serialises");
    println!("{text}");
}

fn main() -> Result<()> {
    quiet_headless_vulkan();
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    match cli.command {
        Command::Info => {
            let gpu = Gpu::from_env()?;
            println!("{}", gpu.describe());
        }
        Command::Depth {
            images,
            weights,
            out,
            any_aspect,
            size,
            gravity,
        } => {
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
                    let depth = net.predict(&rgb.to_tensor([h, w]))?;
                    Ok((rgb, DepthMap::from_tensor(&depth)))
                },
                |job, (rgb, depth)| out.write(depth, &rgb, job),
            )?;
        }
        Command::Complete {
            images,
            sparse,
            sparse_unit,
            weights,
            out,
            size,
            gravity,
        } => {
            let jobs = out.jobs(&images)?;
            let sparse_png = parse_unit(&sparse_unit)?;
            if let Some(path) = &sparse {
                anyhow::ensure!(
                    path.is_dir() == out.out_dir.is_some(),
                    "{}: --sparse is a map for one image, or a folder of maps with --out-dir",
                    path.display()
                );
            }
            let w = pano_gpu::Weights::load(&weights)?;
            let mut config = Dpc::config_of(&w)?;
            if let Some(s) = size {
                config.size = parse_size(&s)?;
            }
            let size = config.size;
            let gpu = Gpu::from_env()?;
            let net = Dpc::new(&gpu, &WeightSource::file(&w), &config, gravity.tilt())?;
            batch::run(
                &jobs,
                out.overwrite,
                &DepthOutputs::KINDS,
                |job| {
                    let rgb = read_panorama(&job.input, false)?;
                    let sparse_tensor = match &sparse {
                        Some(path) => {
                            let path = if path.is_dir() {
                                batch::named_like(path, &job.input, &["exr", "png"])?
                            } else {
                                path.clone()
                            };
                            read_sparse(&path, sparse_png, &rgb, size)?
                        }
                        None => pano_gpu::HostTensor::zeros(&[1, 1, size[0], size[1]]),
                    };
                    Ok((rgb, sparse_tensor))
                },
                |(rgb, sparse_tensor)| {
                    let depth = net.predict(&rgb.to_tensor(size), &sparse_tensor)?;
                    Ok((rgb, DepthMap::from_tensor(&depth)))
                },
                |job, (rgb, depth)| out.write(depth, &rgb, job),
            )?;
        }
        Command::Simulate {
            source,
            depth_unit,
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
        } => {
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
            let dense = match &scene {
                Some(scene) => {
                    let [h, w] = parse_size(&size)?;
                    DepthMap::of_scene(scene, w, h)
                }
                None => DepthMap::read(&source, parse_unit(&depth_unit)?)?,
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
        }
        Command::Layout {
            images,
            weights,
            output,
            out_dir,
            axes,
            unit,
            any_aspect,
            config,
            gravity,
            overwrite,
        } => {
            const KINDS: [&str; 5] = ["obj", "ply", "glb", "exr", "png"];
            let unit = parse_unit(&unit)?;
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
            let gpu = Gpu::from_env()?;
            let net = Deep3DLayout::new(&gpu, &WeightSource::file(&w), &network, gravity.tilt())?;
            batch::run(
                &jobs,
                overwrite,
                &KINDS,
                |job| read_panorama(&job.input, any_aspect),
                |rgb| {
                    let mesh = net.predict(&rgb.to_tensor(size))?;
                    if let Some(problem) = mesh.closedness_problem() {
                        bail!(
                            "the predicted mesh is not a closed surface: {problem}; nothing written"
                        );
                    }
                    Ok((rgb, mesh))
                },
                |job, (rgb, mesh)| write_layout(&mesh, &rgb, job, axes, unit),
            )?;
        }
        Command::Eval { what } => eval::evaluate(what)?,
        Command::Synth {
            count,
            res,
            seed,
            start,
            output,
            overwrite,
        } => synth(count, parse_size(&res)?, seed, start, &output, overwrite)?,
        Command::Convert {
            checkpoint,
            output,
            half,
            overwrite,
        } => {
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
        }
        Command::Bench {
            kernels,
            model,
            res,
            nodes,
            runs,
            json,
        } => {
            let gpu = Gpu::from_env()?;
            if !kernels || model.is_some() {
                let models = match model.as_deref().unwrap_or("all") {
                    "all" => pano_gpu::models::Model::ALL.to_vec(),
                    name => vec![pano_gpu::models::Model::parse(name).with_context(|| {
                        format!("--model {name}: available: slicenet, dpc, layout, all")
                    })?],
                };
                let size = parse_size(&res)?;
                bench::bench_models(&gpu, &models, size, runs, nodes, json);
                if !kernels {
                    return Ok(());
                }
            }
            let results =
                pano_gpu::bench::kernels(&gpu, runs, |name| eprintln!("benchmarking {name} ..."))
                    .context("kernel benchmark")?;
            let adapter = format!("{} ({:?})", gpu.info().name, gpu.info().backend);
            if json {
                let rows: Vec<serde_json::Value> = results
                    .iter()
                    .map(|r| {
                        serde_json::json!({
                            "name": r.name,
                            "gflop": r.flops as f64 / 1e9,
                            "median_s": r.seconds,
                            "best_s": r.best_seconds,
                            "median_gflops": r.gflops(),
                            "best_gflops": r.best_gflops(),
                            "timer": r.timer,
                        })
                    })
                    .collect();
                let report = serde_json::json!({"adapter": adapter, "kernels": rows});
                print_json(&report);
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

impl DepthOutputs {
    const KINDS: [&'static str; 3] = ["exr", "png", "ply"];

    /// The runs asked for (see [`batch::jobs`]); the unit is checked before any work.
    fn jobs(&self, images: &[String]) -> Result<Vec<batch::Job>> {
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
    fn write(&self, depth: DepthMap, rgb: &RgbImage, job: &batch::Job) -> Result<Vec<String>> {
        let unit = parse_unit(&self.unit)?;
        let depth = if self.resize_back {
            depth.resized([rgb.height, rgb.width])
        } else {
            depth
        };
        let mut wrote = Vec::new();
        for path in &job.outputs {
            match extension(path).as_str() {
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

/// A panorama; not 2:1 is an error unless `any_aspect`.
fn read_panorama(path: &Path, any_aspect: bool) -> Result<RgbImage> {
    let rgb = RgbImage::read(path)?;
    if !any_aspect {
        rgb.check_equirectangular(path)?;
    }
    Ok(rgb)
}

/// A sparse map registered to `rgb` (same size), as the model's `[1, 1, H, W]` input.
fn read_sparse(
    path: &Path,
    png: PngDepth,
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
    Ok(map.to_sparse_tensor(path, size)?)
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_lowercase()
}

/// Refuses unknown output kinds, an output that is the input, and existing files
/// unless `overwrite`: nothing a user gave is replaced by accident.
fn check_outputs(input: &Path, outputs: &[PathBuf], overwrite: bool, kinds: &[&str]) -> Result<()> {
    for path in outputs {
        if !kinds.contains(&extension(path).as_str()) {
            bail!(
                "{}: unknown output kind (use .{})",
                path.display(),
                kinds.join(", .")
            );
        }
        if path
            .canonicalize()
            .ok()
            .is_some_and(|p| input.canonicalize().ok() == Some(p))
        {
            bail!("{}: the output would replace the input", path.display());
        }
        if path.exists() && !overwrite {
            bail!("{} exists (pass --overwrite to replace it)", path.display());
        }
    }
    Ok(())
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

fn parse_unit(unit: &str) -> Result<PngDepth> {
    PngDepth::parse(unit).with_context(|| {
        format!(
            "unit {unit:?}: use mm, cm, m, a positive number of metres per step, matterport, stanford or structured3d"
        )
    })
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
            "x" => head.position.x = v,
            "y" => head.position.y = v,
            "z" => head.position.z = v,
            other => bail!(
                "--lidar {spec}: unknown key {other} (beams, vfov, step, yaw, pitch, roll, noise, x, y, z)"
            ),
        }
    }
    anyhow::ensure!(
        head.azimuth_step_deg > 0.0,
        "--lidar {spec}: step must be positive"
    );
    Ok(head)
}

fn parse_axes(name: &str) -> Result<Axes, String> {
    Axes::parse(name).ok_or_else(|| format!("{name}: use network, y-up or z-up-x-forward"))
}

fn parse_size(s: &str) -> Result<[usize; 2]> {
    let parsed = s
        .split_once('x')
        .and_then(|(h, w)| Some([h.parse().ok()?, w.parse().ok()?]));
    match parsed {
        Some([h, w]) if h > 0 && w > 0 => Ok([h, w]),
        _ => bail!("size {s:?}: expected HxW, e.g. 256x512"),
    }
}
