//! `pano-gpu simulate`: sparse sensors on real depth maps and meshes.

use pano_gpu::io::{DepthMap, PngDepth};

use crate::asset;
use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;

#[test]
fn simulate_samples_a_real_depth_map() {
    require_shared!();
    let scratch = scratch_dir("simulate");
    let dir = scratch.path();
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
}

#[test]
fn simulate_casts_offset_heads_at_a_mesh_and_keeps_feature_points() {
    require_shared!();
    let scratch = scratch_dir("simulate-mesh");
    let dir = scratch.path();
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
}
