//! `pano-gpu depth`: SliceNet's depth files against the library's prediction; bad
//! input refused, existing files kept.

use pano_gpu::WeightSource;
use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::{Error, Weights};

use crate::device::gpu;
use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;
use crate::{asset, tiny_weights};

#[test]
fn depth_writes_what_the_library_computes() {
    require_shared!();
    let scratch = scratch_dir("depth");
    let dir = scratch.path();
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
}

/// `--tta 2`: the geometric mean of the network on the image, its half turn and both
/// mirrored, each turned back, computed here column by column from the library's
/// single runs; refused with a tilt.
#[test]
fn depth_tta_averages_turned_and_mirrored_runs() {
    require_shared!();
    let scratch = scratch_dir("tta");
    let dir = scratch.path();
    let image = asset("matterport_UwV83HsGsw3_rgb16.png");
    let weights = tiny_weights();
    let exr = dir.join("tta.exr");
    let args = [
        "depth",
        image.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--size",
        "64x128",
        "--tta",
        "2",
        "-o",
        exr.to_str().unwrap(),
    ];
    let run = |extra: &[&str]| pano_gpu(&[&args[..], extra].concat());
    succeeded(&run(&[]));

    let net = SliceNet::load(gpu(), &weights).unwrap();
    let x = RgbImage::read(&image).unwrap().to_tensor([64, 128]);
    let (h, w) = (64, 128);
    // Column `c` of a view shows column source(c) of the image.
    let source =
        |shift: usize, mirror: bool, c: usize| (if mirror { w - 1 - c } else { c } + shift) % w;
    // Per pixel: the sum of the logs of the positive depths, and their count.
    let mut logs = vec![(0.0f64, 0u32); h * w];
    for (shift, mirror) in [(0, false), (0, true), (64, false), (64, true)] {
        let mut view = x.clone();
        for plane in 0..3 {
            for y in 0..h {
                for c in 0..w {
                    view.data[(plane * h + y) * w + c] =
                        x.data[(plane * h + y) * w + source(shift, mirror, c)];
                }
            }
        }
        let depth = net.predict(&view).unwrap();
        for y in 0..h {
            for c in 0..w {
                let d = depth.data[y * w + c];
                if d > 0.0 {
                    let acc = &mut logs[y * w + source(shift, mirror, c)];
                    (acc.0, acc.1) = (acc.0 + f64::from(d).ln(), acc.1 + 1);
                }
            }
        }
    }
    let got = DepthMap::read_exr(&exr).unwrap();
    let single = net.predict(&x).unwrap();
    // The tiny network's random weights give negative depths too: no depth, left out.
    assert!(logs.iter().any(|l| l.1 == 4) && logs.iter().any(|l| l.1 < 4));
    for (i, (&g, &(l, n))) in got.metres.iter().zip(&logs).enumerate() {
        let want = if n == 0 {
            0.0
        } else {
            (l / f64::from(n)).exp() as f32
        };
        assert!(
            (g - want).abs() <= 1e-6 * want,
            "pixel {i}: {g} against {want}"
        );
    }
    assert_ne!(
        got.metres, single.data,
        "the network is not equivariant: the views differ"
    );

    let out = run(&["--roll", "5", "--overwrite"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--tta turns the panorama"));
}

#[test]
fn depth_refuses_bad_input_and_keeps_existing_files() {
    require_shared!();
    let scratch = scratch_dir("refuse");
    let dir = scratch.path();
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
}
