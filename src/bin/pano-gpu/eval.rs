//! `pano-gpu eval`: the metrics of `pano_gpu::metrics` over files or folders, printed
//! as a table, JSON or CSV.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use serde_json::{Value, json};

use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::geometry::raycast::Scene;
use pano_gpu::io::{DepthMap, naming};

use crate::args::{MaxRange, parse_size, parse_unit, print_json, read_dense_depth};
use crate::batch::extension;

#[derive(Subcommand)]
pub enum Eval {
    /// Depth metrics: MAE, MSE, RMSE, RMSE(log), AbsRel, SqRel, delta1-3, SSIM
    /// (standard), or the SliceNet paper's protocol.
    Depth {
        /// Predicted depth: .exr (metres) or 16-bit .png (--pred-unit), or a folder.
        #[arg(long, required_unless_present = "box_room")]
        pred: Option<PathBuf>,
        #[command(flatten)]
        baseline: BoxBaseline,
        /// Ground truth: .exr or 16-bit .png (--gt-unit), or a folder; with folders,
        /// each prediction is scored against the truth folder's depth map of its view
        /// (NAME or NAME_depth; X_rgb or X_color against X_depth; 3D60's
        /// N_color_0_... against N_depth_0_...), never against a panorama.
        #[arg(long)]
        gt: PathBuf,
        #[command(flatten)]
        range: MaxRange,
        /// Score one region of each view only: room (the walls, floor and ceiling:
        /// ground truth within 3% of the layout's range) or objects (ground truth
        /// nearer than that: furniture, lowered ceilings); needs --layout. A view where
        /// the region holds under 1% of the pixels evaluated otherwise is not scored.
        /// Standard protocol only.
        #[arg(long, requires = "layout")]
        region: Option<String>,
        /// The room's layout, for --region: a mesh (.obj, metres, camera frame) or a
        /// corner annotation (label_cor .txt, with --camera-height and
        /// --corner-image); with folders, a folder holding each view's as NAME.obj or
        /// NAME.txt, or NAME_layout.obj or NAME_layout.txt.
        #[arg(long, requires = "region")]
        layout: Option<PathBuf>,
        /// Size HxW of the panorama --layout's corner annotations refer to.
        #[arg(long, default_value = "512x1024")]
        corner_image: String,
        /// standard or slicenet.
        #[arg(long, default_value = "standard")]
        protocol: String,
        /// Leave out ground truth beyond this many metres (e.g. 10).
        #[arg(long)]
        max_depth: Option<f32>,
        /// Evaluate only where this image (the ground truth's size) is not black.
        #[arg(long)]
        mask: Option<PathBuf>,
        /// Encoding of 16-bit prediction PNGs (as --gt-unit).
        #[arg(long, default_value = "mm")]
        pred_unit: String,
        /// Encoding of 16-bit ground-truth PNGs: matterport (1/4000 m), stanford
        /// (1/512 m, 65535 = none), structured3d (mm), mm, cm, m or metres per step.
        #[arg(long, default_value = "mm")]
        gt_unit: String,
        #[command(flatten)]
        report: Report,
    },
    /// Layout metrics: 3D IoU, 2D floor IoU, Chamfer distance, F-scores at 0.1, 0.3
    /// and 0.5 m.
    Layout {
        /// Predicted room mesh (.obj, closed, metres), or a folder.
        #[arg(long, required_unless_present = "box_room")]
        pred: Option<PathBuf>,
        /// Ground truth: a mesh (.obj) or a corner annotation (label_cor .txt), or a
        /// folder.
        #[arg(long)]
        gt: PathBuf,
        /// Camera height above the floor for corner annotations (and --box), metres.
        #[arg(long, default_value_t = 1.6)]
        camera_height: f32,
        /// Score a fixed room instead of predictions: a box WxDxH metres (e.g.
        /// 4x4x2.6) around the camera, centred, --camera-height above its floor.
        #[arg(long = "box", value_name = "WxDxH", conflicts_with = "pred")]
        box_room: Option<String>,
        /// Size HxW of the panorama corner annotations refer to.
        #[arg(long, default_value = "512x1024")]
        corner_image: String,
        /// Grid cells along the longest side, for the IoUs.
        #[arg(long, default_value_t = 128)]
        voxels: usize,
        /// Surface points per mesh for Chamfer and F-scores.
        #[arg(long, default_value_t = 10_000)]
        samples: usize,
        #[command(flatten)]
        report: Report,
    },
}

/// The fixed-box baseline of depth evaluation.
#[derive(clap::Args)]
pub struct BoxBaseline {
    /// Score a fixed room instead of predictions: a box WxDxH metres (e.g. 4x4x2.6)
    /// around the camera, centred, --camera-height above its floor; its range map is
    /// cast at each ground truth's size.
    #[arg(long = "box", value_name = "WxDxH", conflicts_with = "pred")]
    box_room: Option<String>,
    /// Camera height above the floor, metres: the --box's, and that of --layout's
    /// corner annotations.
    #[arg(long, default_value_t = 1.6)]
    camera_height: f32,
}

/// The fixed box room `WxDxH` (metres) around the camera, `camera_height` above its
/// floor: the baseline a layout or depth network should beat.
fn box_room(size: &str, camera_height: f32) -> Result<TriangleMesh> {
    let dims: Vec<f32> = size
        .split('x')
        .map(|v| v.trim().parse::<f32>())
        .collect::<std::result::Result<_, _>>()
        .ok()
        .filter(|d: &Vec<f32>| d.len() == 3 && d.iter().all(|v| v.is_finite() && *v > 0.0))
        .with_context(|| format!("--box {size}: three positive sizes in metres, WxDxH"))?;
    anyhow::ensure!(
        camera_height > 0.0 && camera_height < dims[2],
        "--camera-height {camera_height} must lie between the box's floor and its {} m ceiling",
        dims[2]
    );
    let (x, y) = (dims[0] / 2.0, dims[1] / 2.0);
    Ok(TriangleMesh::cuboid(
        [-x, -y, -camera_height],
        [x, y, dims[2] - camera_height],
    ))
}

/// How `eval` prints: a table by default.
#[derive(clap::Args)]
pub struct Report {
    /// JSON: {"files": [{"file": .., "mae": ..}, ..], "mean": {..}}.
    #[arg(long, conflicts_with = "csv")]
    json: bool,
    /// CSV: a header, one row per file, then the mean.
    #[arg(long)]
    csv: bool,
}

/// What is scored against what: the ground truth's file kinds, the marker word that
/// names them beside other files of a view (`depth`, `layout`), and which files of
/// those kinds are ground truth (a depth map, not the panorama beside it).
struct Truths {
    kinds: &'static [&'static str],
    marker: &'static str,
    accept: fn(&Path) -> bool,
}

impl Truths {
    const DEPTH: Truths = Truths {
        kinds: &["exr", "png"],
        marker: "depth",
        accept: naming::is_depth_map,
    };
    const LAYOUT: Truths = Truths {
        kinds: &["obj", "txt"],
        marker: "layout",
        accept: |_| true,
    };

    fn holds(&self, path: &Path) -> bool {
        self.kinds.contains(&extension(path).as_str()) && (self.accept)(path)
    }
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}

/// (name, prediction, ground truth) pairs: two files, or each file of folder `pred`
/// with the ground truth of its view in folder `gt` (`pano_gpu::io::naming`: `NAME`
/// with `NAME` or `NAME_depth`, `X_rgb` with `X_depth`, ..., the one named with the
/// marker first); unmatched predictions are reported and skipped. Without `pred` (a
/// fixed baseline), every ground truth in `gt`, each with itself in the prediction's
/// place, named by its view; where some carry the marker (a Structured3D folder's
/// `_depth` / `_layout` beside the panoramas), those alone.
fn eval_pairs(
    pred: Option<&Path>,
    gt: &Path,
    truths: &Truths,
) -> Result<Vec<(String, PathBuf, PathBuf)>> {
    let Some(pred) = pred else {
        let mut found: Vec<PathBuf> = if gt.is_dir() {
            list_files(gt)?
                .into_iter()
                .filter(|t| truths.holds(t))
                .collect()
        } else {
            vec![gt.to_path_buf()]
        };
        if found
            .iter()
            .any(|t| naming::is_marked(&stem(t), truths.marker))
        {
            found.retain(|t| naming::is_marked(&stem(t), truths.marker));
        }
        anyhow::ensure!(!found.is_empty(), "no ground truth in {}", gt.display());
        return Ok(found
            .into_iter()
            .map(|t| (naming::view_of(&stem(&t)), t.clone(), t))
            .collect());
    };
    if !pred.is_dir() {
        anyhow::ensure!(!gt.is_dir(), "--pred is a file, so --gt must be a file too");
        let name = pred
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        return Ok(vec![(name, pred.to_path_buf(), gt.to_path_buf())]);
    }
    anyhow::ensure!(
        gt.is_dir(),
        "--pred is a folder, so --gt must be a folder too"
    );
    let candidates: Vec<PathBuf> = list_files(gt)?
        .into_iter()
        .filter(|t| truths.kinds.contains(&extension(t).as_str()))
        .collect();
    let mut pairs = Vec::new();
    for p in list_files(pred)? {
        let name = stem(&p);
        let view = naming::view_of(&name);
        match naming::file_of_view(&candidates, &view, truths.marker, truths.accept) {
            Some(t) => pairs.push((name, p, t.clone())),
            None => eprintln!(
                "{}: no ground truth of view {view} ({view}.* or {view}_{}.*, .{}) in {}, skipped",
                p.display(),
                truths.marker,
                truths.kinds.join(", ."),
                gt.display()
            ),
        }
    }
    anyhow::ensure!(
        !pairs.is_empty(),
        "no prediction in {} has its ground truth in {}",
        pred.display(),
        gt.display()
    );
    Ok(pairs)
}

/// The files in `dir`, sorted.
fn list_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    Ok(files)
}

/// One evaluation of a pair (its name, prediction, ground truth): metric names and
/// values.
type PairMetric = Box<dyn Fn(&str, &Path, &Path) -> Result<Vec<(String, f64)>>>;

/// The least share of a view's pixels with depth that `--region` scores.
const MIN_REGION_SHARE: f64 = 0.01;

/// A room's layout read from a mesh (.obj) or a corner annotation (.txt, of an image
/// `corner_image` [h, w] seen from `camera_height` above the floor).
fn read_layout(path: &Path, corner_image: [usize; 2], camera_height: f32) -> Result<TriangleMesh> {
    if extension(path) == "txt" {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let [h, w] = corner_image;
        Ok(
            pano_gpu::metrics::layout::room_from_corners(&text, [w, h], camera_height)
                .with_context(|| path.display().to_string())?,
        )
    } else {
        Ok(TriangleMesh::read_obj(path)?)
    }
}

/// The layout file of view `name`: `layout` itself, or in folder `layout` the file
/// named `name` or `name_layout`, .obj or .txt.
fn layout_of(layout: &Path, name: &str) -> Result<PathBuf> {
    if !layout.is_dir() {
        return Ok(layout.to_path_buf());
    }
    [name.to_string(), format!("{name}_layout")]
        .iter()
        .flat_map(|stem| ["obj", "txt"].map(|ext| layout.join(format!("{stem}.{ext}"))))
        .find(|p| p.is_file())
        .with_context(|| {
            format!(
                "no layout named {name}.obj, {name}.txt, {name}_layout.obj or {name}_layout.txt in {}",
                layout.display()
            )
        })
}

pub fn evaluate(what: Eval) -> Result<()> {
    let (pairs, report, metric): (_, Report, PairMetric) = match what {
        Eval::Depth {
            pred,
            baseline,
            gt,
            range: MaxRange { max_range },
            region,
            layout,
            corner_image,
            protocol,
            max_depth,
            mask,
            pred_unit,
            gt_unit,
            report,
        } => {
            let region = match &region {
                Some(name) => Some(
                    pano_gpu::metrics::Region::parse(name)
                        .with_context(|| format!("--region {name}: room or objects"))?,
                ),
                None => None,
            };
            let corner_image = parse_size(&corner_image)?;
            let camera_height = baseline.camera_height;
            let protocol = pano_gpu::metrics::Protocol::parse(&protocol)
                .with_context(|| format!("--protocol {protocol}: standard or slicenet"))?;
            anyhow::ensure!(
                region.is_none() || protocol == pano_gpu::metrics::Protocol::Standard,
                "--region scores the standard protocol only: the SliceNet script's means run \
                 over every pixel of the image"
            );
            let (pred_png, gt_png) = (parse_unit(&pred_unit)?, parse_unit(&gt_unit)?);
            let mask = match &mask {
                Some(path) => Some(read_mask(path)?),
                None => None,
            };
            let pairs = eval_pairs(pred.as_deref(), &gt, &Truths::DEPTH)?;
            let fixed = match &baseline.box_room {
                Some(size) => Some(Scene::from_mesh(&box_room(size, baseline.camera_height)?)?),
                None => None,
            };
            let metric = move |name: &str, p: &Path, g: &Path| -> Result<Vec<(String, f64)>> {
                let truth = read_dense_depth(g, gt_png, max_range)?;
                let mut prediction = match &fixed {
                    Some(scene) => DepthMap {
                        width: truth.width,
                        height: truth.height,
                        metres: scene.ranges(truth.width, truth.height),
                    },
                    None => DepthMap::read(p, pred_png)?,
                };
                if (prediction.width, prediction.height) != (truth.width, truth.height)
                    && prediction.width * truth.height == truth.width * prediction.height
                {
                    eprintln!(
                        "{}: {}x{} resized to the ground truth's {}x{} (bilinear)",
                        p.display(),
                        prediction.width,
                        prediction.height,
                        truth.width,
                        truth.height
                    );
                    prediction = prediction.resized([truth.height, truth.width]);
                }
                let mut mask = mask.clone();
                if let (Some(region), Some(layout)) = (region, &layout) {
                    // One file's name keeps its extension; a folder's views are stems.
                    let view = naming::view_of(
                        name.strip_suffix(&format!(".{}", extension(p)))
                            .unwrap_or(name),
                    );
                    let path = layout_of(layout, &view)?;
                    let room = Scene::from_mesh(&read_layout(&path, corner_image, camera_height)?)
                        .with_context(|| path.display().to_string())?;
                    let inside = region.mask(&truth, &room.ranges(truth.width, truth.height));
                    if let Some(m) = &mask {
                        anyhow::ensure!(
                            m.len() == inside.len(),
                            "the mask has {} pixels, the ground truth {}",
                            m.len(),
                            inside.len()
                        );
                    }
                    let scored = |i: usize| {
                        let g = truth.metres[i];
                        g.is_finite()
                            && g > 0.0
                            && max_depth.is_none_or(|d| g <= d)
                            && mask.as_ref().is_none_or(|m| m[i])
                    };
                    let of = (0..inside.len()).filter(|&i| scored(i)).count();
                    let n = (0..inside.len())
                        .filter(|&i| scored(i) && inside[i])
                        .count();
                    // A view with next to no furniture would score noise (a few edge pixels).
                    anyhow::ensure!(
                        n as f64 >= MIN_REGION_SHARE * of as f64,
                        "too few pixels in the {} region to score: {n} of the {of} evaluated \
                         otherwise, under {}%",
                        region.name(),
                        100.0 * MIN_REGION_SHARE
                    );
                    mask = Some(match mask {
                        Some(m) => m.iter().zip(&inside).map(|(&a, &b)| a && b).collect(),
                        None => inside,
                    });
                }
                let validity = pano_gpu::metrics::Validity { max_depth, mask };
                let m = pano_gpu::metrics::depth_metrics(&prediction, &truth, protocol, &validity)?;
                Ok(m.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
            };
            (pairs, report, Box::new(metric))
        }
        Eval::Layout {
            pred,
            gt,
            camera_height,
            box_room: box_size,
            corner_image,
            voxels,
            samples,
            report,
        } => {
            let [h, w] = parse_size(&corner_image)?;
            let params = pano_gpu::metrics::layout::LayoutParams {
                voxels,
                samples,
                ..Default::default()
            };
            let pairs = eval_pairs(pred.as_deref(), &gt, &Truths::LAYOUT)?;
            let fixed = match &box_size {
                Some(size) => Some(box_room(size, camera_height)?),
                None => None,
            };
            let metric = move |_: &str, p: &Path, g: &Path| -> Result<Vec<(String, f64)>> {
                let prediction = match &fixed {
                    Some(mesh) => mesh.clone(),
                    None => TriangleMesh::read_obj(p)?,
                };
                let truth = read_layout(g, [h, w], camera_height)?;
                Ok(pano_gpu::metrics::layout::layout_metrics(
                    &prediction,
                    &truth,
                    &params,
                )?)
            };
            (pairs, report, Box::new(metric))
        }
    };
    let single = pairs.len() == 1;
    let mut rows: Vec<(String, Vec<(String, f64)>)> = Vec::new();
    for (i, (name, p, g)) in pairs.iter().enumerate() {
        if !single {
            eprintln!("[{}/{}] {name}", i + 1, pairs.len());
        }
        match metric(name, p, g) {
            Ok(m) => rows.push((name.clone(), m)),
            // One bad pair in a folder is reported and the rest goes on.
            Err(e) if !single => eprintln!("{name}: {e:#}, skipped"),
            Err(e) => return Err(e),
        }
    }
    anyhow::ensure!(!rows.is_empty(), "no pair could be evaluated");
    print_report(&rows, &report)
}

/// A mask image: pixels that are not black are evaluated.
fn read_mask(path: &Path) -> Result<Vec<bool>> {
    let img = pano_gpu::io::decode_image(path, "mask")?.into_luma8();
    Ok(img.as_raw().iter().map(|&v| v > 0).collect())
}

fn print_report(rows: &[(String, Vec<(String, f64)>)], report: &Report) -> Result<()> {
    let names: Vec<&str> = rows[0].1.iter().map(|(k, _)| k.as_str()).collect();
    let mean: Vec<f64> = (0..names.len())
        .map(|j| rows.iter().map(|r| r.1[j].1).sum::<f64>() / rows.len() as f64)
        .collect();
    let object = |values: &mut dyn Iterator<Item = f64>| -> serde_json::Map<String, Value> {
        names
            .iter()
            .zip(values)
            .map(|(k, v)| (k.to_string(), json!(v)))
            .collect()
    };
    if report.json {
        let files: Vec<Value> = rows
            .iter()
            .map(|(f, m)| {
                let mut o = serde_json::Map::from_iter([("file".to_string(), json!(f))]);
                o.extend(object(&mut m.iter().map(|x| x.1)));
                Value::Object(o)
            })
            .collect();
        let report = json!({"files": files, "mean": object(&mut mean.iter().copied())});
        print_json(&report);
    } else if report.csv {
        let mut csv = csv::Writer::from_writer(std::io::stdout().lock());
        let record = |csv: &mut csv::Writer<_>,
                      first: &str,
                      values: &mut dyn Iterator<Item = f64>| {
            let fields = std::iter::once(first.to_string()).chain(values.map(|x| x.to_string()));
            csv.write_record(fields.collect::<Vec<_>>())
        };
        let header = std::iter::once("file").chain(names.iter().copied());
        csv.write_record(header).context("writing CSV")?;
        for (f, m) in rows {
            record(&mut csv, f, &mut m.iter().map(|x| x.1)).context("writing CSV")?;
        }
        record(&mut csv, "mean", &mut mean.iter().copied()).context("writing CSV")?;
        csv.flush().context("writing CSV")?;
    } else {
        let width = rows.iter().map(|r| r.0.len()).max().unwrap_or(4).max(4);
        let header: Vec<String> = names.iter().map(|n| format!("{n:>10}")).collect();
        println!("{:<width$} {}", "file", header.join(" "));
        let line = |name: &str, values: &mut dyn Iterator<Item = f64>| {
            let v: Vec<String> = values.map(|x| format!("{x:>10.4}")).collect();
            println!("{name:<width$} {}", v.join(" "));
        };
        for (f, m) in rows {
            line(f, &mut m.iter().map(|x| x.1));
        }
        if rows.len() > 1 {
            line("mean", &mut mean.iter().copied());
        }
    }
    Ok(())
}
