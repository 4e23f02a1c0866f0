//! Runs over folders and globs, and what a killed run leaves behind.

use std::process::Command;

use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::models::slicenet::SliceNet;

use crate::device::gpu;
use crate::run::pano_gpu;
use crate::scratch::scratch_dir;
use crate::{asset, tiny_weights};

#[test]
fn batches_run_folders_and_globs_skipping_bad_inputs() {
    require_shared!();
    let scratch = scratch_dir("batch");
    let dir = scratch.path();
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
}

/// A run killed while it writes leaves no half-written file under a requested name:
/// `synth` is killed the moment its large panorama's name appears (without the write
/// through a temporary file and a rename, the name appears when the encoder starts).
#[test]
fn a_killed_run_leaves_no_half_written_file() {
    require_shared!();
    let scratch = scratch_dir("killed");
    let dir = scratch.path();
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
        .arg(dir)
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
    for entry in std::fs::read_dir(dir).unwrap() {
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
}
