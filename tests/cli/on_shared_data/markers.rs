//! Depth maps as datasets write them: every "no depth" marker (0, Stanford2D3D's 65535,
//! 3D60's 1e10, inf, NaN) through `simulate`, `eval`, `layout --depth` and `complete`,
//! nothing beyond the range in what they write and the counts they report right; and
//! folders laid out as datasets lay them (a panorama beside its depth map).

use std::path::{Path, PathBuf};

use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::geometry::raycast::Scene;
use pano_gpu::io::{DEFAULT_MAX_RANGE, DepthMap, PngDepth};

use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;
use crate::{asset, tiny_weights, tiny_weights_of};

/// The apartment panorama's size, which `complete` needs its sparse maps at.
const SIZE: [usize; 2] = [512, 1024];

/// The columns of each map that hold the marker.
const MARKED_COLUMNS: usize = 128;

/// A 5 x 3 x 2.7 m room's range map at [`SIZE`].
fn room() -> DepthMap {
    let room = TriangleMesh::cuboid([-2.0, -1.0, -1.6], [3.0, 2.0, 1.1]);
    DepthMap::of_scene(&Scene::from_mesh(&room).unwrap(), SIZE[1], SIZE[0])
}

/// A marker and how a map file carries it.
struct Marker {
    name: &'static str,
    /// `--depth-unit` and its kin for the file.
    unit: &'static str,
    /// What the stderr line counts it as.
    counted_as: &'static str,
}

const MARKERS: [(f32, Marker); 5] = [
    (
        0.0,
        Marker {
            name: "zero",
            unit: "mm",
            counted_as: "at 0 or below",
        },
    ),
    (
        // Written as 0 in Stanford2D3D's encoding, which stores it as 65535.
        0.0,
        Marker {
            name: "stanford",
            unit: "stanford",
            counted_as: "at 0 or below",
        },
    ),
    (
        1e10,
        Marker {
            name: "far",
            unit: "mm",
            counted_as: "beyond 100 m",
        },
    ),
    (
        f32::INFINITY,
        Marker {
            name: "inf",
            unit: "mm",
            counted_as: "not finite",
        },
    ),
    (
        f32::NAN,
        Marker {
            name: "nan",
            unit: "mm",
            counted_as: "not finite",
        },
    ),
];

/// The room with `value` in its first [`MARKED_COLUMNS`] columns, written to `dir`
/// (a Stanford2D3D PNG for the `stanford` marker, else an EXR).
fn marked_map(dir: &Path, value: f32, marker: &Marker) -> (DepthMap, PathBuf) {
    let mut map = room();
    for (i, d) in map.metres.iter_mut().enumerate() {
        if i % SIZE[1] < MARKED_COLUMNS {
            *d = value;
        }
    }
    let path = if marker.unit == "stanford" {
        let path = dir.join(format!("{}.png", marker.name));
        map.write_png16(&path, PngDepth::parse("stanford").unwrap())
            .unwrap();
        let raw = image::open(&path).unwrap().into_luma16();
        assert_eq!(raw.as_raw()[0], u16::MAX, "no depth is 65535 there");
        // The rest of the map as read back at 1/512 m.
        map = DepthMap::read(&path, PngDepth::parse("stanford").unwrap()).unwrap();
        path
    } else {
        let path = dir.join(format!("{}.exr", marker.name));
        map.write_exr(&path).unwrap();
        path
    };
    (map, path)
}

fn marked(i: usize) -> bool {
    i % SIZE[1] < MARKED_COLUMNS
}

/// The stderr line a reader writes for a map with the marked columns and nothing else
/// without depth.
fn count_line(marker: &Marker) -> String {
    let n = MARKED_COLUMNS * SIZE[0];
    let (mut zero, mut nan, mut far) = (0, 0, 0);
    match marker.counted_as {
        "at 0 or below" => zero = n,
        "not finite" => nan = n,
        _ => far = n,
    }
    format!(
        "{n} of {} pixels ({:.2}%) hold no valid depth ({zero} at 0 or below, {nan} not finite, {far} beyond 100 m)",
        SIZE[0] * SIZE[1],
        100.0 * n as f64 / (SIZE[0] * SIZE[1]) as f64
    )
}

/// `pano-gpu COMMAND` on the apartment panorama with a tiny dump's weights and a depth
/// map (`flags`: the map's flag and its unit's), `extra` arguments, writing `out`.
fn on_apartment(
    command: &str,
    dump: &str,
    [map_flag, unit_flag]: [&str; 2],
    map: &Path,
    unit: &str,
    extra: &[&str],
    out: &Path,
) -> std::process::Output {
    let (image, weights) = (asset("pano3dlayout_apartment1.jpg"), tiny_weights_of(dump));
    let mut args = vec![
        command,
        image.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        map_flag,
        map.to_str().unwrap(),
        unit_flag,
        unit,
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    pano_gpu(&args)
}

fn stderr(run: &std::process::Output) -> String {
    String::from_utf8_lossy(&run.stderr).into_owned()
}

#[test]
fn simulate_samples_no_marker_and_nothing_beyond_the_range() {
    require_shared!();
    let scratch = scratch_dir("markers-simulate");
    let dir = scratch.path();
    for (value, marker) in &MARKERS {
        let (map, path) = marked_map(dir, *value, marker);
        for (pattern, more) in [
            ("lidar", vec!["--lidar", "beams=32,vfov=40"]),
            ("near-lidar", vec!["--lidar", "beams=32,vfov=40,range=2.5"]),
            ("bernoulli", vec!["--bernoulli", "0.05"]),
        ] {
            let out = dir.join(format!("{}_{pattern}.exr", marker.name));
            let mut args = vec![
                "simulate",
                path.to_str().unwrap(),
                "--depth-unit",
                marker.unit,
                "-o",
                out.to_str().unwrap(),
            ];
            args.extend(more);
            let run = pano_gpu(&args);
            succeeded(&run);
            assert!(
                stderr(&run).contains(&count_line(marker)),
                "{}: {}",
                marker.name,
                stderr(&run)
            );
            let sparse = DepthMap::read_exr(&out).unwrap();
            let range = if pattern == "near-lidar" { 2.5 } else { 100.0 };
            let mut samples = 0;
            for (i, &s) in sparse.metres.iter().enumerate() {
                if s == 0.0 {
                    continue;
                }
                samples += 1;
                assert!(
                    s.is_finite() && s <= range,
                    "{} {pattern}: {s} m at {i}",
                    marker.name
                );
                // A head at the camera returns the depth of the pixel it lands in.
                assert!(
                    !marked(i),
                    "{} {pattern}: a sample at marked pixel {i}",
                    marker.name
                );
                assert!((s - map.metres[i]).abs() <= 1e-6 * s);
            }
            assert!(
                samples > 500,
                "{} {pattern}: {samples} samples",
                marker.name
            );
        }
    }
}

#[test]
fn eval_leaves_the_markers_of_the_ground_truth_out() {
    require_shared!();
    let scratch = scratch_dir("markers-eval");
    let dir = scratch.path();
    let pred = dir.join("pred.exr");
    room().write_exr(&pred).unwrap();
    for (value, marker) in &MARKERS {
        let (_, gt) = marked_map(dir, *value, marker);
        let run = pano_gpu(&[
            "eval",
            "depth",
            "--pred",
            pred.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
            "--gt-unit",
            marker.unit,
            "--json",
        ]);
        succeeded(&run);
        assert!(
            stderr(&run).contains(&count_line(marker)),
            "{}: {}",
            marker.name,
            stderr(&run)
        );
        let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
        let mae = report["files"][0]["mae"].as_f64().unwrap();
        // Stanford2D3D's 1/512 m steps round the truth by up to 1 mm.
        assert!(mae < 1e-3, "{}: MAE {mae}", marker.name);
        assert_eq!(report["files"][0]["delta1"].as_f64(), Some(1.0));
    }
    // A map with no valid depth at all is refused, naming why.
    let empty = dir.join("empty.exr");
    DepthMap {
        width: 64,
        height: 32,
        metres: vec![1e10; 64 * 32],
    }
    .write_exr(&empty)
    .unwrap();
    let run = pano_gpu(&[
        "eval",
        "depth",
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        empty.to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    assert!(
        stderr(&run).contains("no pixel holds a valid depth")
            && stderr(&run).contains("--max-range"),
        "{}",
        stderr(&run)
    );
}

#[test]
fn layout_fits_to_the_valid_depth_only() {
    require_shared!();
    let scratch = scratch_dir("markers-layout");
    let dir = scratch.path();
    let layout = |depth: &Path, unit: &str, out: &Path| {
        on_apartment(
            "layout",
            "deep3dlayout_tiny",
            ["--depth", "--depth-unit"],
            depth,
            unit,
            &["--config", "128x256:2"],
            out,
        )
    };
    // The reference: the same map with its marked columns left at 0 ("no depth").
    let (_, zeros) = marked_map(dir, 0.0, &MARKERS[0].1);
    let want = dir.join("want.obj");
    succeeded(&layout(&zeros, "mm", &want));
    let want = std::fs::read_to_string(&want).unwrap();
    for (value, marker) in &MARKERS[1..] {
        let (_, path) = marked_map(dir, *value, marker);
        let (obj, seen) = (
            dir.join(format!("{}.obj", marker.name)),
            dir.join(format!("{}_seen.exr", marker.name)),
        );
        let run = layout(&path, marker.unit, &obj);
        succeeded(&run);
        assert!(
            stderr(&run).contains(&count_line(marker)),
            "{}: {}",
            marker.name,
            stderr(&run)
        );
        if marker.unit != "stanford" {
            // Stanford2D3D's steps move the room by up to 1 mm; the others are exact.
            assert_eq!(
                std::fs::read_to_string(&obj).unwrap(),
                want,
                "{}: the marker moved the fit",
                marker.name
            );
        }
        succeeded(&layout(&path, marker.unit, &seen));
        let seen = DepthMap::read_exr(&seen).unwrap();
        let far = seen.metres.iter().copied().fold(0.0f32, f32::max);
        assert!(
            far < 10.0,
            "{}: the fitted room reaches {far} m",
            marker.name
        );
    }
}

#[test]
fn complete_refuses_samples_beyond_the_range_and_never_writes_them() {
    require_shared!();
    let scratch = scratch_dir("markers-complete");
    let dir = scratch.path();
    let complete = |sparse: &Path, unit: &str, out: &Path| {
        on_apartment(
            "complete",
            "dpc_tiny",
            ["--sparse", "--sparse-unit"],
            sparse,
            unit,
            &["--size", "256x512"],
            out,
        )
    };
    for (value, marker) in &MARKERS {
        // As a sparse map: every 41st pixel a sample of the room, the marked columns
        // holding the marker.
        let (map, _) = marked_map(dir, *value, marker);
        let sparse = DepthMap {
            metres: map
                .metres
                .iter()
                .enumerate()
                .map(|(i, &d)| if marked(i) || i % 41 == 0 { d } else { 0.0 })
                .collect(),
            ..map
        };
        let path = dir.join(format!(
            "{}_sparse.{}",
            marker.name,
            if marker.unit == "stanford" {
                "png"
            } else {
                "exr"
            }
        ));
        if marker.unit == "stanford" {
            sparse
                .write_png16(&path, PngDepth::parse("stanford").unwrap())
                .unwrap();
        } else {
            sparse.write_exr(&path).unwrap();
        }
        let out = dir.join(format!("{}_dense.exr", marker.name));
        let run = complete(&path, marker.unit, &out);
        if marker.counted_as == "at 0 or below" {
            // 0 is "no sample" in every encoding.
            succeeded(&run);
            let dense = DepthMap::read_exr(&out).unwrap();
            assert!(
                dense
                    .metres
                    .iter()
                    .all(|d| d.is_finite() && *d <= DEFAULT_MAX_RANGE)
            );
            continue;
        }
        assert!(!run.status.success(), "{}: accepted", marker.name);
        assert!(!out.exists(), "{}: written", marker.name);
        let n = MARKED_COLUMNS * SIZE[0];
        let err = stderr(&run);
        let kind = if marker.counted_as == "not finite" {
            format!("{n} not finite")
        } else {
            format!("{n} beyond the maximum range")
        };
        assert!(
            err.contains(&format!("has {n} samples")) && err.contains(&kind),
            "{}: {err}",
            marker.name
        );
        if marker.name == "far" {
            assert!(err.contains("the largest finite 10000000000 m"), "{err}");
        }
    }
}

/// The issue's own case: LiDAR simulated on a map with 1e10 markers, then completed:
/// nothing in the output beyond the range.
#[test]
fn simulated_lidar_on_a_marked_map_completes_within_the_range() {
    require_shared!();
    let scratch = scratch_dir("markers-pipeline");
    let dir = scratch.path();
    let (_, path) = marked_map(dir, 1e10, &MARKERS[2].1);
    let lidar = dir.join("lidar.exr");
    succeeded(&pano_gpu(&[
        "simulate",
        path.to_str().unwrap(),
        "--lidar",
        "beams=32,vfov=40",
        "-o",
        lidar.to_str().unwrap(),
    ]));
    let out = dir.join("dense.exr");
    let weights = tiny_weights_of("dpc_tiny");
    succeeded(&pano_gpu(&[
        "complete",
        asset("pano3dlayout_apartment1.jpg").to_str().unwrap(),
        "--sparse",
        lidar.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--size",
        "256x512",
        "-o",
        out.to_str().unwrap(),
    ]));
    let dense = DepthMap::read_exr(&out).unwrap();
    let far = dense.metres.iter().copied().fold(0.0f32, f32::max);
    assert!(far <= 10.0, "the completed depth reaches {far} m");
}

/// A small 2:1 RGB panorama, 8 bits.
fn panorama(path: &Path) {
    image::RgbImage::from_fn(128, 64, |x, y| {
        image::Rgb([(x * 2) as u8, (y * 4) as u8, 90])
    })
    .save(path)
    .unwrap();
}

/// `eval depth --pred DIR --gt DIR` pairs each prediction with its view's depth map in
/// folders laid out as Structured3D (NAME.png beside NAME_depth.png, as the
/// validation set), Stanford2D3D (X_rgb / X_depth) and 3D60
/// (N_color_0_... / N_depth_0_...) lay them.
#[test]
fn eval_pairs_dataset_folders_by_view() {
    require_shared!();
    let scratch = scratch_dir("markers-pairing");
    let dir = scratch.path();
    let eval = |pred: &Path, gt: &Path, unit: &str| {
        let run = pano_gpu(&[
            "eval",
            "depth",
            "--pred",
            pred.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
            "--gt-unit",
            unit,
            "--json",
        ]);
        succeeded(&run);
        let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
        report["files"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f["file"].as_str().unwrap().to_string(),
                    f["mae"].as_f64().unwrap(),
                )
            })
            .collect::<Vec<_>>()
    };

    // Laid out as the Structured3D validation set: NAME.png (RGBA, 8 bits) beside
    // NAME_depth.png (16-bit millimetres), predictions named NAME.
    let (s3d, pred) = (dir.join("s3d"), dir.join("s3d_pred"));
    std::fs::create_dir_all(&s3d).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    let truth = room();
    let views = ["scene_03262_3498", "scene_03262_581"];
    for view in views {
        let rgba = image::RgbaImage::from_pixel(128, 64, image::Rgba([90, 120, 150, 255]));
        rgba.save(s3d.join(format!("{view}.png"))).unwrap();
        let depth = s3d.join(format!("{view}_depth.png"));
        truth.write_png16(&depth, PngDepth::MILLIMETRES).unwrap();
        DepthMap::read(&depth, PngDepth::MILLIMETRES)
            .unwrap()
            .write_exr(&pred.join(format!("{view}.exr")))
            .unwrap();
    }
    let scored = eval(&pred, &s3d, "structured3d");
    assert_eq!(
        scored,
        views.map(|v| (v.to_string(), 0.0)).to_vec(),
        "every view paired with its depth map"
    );

    // Stanford2D3D and 3D60 names, a panorama beside each depth map.
    for (rgb, depth, unit) in [
        (
            "camera_1_office_1_frame_0_domain_rgb",
            "camera_1_office_1_frame_0_domain_depth.png",
            "stanford",
        ),
        (
            "7_color_0_Left_Down_0.0",
            "7_depth_0_Left_Down_0.0.exr",
            "m",
        ),
        ("x_color", "x_depth.png", "mm"),
    ] {
        let (gt, pred) = (
            dir.join(format!("{rgb}_gt")),
            dir.join(format!("{rgb}_pred")),
        );
        std::fs::create_dir_all(&gt).unwrap();
        std::fs::create_dir_all(&pred).unwrap();
        panorama(&gt.join(format!("{rgb}.png")));
        let depth_path = gt.join(depth);
        if depth.ends_with(".png") {
            truth
                .write_png16(&depth_path, PngDepth::parse(unit).unwrap())
                .unwrap();
        } else {
            truth.write_exr(&depth_path).unwrap();
        }
        // Predictions named after the panoramas, as `depth DIR --out-dir` names them.
        let written = DepthMap::read(&depth_path, PngDepth::parse(unit).unwrap()).unwrap();
        written.write_exr(&pred.join(format!("{rgb}.exr"))).unwrap();
        let scored = eval(&pred, &gt, unit);
        assert_eq!(scored, vec![(rgb.to_string(), 0.0)], "{rgb}");
    }
}

/// A batch over a folder holding panoramas and their depth maps runs the panoramas
/// alone and says how many maps it left out; `layout DIR --depth DIR` then finds each
/// panorama's map in the same folder.
#[test]
fn batches_leave_out_the_depth_maps_of_a_dataset_folder() {
    require_shared!();
    let scratch = scratch_dir("markers-batch");
    let dir = scratch.path();
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let truth = room().resized([64, 128]);
    for view in ["scene_1", "scene_2"] {
        panorama(&data.join(format!("{view}.png")));
        truth
            .write_png16(
                &data.join(format!("{view}_depth.png")),
                PngDepth::MILLIMETRES,
            )
            .unwrap();
    }
    let out = dir.join("out");
    let weights = tiny_weights();
    let run = pano_gpu(&[
        "depth",
        data.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--size",
        "64x128",
        "--out-dir",
        out.to_str().unwrap(),
        "-o",
        ".exr",
    ]);
    succeeded(&run);
    assert!(
        stderr(&run).contains("left out 2 depth maps"),
        "{}",
        stderr(&run)
    );
    let mut written: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    written.sort();
    assert_eq!(written, ["scene_1.exr", "scene_2.exr"]);

    let meshes = dir.join("meshes");
    let run = pano_gpu(&[
        "layout",
        data.to_str().unwrap(),
        "--weights",
        tiny_weights_of("deep3dlayout_tiny").to_str().unwrap(),
        "--config",
        "128x256:2",
        "--depth",
        data.to_str().unwrap(),
        "--out-dir",
        meshes.to_str().unwrap(),
        "-o",
        ".obj",
    ]);
    succeeded(&run);
    assert!(meshes.join("scene_1.obj").is_file() && meshes.join("scene_2.obj").is_file());
}
