//! `pano-gpu layout`: the mesh and depth files against the library's prediction.

use pano_gpu::WeightSource;
use pano_gpu::Weights;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::models::Network;
use pano_gpu::models::deep3dlayout::Deep3DLayout;

use crate::device::gpu;
use crate::run::{pano_gpu, scratch_dir, succeeded};
use crate::{asset, tiny_weights_of};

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
