//! `pano-gpu eval`: the papers' metrics from dataset files and folders; reports that
//! stay JSON and CSV whatever the file names.

use pano_gpu::io::{DepthMap, PngDepth};

use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;

/// A metric of the first file in `eval --json`'s report.
fn json_number(json: &str, key: &str) -> f64 {
    let report: serde_json::Value =
        serde_json::from_str(json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
    report["files"][0][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} in {json}"))
}

#[test]
fn eval_depth_reads_dataset_pngs_and_folders() {
    let scratch = scratch_dir("eval-depth");
    let dir = scratch.path();
    let (pred_dir, gt_dir) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pred_dir).unwrap();
    std::fs::create_dir_all(&gt_dir).unwrap();
    // Ground truth in Stanford2D3D's encoding (1/512 m, 65535 = no reading) in its
    // left third; the prediction 10% too far everywhere, and wild where gt has none.
    let (w, h) = (96, 48);
    let gt = DepthMap {
        width: w,
        height: h,
        metres: (0..w * h)
            .map(|i| {
                if i % w < w / 3 {
                    0.0
                } else {
                    1.0 + (i % 7) as f32 * 0.25
                }
            })
            .collect(),
    };
    let stanford = PngDepth::parse("stanford").unwrap();
    gt.write_png16(&gt_dir.join("a.png"), stanford).unwrap();
    let pred = DepthMap {
        metres: gt
            .metres
            .iter()
            .map(|&d| if d > 0.0 { 1.1 * d } else { 50.0 })
            .collect(),
        ..gt
    };
    pred.write_exr(&pred_dir.join("a.exr")).unwrap();
    pred.write_exr(&pred_dir.join("unmatched.exr")).unwrap();
    std::fs::write(pred_dir.join("b.exr"), b"not an exr").unwrap();
    gt.write_png16(&gt_dir.join("b.png"), stanford).unwrap();
    let raw = image::open(gt_dir.join("a.png")).unwrap().into_luma16();
    assert_eq!(
        raw.as_raw()[0],
        u16::MAX,
        "no reading is 65535 in Stanford2D3D"
    );
    fn args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec!["eval", "depth", "--pred"];
        a.extend_from_slice(extra);
        a
    }
    let one = pano_gpu(
        &[
            &args(&[pred_dir.join("a.exr").to_str().unwrap()])[..],
            &[
                "--gt",
                gt_dir.join("a.png").to_str().unwrap(),
                "--gt-unit",
                "stanford",
                "--json",
            ],
        ]
        .concat(),
    );
    let json = String::from_utf8_lossy(&one.stdout);
    succeeded(&one);
    assert!((json_number(&json, "abs_rel") - 0.1).abs() < 1e-5, "{json}");
    assert_eq!(json_number(&json, "delta1"), 1.0, "{json}");
    // Folders: the bad file and the unmatched one are reported, the rest evaluated.
    let many = pano_gpu(
        &[
            &args(&[pred_dir.to_str().unwrap()])[..],
            &[
                "--gt",
                gt_dir.to_str().unwrap(),
                "--gt-unit",
                "stanford",
                "--csv",
            ],
        ]
        .concat(),
    );
    let (out, err) = (
        String::from_utf8_lossy(&many.stdout),
        String::from_utf8_lossy(&many.stderr),
    );
    assert!(many.status.success(), "{err}");
    assert!(
        out.starts_with("file,mae,mse,rmse,rmse_log,abs_rel"),
        "{out}"
    );
    assert_eq!(
        out.lines()
            .filter(|l| l.starts_with("a,") || l.starts_with("mean,"))
            .count(),
        2,
        "{out}"
    );
    assert!(err.contains("b: ") && err.contains("skipped"), "{err}");
    assert!(err.contains("no ground truth of view unmatched"), "{err}");
    // A mask that leaves nothing is an error, not NaN.
    let black = image::GrayImage::new(w as u32, h as u32);
    black.save(dir.join("mask.png")).unwrap();
    let masked = pano_gpu(
        &[
            &args(&[pred_dir.join("a.exr").to_str().unwrap()])[..],
            &[
                "--gt",
                gt_dir.join("a.png").to_str().unwrap(),
                "--gt-unit",
                "stanford",
            ],
            &["--mask", dir.join("mask.png").to_str().unwrap()],
        ]
        .concat(),
    );
    let err = String::from_utf8_lossy(&masked.stderr);
    assert!(
        !masked.status.success() && err.contains("no valid ground-truth pixel"),
        "{err}"
    );
}

#[test]
fn eval_layout_against_a_mesh_and_a_corner_annotation() {
    let scratch = scratch_dir("eval-layout");
    let dir = scratch.path();
    // A 5 m x 4 m room, the camera 1.6 m above its floor, ceiling 1.2 m above the camera.
    let room = pano_gpu::geometry::mesh::TriangleMesh::cuboid([-2.0, -1.5, -1.6], [3.0, 2.5, 1.2]);
    let pred = dir.join("room.obj");
    room.write(&pred, pano_gpu::geometry::Axes::Network)
        .unwrap();
    let pixel = |x: f32, y: f32, z: f32| {
        let [u, v] = pano_gpu::geometry::pixel_at(glam::Vec3::new(x, y, z), 1024, 512);
        format!("{u} {v}\n")
    };
    let mut cor = String::new();
    for (x, y) in [(-2.0, -1.5), (3.0, -1.5), (3.0, 2.5), (-2.0, 2.5)] {
        cor += &pixel(x, y, 1.2);
        cor += &pixel(x, y, -1.6);
    }
    let label = dir.join("room_cor.txt");
    std::fs::write(&label, cor).unwrap();
    for gt in [&pred, &label] {
        let out = pano_gpu(&[
            "eval",
            "layout",
            "--pred",
            pred.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
            "--json",
        ]);
        let json = String::from_utf8_lossy(&out.stdout);
        succeeded(&out);
        assert!(json_number(&json, "iou3d") > 0.97, "{json}");
        assert!(json_number(&json, "fscore_0.1") > 0.95, "{json}");
    }
}

/// A prediction at half the ground truth's size is resized to it with its metres
/// kept (a resize once clamped every depth to 1 m).
#[test]
fn eval_resizes_predictions_keeping_metric_depth() {
    let scratch = scratch_dir("eval-resize");
    let dir = scratch.path();
    let map = |w: usize, h: usize| DepthMap {
        width: w,
        height: h,
        metres: (0..w * h)
            .map(|i| 2.0 + (i / w) as f32 / h as f32)
            .collect(),
    };
    let (pred, gt) = (dir.join("pred.exr"), dir.join("gt.exr"));
    map(64, 32).write_exr(&pred).unwrap();
    map(128, 64).write_exr(&gt).unwrap();
    let out = pano_gpu(&[
        "eval",
        "depth",
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "--json",
    ]);
    succeeded(&out);
    let json = String::from_utf8_lossy(&out.stdout);
    assert!(json_number(&json, "mae") < 0.01, "{json}");
    assert_eq!(json_number(&json, "delta1"), 1.0, "{json}");
}

/// A 4 m x 4 m x 2.6 m room, the camera centred 1.6 m above its floor, and its range
/// map at `w` x `h`.
fn box_room(w: usize, h: usize) -> (pano_gpu::geometry::mesh::TriangleMesh, Vec<f32>) {
    let room = pano_gpu::geometry::mesh::TriangleMesh::cuboid([-2.0, -2.0, -1.6], [2.0, 2.0, 1.0]);
    let ranges = pano_gpu::geometry::raycast::Scene::from_mesh(&room)
        .unwrap()
        .ranges(w, h);
    (room, ranges)
}

/// `--box WxDxH` scores the fixed box room instead of predictions: exactly right on a
/// box room of that size, wrong on another, and clear errors for sizes it cannot take.
#[test]
fn eval_scores_the_fixed_box_baseline() {
    let scratch = scratch_dir("eval-box");
    let dir = scratch.path();
    // The box room's range map and its mesh as ground truth.
    let (w, h) = (128, 64);
    let (room, ranges) = box_room(w, h);
    let depth = DepthMap {
        width: w,
        height: h,
        metres: ranges,
    };
    let (gt_depth, gt_room) = (dir.join("room.exr"), dir.join("room.obj"));
    depth.write_exr(&gt_depth).unwrap();
    room.write(&gt_room, pano_gpu::geometry::Axes::Network)
        .unwrap();
    let eval = |what: &str, gt: &std::path::Path, size: &str| {
        pano_gpu(&[
            "eval",
            what,
            "--box",
            size,
            "--gt",
            gt.to_str().unwrap(),
            "--json",
        ])
    };
    let out = eval("depth", &gt_depth, "4x4x2.6");
    succeeded(&out);
    let json = String::from_utf8_lossy(&out.stdout);
    assert!(json_number(&json, "mae") < 1e-4, "{json}");
    let out = eval("depth", &gt_depth, "6x4x2.6");
    succeeded(&out);
    assert!(json_number(&String::from_utf8_lossy(&out.stdout), "mae") > 0.1);
    let out = eval("layout", &gt_room, "4x4x2.6");
    succeeded(&out);
    let json = String::from_utf8_lossy(&out.stdout);
    assert!(json_number(&json, "iou3d") > 0.97, "{json}");
    let out = eval("layout", &gt_room, "4x8x2.6");
    succeeded(&out);
    assert!(json_number(&String::from_utf8_lossy(&out.stdout), "iou3d") < 0.6);
    for (size, message) in [
        ("4x4", "three positive sizes"),
        (
            "4x4x1.2",
            "must lie between the box's floor and its 1.2 m ceiling",
        ),
    ] {
        let out = eval("layout", &gt_room, size);
        assert!(!out.status.success(), "--box {size}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(message), "--box {size}: {stderr}");
    }
    // In a folder beside a panorama, the `_depth` file alone, named without the suffix.
    let folder = dir.join("scenes");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::copy(&gt_depth, folder.join("scene_depth.exr")).unwrap();
    image::RgbImage::new(w as u32, h as u32)
        .save(folder.join("scene.png"))
        .unwrap();
    let out = eval("depth", &folder, "4x4x2.6");
    succeeded(&out);
    let json = String::from_utf8_lossy(&out.stdout);
    let report: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(report["files"].as_array().unwrap().len(), 1, "{json}");
    assert_eq!(report["files"][0]["file"], "scene", "{json}");
    let both = pano_gpu(&[
        "eval",
        "depth",
        "--box",
        "4x4x2.6",
        "--pred",
        gt_depth.to_str().unwrap(),
        "--gt",
        gt_depth.to_str().unwrap(),
    ]);
    assert!(!both.status.success(), "--box and --pred together");
}

/// Reports are JSON and CSV whatever the file names: quotes, backslashes, commas and
/// control characters are escaped by the writers, not pasted in. (Such names cannot
/// be made on Windows.)
#[cfg(unix)]
#[test]
fn eval_reports_escape_file_names() {
    let scratch = scratch_dir("eval-names");
    let dir = scratch.path();
    let (pred_dir, gt_dir) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pred_dir).unwrap();
    std::fs::create_dir_all(&gt_dir).unwrap();
    let name = "a\"b\\c\u{1}d,e";
    let depth = DepthMap {
        width: 32,
        height: 16,
        metres: (0..512).map(|i| 1.0 + (i % 5) as f32).collect(),
    };
    depth
        .write_exr(&pred_dir.join(format!("{name}.exr")))
        .unwrap();
    depth
        .write_exr(&gt_dir.join(format!("{name}.exr")))
        .unwrap();
    let run = |format: &str| {
        let out = pano_gpu(&[
            "eval",
            "depth",
            "--pred",
            pred_dir.to_str().unwrap(),
            "--gt",
            gt_dir.to_str().unwrap(),
            format,
        ]);
        succeeded(&out);
        String::from_utf8(out.stdout).unwrap()
    };
    let json = run("--json");
    let report: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
    assert_eq!(report["files"][0]["file"], name, "{json}");
    assert_eq!(report["mean"]["mae"], 0.0, "{json}");
    let csv = run("--csv");
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    assert_eq!(&reader.headers().unwrap()[0], "file", "{csv}");
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(&rows[0][0], name, "{csv}");
    assert_eq!(&rows[0][1], "0", "{csv}");
}

/// `--region` scores the room's walls, floor and ceiling apart from what stands in
/// front of them, the layout given as a mesh or a corner annotation, one file or
/// folders: a prediction right on the room and blind to the furniture is perfect on
/// one and wrong on the other.
#[test]
fn eval_depth_scores_the_room_and_the_objects_apart() {
    let scratch = scratch_dir("eval-region");
    let dir = scratch.path();
    // The box room; in the truth a block at half the range over a quarter of the
    // columns' lower half.
    let (w, h) = (128, 64);
    let (room, ranges) = box_room(w, h);
    let block = |i: usize| i % w < w / 4 && i / w >= h / 2;
    let truth = DepthMap {
        width: w,
        height: h,
        metres: (0..w * h)
            .map(|i| if block(i) { 0.5 * ranges[i] } else { ranges[i] })
            .collect(),
    };
    let blind = DepthMap {
        width: w,
        height: h,
        metres: ranges.clone(),
    };
    let (pred, gt, mesh) = (
        dir.join("pred.exr"),
        dir.join("gt.exr"),
        dir.join("room.obj"),
    );
    blind.write_exr(&pred).unwrap();
    truth.write_exr(&gt).unwrap();
    room.write(&mesh, pano_gpu::geometry::Axes::Network)
        .unwrap();
    let mut cor = String::new();
    for (x, y) in [(-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)] {
        for z in [1.0, -1.6] {
            let [u, v] = pano_gpu::geometry::pixel_at(glam::Vec3::new(x, y, z), 1024, 512);
            cor += &format!("{u} {v}\n");
        }
    }
    let label = dir.join("room_layout.txt");
    std::fs::write(&label, cor).unwrap();
    // `eval depth --pred P --gt G` with `options`, as JSON.
    let run = |pred: &std::path::Path, gt: &std::path::Path, options: &[&str]| {
        let mut args = vec![
            "eval",
            "depth",
            "--pred",
            pred.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
        ];
        args.extend_from_slice(options);
        args.push("--json");
        pano_gpu(&args)
    };
    let eval = |pred: &std::path::Path, gt: &std::path::Path, layout: &std::path::Path, region| {
        run(
            pred,
            gt,
            &["--layout", layout.to_str().unwrap(), "--region", region],
        )
    };
    for layout in [&mesh, &label] {
        let out = eval(&pred, &gt, layout, "room");
        succeeded(&out);
        let json = String::from_utf8_lossy(&out.stdout);
        assert!(
            json_number(&json, "mae") < 1e-3,
            "{}: {json}",
            layout.display()
        );
        assert_eq!(json_number(&json, "delta1"), 1.0, "{json}");
        let out = eval(&pred, &gt, layout, "objects");
        succeeded(&out);
        let json = String::from_utf8_lossy(&out.stdout);
        assert_eq!(json_number(&json, "delta1"), 0.0, "{json}");
        assert!((json_number(&json, "abs_rel") - 1.0).abs() < 1e-3, "{json}");
    }
    // Folders named as `synth` names its files: the truth and the layout found under
    // the view's name with `_depth` and `_layout`.
    let (pred_dir, gt_dir) = (dir.join("preds"), dir.join("truths"));
    std::fs::create_dir_all(&pred_dir).unwrap();
    std::fs::create_dir_all(&gt_dir).unwrap();
    std::fs::copy(&pred, pred_dir.join("room.exr")).unwrap();
    std::fs::copy(&gt, gt_dir.join("room_depth.exr")).unwrap();
    let out = eval(&pred_dir, &gt_dir, dir, "objects");
    succeeded(&out);
    assert_eq!(
        json_number(&String::from_utf8_lossy(&out.stdout), "delta1"),
        0.0
    );
    // A view with nothing in front of its walls has no objects to score; a region
    // that is neither, or no layout, is refused.
    let out = eval(&pred, &pred, &mesh, "objects");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("too few pixels in the objects region"),
        "{stderr}"
    );
    let out = eval(&pred, &gt, &mesh, "walls");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("room or objects"));
    let out = run(&pred, &gt, &["--region", "room"]);
    assert!(!out.status.success(), "--region without --layout");
    let out = run(
        &pred,
        &gt,
        &[
            "--layout",
            mesh.to_str().unwrap(),
            "--region",
            "room",
            "--protocol",
            "slicenet",
        ],
    );
    assert!(!out.status.success(), "--region with the SliceNet protocol");
    assert!(String::from_utf8_lossy(&out.stderr).contains("standard protocol only"));
    let missing = eval(&pred_dir, &gt_dir, &pred_dir, "room");
    assert!(!missing.status.success());
    assert!(
        String::from_utf8_lossy(&missing.stderr).contains("no layout named room.obj"),
        "{}",
        String::from_utf8_lossy(&missing.stderr)
    );
}
