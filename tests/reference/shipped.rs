//! The shipped default network (weights/slicenet_synth_256x512.safetensors, trained by
//! weights/train/) on the shipped example panorama, which `pano-gpu synth` made: its
//! depth against the scene's ground truth, regenerated here from the scene's seed.

use std::path::Path;

use pano_gpu::io::RgbImage;
use pano_gpu::models::slicenet::SliceNet;
use pano_gpu::synth;

use crate::device::gpu;

#[test]
fn the_default_network_predicts_the_example_room() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let example = root.join("examples/synthetic_room.png");
    let scene = synth::generate(synth::scene_seed(2026, 3), [256, 512]).unwrap();
    let image = image::open(&example).unwrap().to_rgb8();
    assert!(
        image.into_raw() == scene.rgb,
        "the example is scene 3 of --seed 2026"
    );

    let net = SliceNet::load(
        gpu(),
        &root.join("weights/slicenet_synth_256x512.safetensors"),
    )
    .unwrap();
    assert_eq!(net.size(), [256, 512]);
    let rgb = RgbImage::read(&example).unwrap().to_tensor([256, 512]);
    let depth = net.predict(&rgb).unwrap();
    let truth = &scene.depth.metres;
    let n = truth.len() as f32;
    let mae = depth
        .data
        .iter()
        .zip(truth)
        .map(|(p, t)| (p - t).abs())
        .sum::<f32>()
        / n;
    let delta1 = depth
        .data
        .iter()
        .zip(truth)
        .filter(|&(p, t)| (p / t).max(t / p) < 1.25)
        .count() as f32
        / n;
    // Measured 0.120 m and 0.980 (weights/slicenet_synth_256x512.md); the training
    // set's mean depth map scores 0.56 m MAE on the held-out rooms.
    assert!(mae < 0.2 && delta1 > 0.95, "MAE {mae} m, delta1 {delta1}");
}
