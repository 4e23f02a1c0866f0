//! The shipped default networks (weights/slicenet_synth_256x512.safetensors,
//! weights/dpc_synth_256x512.safetensors and weights/layout_synth_256x512.safetensors,
//! trained by weights/train/) on the shipped example panorama, which `pano-gpu synth`
//! made: their depth and room mesh against the scene's ground truth, regenerated here
//! from the scene's seed.

use std::path::Path;

use pano_gpu::HostTensor;
use pano_gpu::geometry::fit::fit_to_depth;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::metrics::layout::{LayoutParams, layout_metrics};
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::dpc::Dpc;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::sparse::anchor::anchor;
use pano_gpu::sparse::{LidarHead, Room, lidar};
use pano_gpu::synth;
use pano_gpu::{WeightSource, Weights};

use crate::device::gpu;

/// The example panorama and its scene, checked to be the same.
fn example_scene() -> (std::path::PathBuf, synth::Sample) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let example = root.join("examples/synthetic_room.png");
    let scene = synth::generate(synth::scene_seed(2026, 3), [256, 512]).unwrap();
    let image = image::open(&example).unwrap().to_rgb8();
    assert!(
        image.into_raw() == scene.rgb,
        "the example is scene 3 of --seed 2026"
    );
    (example, scene)
}

/// MAE (m) and delta1 of `pred` over the pixels where `truth` has a range (none
/// through windows).
fn depth_scores(pred: &[f32], truth: &[f32]) -> (f32, f32) {
    let pairs: Vec<(f32, f32)> = pred
        .iter()
        .zip(truth)
        .filter(|&(_, &t)| t > 0.0)
        .map(|(&p, &t)| (p, t))
        .collect();
    let n = pairs.len() as f32;
    let mae = pairs.iter().map(|(p, t)| (p - t).abs()).sum::<f32>() / n;
    let delta1 = pairs
        .iter()
        .filter(|&(p, t)| (p / t).max(t / p) < 1.25)
        .count() as f32
        / n;
    (mae, delta1)
}

#[test]
fn the_default_network_predicts_the_example_room() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (example, scene) = example_scene();

    let net = SliceNet::load(
        gpu(),
        &root.join("weights/slicenet_synth_256x512.safetensors"),
    )
    .unwrap();
    assert_eq!(net.size(), [256, 512]);
    let rgb = RgbImage::read(&example).unwrap().to_tensor([256, 512]);
    let depth = net.predict(&rgb).unwrap();
    let (mae, delta1) = depth_scores(&depth.data, &scene.depth.metres);
    // Measured 0.116 m and 0.971 (weights/slicenet_synth_256x512.md); the fixed box
    // (`eval depth --box 4x4x2.6`) scores 0.525 m and 0.458 on this room.
    assert!(mae < 0.15 && delta1 > 0.945, "MAE {mae} m, delta1 {delta1}");
}

#[test]
fn the_default_dpc_completes_the_example_room_from_a_lidar() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (example, scene) = example_scene();
    let net = Dpc::load(gpu(), &root.join("weights/dpc_synth_256x512.safetensors")).unwrap();
    let size = [256, 512];
    let rgb = RgbImage::read(&example).unwrap().to_tensor(size);
    // As the README's first command: `simulate --lidar beams=32,vfov=30,step=0.2,noise=0.01`.
    let head = LidarHead {
        beams: 32,
        noise_m: 0.01,
        ..LidarHead::default()
    };
    let beams = lidar(Room::Depth(&scene.depth), &[head], 0).unwrap();
    let sparse = beams
        .to_sparse_tensor(Path::new("lidar"), size, pano_gpu::io::DEFAULT_MAX_RANGE)
        .unwrap();
    let completed = net.predict(&rgb, &sparse).unwrap();
    let predicted = net
        .predict(&rgb, &HostTensor::zeros(&[1, 1, size[0], size[1]]))
        .unwrap();
    let (mae, delta1) = depth_scores(&completed.data, &scene.depth.metres);
    let (mae_alone, delta1_alone) = depth_scores(&predicted.data, &scene.depth.metres);
    // Measured 0.133 m and 0.951 with the LiDAR, 0.170 m and 0.927 without
    // (weights/dpc_synth_256x512.md); SliceNet 0.116 m and 0.971.
    assert!(
        mae < 0.2 && delta1 > 0.92 && mae < mae_alone,
        "MAE {mae} m, delta1 {delta1} with the LiDAR; {mae_alone} m, {delta1_alone} without"
    );
    // `complete`'s default: anchored to the beams. Measured 0.087 m and 0.965.
    let anchored = anchor(
        &DepthMap::from_tensor(&completed),
        &DepthMap::from_tensor(&sparse),
    )
    .unwrap();
    let (mae_anchored, delta1_anchored) = depth_scores(&anchored.metres, &scene.depth.metres);
    assert!(
        mae_anchored < 0.15 && delta1_anchored > 0.95 && mae_anchored < mae,
        "anchored: MAE {mae_anchored} m, delta1 {delta1_anchored}"
    );
}

#[test]
fn the_default_layout_network_meshes_the_example_room() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (example, scene) = example_scene();
    let w = Weights::load(&root.join("weights/layout_synth_256x512.safetensors")).unwrap();
    let config = Deep3DLayout::config_of(&w).unwrap();
    assert_eq!((config.size, config.level), ([256, 512], 3));
    let size = config.size;
    let net = Deep3DLayout::new(gpu(), &WeightSource::file(&w), &config, Tilt::default()).unwrap();
    let rgb = RgbImage::read(&example).unwrap().to_tensor(size);
    let mesh = net.predict(&rgb).unwrap();
    let metrics = layout_metrics(&mesh, &scene.layout, &LayoutParams::default()).unwrap();
    let get = |name: &str| metrics.iter().find(|(n, _)| n == name).unwrap().1;
    let (iou3d, fscore) = (get("iou3d"), get("fscore_0.5"));
    // Measured 0.850 and 0.994 on this room (weights/layout_synth_256x512.md); the
    // fixed box (`eval layout --box 4x4x2.6`) scores 0.540 and 0.733.
    assert!(
        iou3d > 0.81 && fscore > 0.96,
        "3D IoU {iou3d}, F-score@0.5 {fscore}"
    );

    // The README's command: the mesh fitted to the default SliceNet's depth.
    let slicenet = SliceNet::load(
        gpu(),
        &root.join("weights/slicenet_synth_256x512.safetensors"),
    )
    .unwrap();
    let depth = DepthMap::from_tensor(&slicenet.predict(&rgb).unwrap());
    let fitted = fit_to_depth(&mesh, &depth.metres, depth.width).unwrap();
    let metrics = layout_metrics(&fitted, &scene.layout, &LayoutParams::default()).unwrap();
    let get = |name: &str| metrics.iter().find(|(n, _)| n == name).unwrap().1;
    let (fitted_iou3d, fitted_fscore) = (get("iou3d"), get("fscore_0.5"));
    // Measured 0.791 and 0.959 (Chamfer 0.093 m² against the network's 0.043): below
    // the network's here, where SliceNet puts the far walls about 5% too far and a deep
    // bulkhead's edge passes for one wall's top (the layout's model card).
    assert!(
        fitted_iou3d > 0.75 && fitted_fscore > 0.90,
        "fitted: 3D IoU {fitted_iou3d}, F-score@0.5 {fitted_fscore}"
    );
}
