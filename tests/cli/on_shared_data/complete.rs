//! `pano-gpu complete`: DPC with sparse depth; bad sparse maps refused.

use std::path::Path;

use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::models::dpc::Dpc;

use crate::device::gpu;
use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;
use crate::{asset, tiny_weights_of};

#[test]
fn complete_uses_the_sparse_depth_and_refuses_bad_maps() {
    require_shared!();
    let scratch = scratch_dir("complete");
    let dir = scratch.path();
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
    let run_with = |sparse: &Path, out: &Path, more: &[&str]| {
        let mut args = vec![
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
        ];
        args.extend_from_slice(more);
        pano_gpu(&args)
    };
    let run = |sparse: &Path, out: &Path| run_with(sparse, out, &[]);
    succeeded(&run(&sparse_path, &exr));
    let raw = dir.join("raw.exr");
    succeeded(&run_with(&sparse_path, &raw, &["--no-anchor"]));
    let net = Dpc::load(gpu(), &weights).unwrap();
    let sparse_t = sparse
        .to_sparse_tensor(&sparse_path, [256, 512], pano_gpu::io::DEFAULT_MAX_RANGE)
        .unwrap();
    assert!(
        sparse_t.data.iter().any(|&v| v > 0.0),
        "samples survive the resize"
    );
    let want = net.predict(&rgb.to_tensor([256, 512]), &sparse_t).unwrap();
    assert_eq!(DepthMap::read_exr(&raw).unwrap().metres, want.data);
    // By default the depth is anchored to the samples: nearer them than the network's.
    let samples = DepthMap::from_tensor(&sparse_t);
    let anchored =
        pano_gpu::sparse::anchor::anchor(&DepthMap::from_tensor(&want), &samples).unwrap();
    let written = DepthMap::read_exr(&exr).unwrap();
    assert_eq!(written.metres, anchored.metres);
    let error_at_samples = |depth: &[f32]| {
        let (mut sum, mut n) = (0.0, 0);
        for (d, s) in depth.iter().zip(&samples.metres) {
            if *s > 0.0 {
                sum += (d.max(1e-3).ln() - s.ln()).abs();
                n += 1;
            }
        }
        sum / n as f32
    };
    let (before, after) = (
        error_at_samples(&want.data),
        error_at_samples(&written.metres),
    );
    assert!(
        after < 0.5 * before,
        "log error at the samples: {before} -> {after}"
    );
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
        !out.status.success()
            && stderr
                .contains("2 samples that are not depths within 100 m (1 not finite, 1 negative"),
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
    // An output may not replace the sparse map, even with --overwrite.
    let kept = std::fs::read(&small).unwrap();
    let out = run_with(&small, &small, &["--overwrite"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("would replace the sparse map"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&small).unwrap(), kept);
}
