//! `pano-gpu depth` end to end on a real panorama (../shared/assets) with the tiny
//! SliceNet dump's weights: the files it writes hold what the library computes, and
//! bad input is refused with the problem named, nothing overwritten.

use std::path::{Path, PathBuf};
use std::process::Command;

use pano_gpu::WeightSource;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::io::{DepthMap, PngDepth, RgbImage};
use pano_gpu::models::Network;
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::dpc::Dpc;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::{Error, Weights};

use crate::device::gpu;

fn asset(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/assets")
        .join(name);
    assert!(
        path.exists(),
        "{} is missing: the tests use ../shared/assets",
        path.display()
    );
    path
}

/// The weights of a tiny dump (e.g. `slicenet_tiny`) as a safetensors file (a dump itself
/// also holds its inputs and module outputs, which no layer takes).
fn tiny_weights_of(case: &str) -> PathBuf {
    crate::compare::Dump::load_from(&format!("dumps/{case}")).weights_file()
}

fn tiny_weights() -> PathBuf {
    tiny_weights_of("slicenet_tiny")
}

pub(crate) fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pano-gpu-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Fails the test with the command's stderr unless it succeeded.
pub(crate) fn succeeded(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

pub(crate) fn pano_gpu(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pano-gpu"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("the binary runs")
}

#[test]
fn depth_writes_what_the_library_computes() {
    let dir = scratch_dir("depth");
    let image = asset("matterport_UwV83HsGsw3_rgb16.png");
    let (exr, png, ply) = (dir.join("d.exr"), dir.join("d.png"), dir.join("d.ply"));
    let out = pano_gpu(&[
        "depth",
        image.to_str().unwrap(),
        "--weights",
        tiny_weights().to_str().unwrap(),
        "--size",
        "64x128",
        "-o",
        exr.to_str().unwrap(),
        "-o",
        png.to_str().unwrap(),
        "-o",
        ply.to_str().unwrap(),
    ]);
    succeeded(&out);

    let rgb = RgbImage::read(&image).unwrap();
    assert_eq!((rgb.width, rgb.height), (1024, 512));
    let net = SliceNet::load(gpu(), &tiny_weights()).unwrap();
    let want = net.predict(&rgb.to_tensor([64, 128])).unwrap();
    let got = DepthMap::read_exr(&exr).unwrap();
    assert_eq!((got.width, got.height), (128, 64));
    assert_eq!(got.metres, want.data, "the EXR holds the prediction");

    let png16 = image::open(&png).unwrap().into_luma16();
    for (&p, &d) in png16.as_raw().iter().zip(&want.data) {
        let expect = if d > 0.0 {
            (d / 0.001).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        assert_eq!(p, expect, "millimetres, 0 where there is no positive depth");
    }
    let ply_bytes = std::fs::read(&ply).unwrap();
    let positive = want.data.iter().filter(|&&d| d > 0.0).count();
    let header = String::from_utf8_lossy(&ply_bytes[..300]);
    assert!(
        header.contains(&format!("element vertex {positive}\n")),
        "{header}"
    );
    let body = ply_bytes.len() - (header.find("end_header\n").unwrap() + "end_header\n".len());
    assert_eq!(body, positive * 15, "x, y, z as f32 and r, g, b per point");

    // A tilted camera: levelled before SliceNet, its depth turned back after.
    let tilted = dir.join("tilted.exr");
    let out = pano_gpu(&[
        "depth",
        image.to_str().unwrap(),
        "--weights",
        tiny_weights().to_str().unwrap(),
        "--size",
        "64x128",
        "--pitch",
        "-10",
        "--roll",
        "5",
        "-o",
        tilted.to_str().unwrap(),
    ]);
    succeeded(&out);
    let tilt = pano_gpu::geometry::gravity::Tilt {
        roll_deg: 5.0,
        pitch_deg: -10.0,
    };
    // The library's network for that camera (tests/engine/gravity.rs checks it against
    // levelling, the level network and unlevelling).
    let w = Weights::load(&tiny_weights()).unwrap();
    let config = SliceNet::config_of(&w).unwrap();
    let net_tilted = SliceNet::new(gpu(), &WeightSource::file(&w), &config, tilt).unwrap();
    let want_tilted = net_tilted.predict(&rgb.to_tensor([64, 128])).unwrap();
    let got = DepthMap::read_exr(&tilted).unwrap();
    assert_eq!(got.metres, want_tilted.data);
    assert_ne!(got.metres, want.data, "the tilt changes the result");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn depth_refuses_bad_input_and_keeps_existing_files() {
    let dir = scratch_dir("refuse");
    let weights = tiny_weights();
    let weights = weights.to_str().unwrap();
    let jpeg = asset("pano3dlayout_apartment1.jpg");
    let jpeg = jpeg.to_str().unwrap();

    // An output that exists is kept.
    let existing = dir.join("keep.exr");
    std::fs::write(&existing, b"precious").unwrap();
    let out = pano_gpu(&[
        "depth",
        jpeg,
        "--weights",
        weights,
        "--size",
        "64x128",
        "-o",
        existing.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists (pass --overwrite"));
    assert_eq!(std::fs::read(&existing).unwrap(), b"precious");

    // Not 2:1.
    let odd = dir.join("odd.png");
    image::RgbImage::new(300, 200).save(&odd).unwrap();
    let out = pano_gpu(&[
        "depth",
        odd.to_str().unwrap(),
        "--weights",
        weights,
        "-o",
        dir.join("o.exr").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a 2:1 equirectangular panorama"));

    // A corrupt image, a missing one, an unknown output kind.
    let corrupt = dir.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let cases: [(&str, &str, &str); 3] = [
        (
            corrupt.to_str().unwrap(),
            "o.exr",
            "cannot decode the image",
        ),
        ("/no/such/panorama.png", "o.exr", "No such file"),
        (jpeg, "o.tiff", "unknown output kind"),
    ];
    for (input, output, message) in cases {
        let out = pano_gpu(&[
            "depth",
            input,
            "--weights",
            weights,
            "--size",
            "64x128",
            "-o",
            dir.join(output).to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(message), "{input} -> {output}: {stderr}");
    }

    // Weights made for another size than the one asked for.
    let w = Weights::load(&tiny_weights()).unwrap();
    let err = SliceNet::config_of(&w)
        .unwrap()
        .at_size([128, 256])
        .expect_err("refused");
    assert!(matches!(err, Error::Shape { .. }), "{err}");
    assert!(
        err.to_string()
            .contains("these weights are for another input size"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn layout_writes_the_mesh_the_library_predicts() {
    let dir = scratch_dir("layout");
    let image = asset("pano3dlayout_apartment1.jpg");
    let weights = tiny_weights_of("deep3dlayout_tiny");
    let layout = |extra: &[&str]| {
        let mut args = vec![
            "layout",
            image.to_str().unwrap(),
            "--weights",
            weights.to_str().unwrap(),
            "--config",
            "128x256:2",
        ];
        args.extend_from_slice(extra);
        pano_gpu(&args)
    };
    let (obj, ply) = (dir.join("room.obj"), dir.join("room.ply"));
    let out = layout(&["-o", obj.to_str().unwrap(), "-o", ply.to_str().unwrap()]);
    succeeded(&out);
    let w = Weights::load(&weights).unwrap();
    let mut config = Deep3DLayout::config_of(&w).unwrap();
    (config.size, config.level) = ([128, 256], 2);
    let net = Deep3DLayout::new(gpu(), &WeightSource::file(&w), &config, Tilt::default()).unwrap();
    let want = net
        .predict(&RgbImage::read(&image).unwrap().to_tensor([128, 256]))
        .unwrap();
    assert_eq!(want.closedness_problem(), None);
    let text = std::fs::read_to_string(&obj).unwrap();
    let verts: Vec<[f32; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let c: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [c[0], c[1], c[2]]
        })
        .collect();
    assert_eq!(
        verts, want.verts,
        "the OBJ holds the predicted vertices, in order"
    );
    assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 1280);
    let ply_text = std::fs::read(&ply).unwrap();
    assert!(String::from_utf8_lossy(&ply_text[..300]).contains("element face 1280"));

    // Another frame, and the mesh's depth map seen from the camera.
    let (yup, depth) = (dir.join("room_yup.obj"), dir.join("room_depth.exr"));
    let out = layout(&[
        "--axes",
        "y-up",
        "-o",
        yup.to_str().unwrap(),
        "-o",
        depth.to_str().unwrap(),
    ]);
    succeeded(&out);
    let text = std::fs::read_to_string(&yup).unwrap();
    assert!(text.starts_with("# pano-gpu room layout, metres, camera at the origin, Y up"));
    let first_v: Vec<f32> = text
        .lines()
        .find_map(|l| l.strip_prefix("v "))
        .unwrap()
        .split(' ')
        .map(|x| x.parse().unwrap())
        .collect();
    let [x, y, z] = want.verts[0];
    assert_eq!(first_v, [x, z, y], "y-up swaps Y and Z");
    let first_f = text.lines().find(|l| l.starts_with("f ")).unwrap();
    let f = want.faces[0];
    assert_eq!(
        first_f,
        format!("f {} {} {}", f[0] + 1, f[2] + 1, f[1] + 1),
        "the reflection reverses the winding"
    );
    let seen = DepthMap::read_exr(&depth).unwrap();
    let rgb = RgbImage::read(&image).unwrap();
    assert_eq!((seen.width, seen.height), (rgb.width, rgb.height));
    let expected = pano_gpu::geometry::raycast::Scene::from_mesh(&want)
        .unwrap()
        .ranges(rgb.width, rgb.height);
    assert_eq!(seen.metres, expected);
    // (The random tiny weights' mesh need not surround the camera: no coverage test.)
    assert!(seen.metres.iter().any(|&d| d > 0.0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn complete_uses_the_sparse_depth_and_refuses_bad_maps() {
    let dir = scratch_dir("complete");
    let image = asset("pano3dlayout_apartment1.jpg");
    let weights = tiny_weights_of("dpc_tiny");
    let rgb = RgbImage::read(&image).unwrap();
    // A sparse map at the image's size: a few samples, 0 elsewhere.
    let mut metres = vec![0.0f32; rgb.width * rgb.height];
    for (i, m) in metres.iter_mut().enumerate().step_by(97) {
        *m = 1.0 + (i % 500) as f32 / 100.0;
    }
    let sparse = DepthMap {
        width: rgb.width,
        height: rgb.height,
        metres: metres.clone(),
    };
    let sparse_path = dir.join("sparse.exr");
    sparse.write_exr(&sparse_path).unwrap();
    let exr = dir.join("dense.exr");
    let run = |sparse: &Path, out: &Path| {
        pano_gpu(&[
            "complete",
            image.to_str().unwrap(),
            "--sparse",
            sparse.to_str().unwrap(),
            "--weights",
            weights.to_str().unwrap(),
            "--size",
            "256x512",
            "-o",
            out.to_str().unwrap(),
        ])
    };
    let out = run(&sparse_path, &exr);
    succeeded(&out);
    let net = Dpc::load(gpu(), &weights).unwrap();
    let sparse_t = sparse.to_sparse_tensor(&sparse_path, [256, 512]).unwrap();
    assert!(
        sparse_t.data.iter().any(|&v| v > 0.0),
        "samples survive the resize"
    );
    let want = net.predict(&rgb.to_tensor([256, 512]), &sparse_t).unwrap();
    assert_eq!(DepthMap::read_exr(&exr).unwrap().metres, want.data);
    let pure = net
        .predict(
            &rgb.to_tensor([256, 512]),
            &pano_gpu::HostTensor::zeros(&[1, 1, 256, 512]),
        )
        .unwrap();
    assert_ne!(
        pure.data, want.data,
        "the sparse depth changes the prediction"
    );

    // NaN and negative depths are refused; so is a map of another size.
    metres[5] = f32::NAN;
    metres[9] = -1.0;
    let bad = dir.join("bad.exr");
    DepthMap {
        width: rgb.width,
        height: rgb.height,
        metres,
    }
    .write_exr(&bad)
    .unwrap();
    let out = run(&bad, &dir.join("o1.exr"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("2 depths that are not finite or negative"),
        "{stderr}"
    );
    let small = dir.join("small.exr");
    DepthMap {
        width: 64,
        height: 32,
        metres: vec![0.0; 64 * 32],
    }
    .write_exr(&small)
    .unwrap();
    let out = run(&small, &dir.join("o2.exr"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("must be registered at the same size"),
        "{stderr}"
    );
    assert!(!dir.join("o1.exr").exists() && !dir.join("o2.exr").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn simulate_samples_a_real_depth_map() {
    let dir = scratch_dir("simulate");
    let depth = asset("matterport_001ad2ad_depth.png");
    let out = dir.join("lidar.exr");
    let run = pano_gpu(&[
        "simulate",
        depth.to_str().unwrap(),
        "--depth-unit",
        "0.00025",
        "--lidar",
        "beams=16,vfov=30",
        "-o",
        out.to_str().unwrap(),
    ]);
    succeeded(&run);
    let dense = DepthMap::read(&depth, PngDepth::parse("matterport").unwrap()).unwrap();
    let sparse = DepthMap::read_exr(&out).unwrap();
    assert_eq!((sparse.width, sparse.height), (2048, 1024));
    let samples = sparse.metres.iter().filter(|&&d| d > 0.0).count();
    assert!(samples > 10_000, "{samples} samples");
    assert!(
        sparse
            .metres
            .iter()
            .zip(&dense.metres)
            .all(|(&s, &d)| s == 0.0 || (s - d).abs() <= 1e-6 * d),
        "returns are the map's depths"
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("% of pixels with a sample"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn simulate_casts_offset_heads_at_a_mesh_and_keeps_feature_points() {
    let dir = scratch_dir("simulate-mesh");
    let room = dir.join("room.obj");
    pano_gpu::geometry::mesh::TriangleMesh::cuboid([-3.0, -4.0, -1.6], [5.0, 2.0, 1.2])
        .write(&room, pano_gpu::geometry::Axes::Network)
        .unwrap();
    let lidar = dir.join("lidar.exr");
    let run = pano_gpu(&[
        "simulate",
        room.to_str().unwrap(),
        "--size",
        "256x512",
        "--lidar",
        "beams=16,vfov=30,x=0.5,z=0.3,pitch=10",
        "-o",
        lidar.to_str().unwrap(),
    ]);
    succeeded(&run);
    let sparse = DepthMap::read_exr(&lidar).unwrap();
    assert_eq!((sparse.width, sparse.height), (512, 256));
    // Every return, seen from the camera, lies on the room's walls, floor or ceiling.
    let mut n = 0;
    for (i, &r) in sparse.metres.iter().enumerate() {
        if r > 0.0 {
            let p = pano_gpu::geometry::pixel_ray(i % 512, i / 512, 512, 256) * r;
            let gap = [
                p.x + 3.0,
                5.0 - p.x,
                p.y + 4.0,
                2.0 - p.y,
                p.z + 1.6,
                1.2 - p.z,
            ]
            .into_iter()
            .fold(f32::MAX, f32::min);
            assert!(gap.abs() < 0.06, "pixel {i}: {p} is {gap} m off the room");
            n += 1;
        }
    }
    assert!(n > 3000, "{n} returns");
    let features = dir.join("features.exr");
    let image = asset("matterport_UwV83HsGsw3_rgb16.png");
    let run = pano_gpu(&[
        "simulate",
        room.to_str().unwrap(),
        "--size",
        "512x1024",
        "--features",
        "8000",
        "--image",
        image.to_str().unwrap(),
        "-o",
        features.to_str().unwrap(),
    ]);
    succeeded(&run);
    let kept = DepthMap::read_exr(&features).unwrap();
    let samples = kept.metres.iter().filter(|&&d| d > 0.0).count();
    // OpenCV's SIFT with the same settings finds 501 keypoints on this image (390 pixels).
    assert!((150..1500).contains(&samples), "{samples} feature samples");
    // A panorama of another aspect than the depth is refused.
    let run = pano_gpu(&[
        "simulate",
        room.to_str().unwrap(),
        "--size",
        "512x512",
        "--features",
        "100",
        "--image",
        image.to_str().unwrap(),
        "-o",
        dir.join("bad.exr").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && stderr.contains("same aspect"),
        "{stderr}"
    );
    assert!(!dir.join("bad.exr").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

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
    let dir = scratch_dir("eval-depth");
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
    assert!(err.contains("no ground truth named unmatched"), "{err}");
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
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_layout_against_a_mesh_and_a_corner_annotation() {
    let dir = scratch_dir("eval-layout");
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
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn batches_run_folders_and_globs_skipping_bad_inputs() {
    let dir = scratch_dir("batch");
    let inputs = dir.join("in");
    std::fs::create_dir_all(&inputs).unwrap();
    for name in [
        "matterport_UwV83HsGsw3_rgb16.png",
        "pano3dlayout_apartment1.jpg",
    ] {
        std::fs::copy(asset(name), inputs.join(name)).unwrap();
    }
    std::fs::write(inputs.join("broken.png"), b"not a png").unwrap();
    let out = dir.join("out");
    let weights = tiny_weights();
    let depth = |extra: &[&str]| {
        let mut args = vec![
            "depth",
            "--weights",
            weights.to_str().unwrap(),
            "--size",
            "64x128",
        ];
        args.extend_from_slice(extra);
        pano_gpu(&args)
    };
    let run = depth(&[
        inputs.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "-o",
        ".exr",
        "-o",
        "_cloud.ply",
    ]);
    let err = String::from_utf8_lossy(&run.stderr);
    // The broken file is reported and counted; the others are written.
    assert!(!run.status.success(), "{err}");
    assert!(
        err.contains("broken.png") && err.contains("1 of 3 inputs"),
        "{err}"
    );
    let net = SliceNet::load(gpu(), &weights).unwrap();
    for stem in ["matterport_UwV83HsGsw3_rgb16", "pano3dlayout_apartment1"] {
        let input = std::fs::read_dir(&inputs)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.file_stem().unwrap() == stem)
            .unwrap();
        let want = net
            .predict(&RgbImage::read(&input).unwrap().to_tensor([64, 128]))
            .unwrap();
        let got = DepthMap::read_exr(&out.join(format!("{stem}.exr"))).unwrap();
        assert_eq!(got.metres, want.data, "{stem}");
        assert!(out.join(format!("{stem}_cloud.ply")).exists());
    }
    // Again over a glob: existing outputs are kept, not overwritten.
    let kept = out.join("pano3dlayout_apartment1.exr");
    std::fs::write(&kept, b"precious").unwrap();
    let pattern = inputs.join("*.jpg");
    let run = depth(&[
        pattern.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "-o",
        ".exr",
    ]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("exists"), "{err}");
    assert_eq!(std::fs::read(&kept).unwrap(), b"precious");
    // Several inputs need a folder for their outputs.
    let run = depth(&[
        inputs.to_str().unwrap(),
        "-o",
        dir.join("x.exr").to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&run.stderr).contains("--out-dir"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn synth_writes_the_scenes_the_library_generates_and_keeps_existing_ones() {
    use pano_gpu::synth;
    let dir = scratch_dir("synth");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "synth", "--count", "2", "--res", "32x64", "--seed", "9", "-o",
        ];
        args.push(dir.to_str().unwrap());
        args.extend_from_slice(extra);
        pano_gpu(&args)
    };
    let out = run(&[]);
    succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("scenes/s"));
    for i in 0..2 {
        let stem = format!("room_{i:06}");
        let [png, exr, obj, json] = synth::paths(&dir, &stem);
        let expected = synth::generate(synth::scene_seed(9, i), [32, 64]).unwrap();
        let image = image::open(&png).unwrap().to_rgb8();
        assert_eq!((image.width(), image.height()), (64, 32));
        assert!(image.into_raw() == expected.rgb, "{stem}: the PNG");
        assert_eq!(
            DepthMap::read_exr(&exr).unwrap().metres,
            expected.depth.metres
        );
        let mesh = pano_gpu::geometry::mesh::TriangleMesh::read_obj(&obj).unwrap();
        assert_eq!(mesh.closedness_problem(), None);
        assert_eq!(mesh.faces.len(), expected.layout.faces.len());
        let params: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        for key in ["seed", "shape", "materials"] {
            assert_eq!(params[key], expected.params[key], "{key}");
        }
    }
    let before = std::fs::read(dir.join("room_000000.png")).unwrap();
    let again = run(&[]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--overwrite"));
    assert_eq!(std::fs::read(dir.join("room_000000.png")).unwrap(), before);
    succeeded(&run(&["--start", "2"]));
    assert!(dir.join("room_000003.json").exists());
}

/// A healthy run prints no "error:" line: GL/EGL, whose probe complains about
/// XDG_RUNTIME_DIR on headless machines, is opened only with `WGPU_BACKEND=gl`.
#[test]
fn a_healthy_run_prints_no_errors() {
    let out = Command::new(env!("CARGO_BIN_EXE_pano-gpu"))
        .arg("info")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("WGPU_BACKEND")
        .output()
        .expect("the binary runs");
    succeeded(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.to_lowercase().contains("error"),
        "pano-gpu info printed: {stderr}"
    );
}

/// Reports are JSON and CSV whatever the file names: quotes, backslashes, commas and
/// control characters are escaped by the writers, not pasted in. (Such names cannot
/// be made on Windows.)
#[cfg(unix)]
#[test]
fn eval_reports_escape_file_names() {
    let dir = scratch_dir("eval-names");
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
    let _ = std::fs::remove_dir_all(&dir);
}

/// `bench --json` is JSON, with a size a model cannot take reported in its row.
#[test]
fn bench_json_reports_a_size_a_model_cannot_take() {
    let out = pano_gpu(&[
        "bench", "--model", "dpc", "--res", "64x96", "--runs", "1", "--json",
    ]);
    succeeded(&out);
    let json = String::from_utf8(out.stdout).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
    let row = &report["models"][0];
    assert_eq!(row["model"], "DPC", "{json}");
    assert_eq!(row["res"], "64x96", "{json}");
    let error = row["error"].as_str().unwrap_or_else(|| panic!("{json}"));
    assert!(error.contains("power of two from 32"), "{json}");
}

/// A run killed while it writes leaves no half-written file under a requested name:
/// `synth` is killed the moment its large panorama's name appears (without the write
/// through a temporary file and a rename, the name appears when the encoder starts).
#[test]
fn a_killed_run_leaves_no_half_written_file() {
    let dir = scratch_dir("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pano-gpu"))
        .args([
            "synth",
            "--count",
            "1",
            "--res",
            "1024x2048",
            "--seed",
            "5",
            "-o",
        ])
        .arg(&dir)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the binary runs");
    let png = dir.join("room_000000.png");
    let start = std::time::Instant::now();
    while !png.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(
                png.exists(),
                "synth ended ({status}) before writing {}",
                png.display()
            );
            break;
        }
        assert!(
            start.elapsed().as_secs() < 300,
            "synth wrote nothing in 5 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let image = image::open(&png).expect("the panorama is whole");
    assert_eq!((image.width(), image.height()), (2048, 1024));
    // Whatever else got its name is whole too; only hidden temporary files may remain.
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with('.') {
            assert!(name.contains(".partial-"), "{name}");
        } else if name.ends_with(".exr") {
            DepthMap::read_exr(&path).expect("a whole EXR");
        } else if name.ends_with(".obj") {
            pano_gpu::geometry::mesh::TriangleMesh::read_obj(&path).expect("a whole OBJ");
        } else if name.ends_with(".json") {
            let text = std::fs::read_to_string(&path).unwrap();
            serde_json::from_str::<serde_json::Value>(&text).expect("whole JSON");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
