//! `pano-gpu layout`: the mesh and depth files against the library's prediction, and
//! the mesh fitted to depth against the library's fit.

use pano_gpu::WeightSource;
use pano_gpu::Weights;
use pano_gpu::geometry::fit::fit_to_depth;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::io::{DepthMap, RgbImage};
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::slicenet::SliceNet;

use crate::device::gpu;
use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;
use crate::{asset, tiny_weights_of};

/// `pano-gpu layout` on `input` (a panorama or a folder) with the tiny dump's weights
/// at 128x256, level 2, and `extra` arguments.
fn layout_on(input: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let weights = tiny_weights_of("deep3dlayout_tiny");
    let mut args = vec![
        "layout",
        input.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
        "--config",
        "128x256:2",
    ];
    args.extend_from_slice(extra);
    pano_gpu(&args)
}

/// [`layout_on`] the apartment panorama.
fn layout(extra: &[&str]) -> std::process::Output {
    layout_on(&asset("pano3dlayout_apartment1.jpg"), extra)
}

/// The mesh the library predicts for what [`layout`] runs.
fn library_mesh() -> TriangleMesh {
    let w = Weights::load(&tiny_weights_of("deep3dlayout_tiny")).unwrap();
    let mut config = Deep3DLayout::config_of(&w).unwrap();
    (config.size, config.level) = ([128, 256], 2);
    let net = Deep3DLayout::new(gpu(), &WeightSource::file(&w), &config, Tilt::default()).unwrap();
    let rgb = RgbImage::read(&asset("pano3dlayout_apartment1.jpg")).unwrap();
    net.predict(&rgb.to_tensor([128, 256])).unwrap()
}

/// The vertices of an OBJ file, in order.
fn obj_verts(text: &str) -> Vec<[f32; 3]> {
    text.lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let c: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [c[0], c[1], c[2]]
        })
        .collect()
}

#[test]
fn layout_writes_the_mesh_the_library_predicts() {
    require_shared!();
    let scratch = scratch_dir("layout");
    let dir = scratch.path();
    let image = asset("pano3dlayout_apartment1.jpg");
    let (obj, ply) = (dir.join("room.obj"), dir.join("room.ply"));
    let out = layout(&["-o", obj.to_str().unwrap(), "-o", ply.to_str().unwrap()]);
    succeeded(&out);
    let want = library_mesh();
    assert_eq!(want.closedness_problem(), None);
    let text = std::fs::read_to_string(&obj).unwrap();
    let verts = obj_verts(&text);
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
    let [x, y, z] = want.verts[0];
    assert_eq!(obj_verts(&text)[0], [x, z, y], "y-up swaps Y and Z");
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
}

/// `--depth` and `--depth-weights` write the library's mesh fitted to that depth; bad
/// depth input is refused with the problem named.
#[test]
fn layout_fits_the_mesh_to_the_depth_it_is_given() {
    require_shared!();
    let scratch = scratch_dir("layout_fit");
    let dir = scratch.path();
    let mesh = library_mesh();
    let rgb = RgbImage::read(&asset("pano3dlayout_apartment1.jpg")).unwrap();
    let read_verts = |path: &std::path::Path| obj_verts(&std::fs::read_to_string(path).unwrap());

    // A given map: a 5 x 3 x 2.7 m room's depth.
    let room = TriangleMesh::cuboid([-2.0, -1.0, -1.6], [3.0, 2.0, 1.1]);
    let depth = DepthMap::of_scene(
        &pano_gpu::geometry::raycast::Scene::from_mesh(&room).unwrap(),
        256,
        128,
    );
    let depth_file = dir.join("room_depth.exr");
    depth.write_exr(&depth_file).unwrap();
    let obj = dir.join("fitted.obj");
    succeeded(&layout(&[
        "--depth",
        depth_file.to_str().unwrap(),
        "-o",
        obj.to_str().unwrap(),
    ]));
    let want = fit_to_depth(&mesh, &depth.metres, depth.width).unwrap();
    assert_ne!(want.verts, mesh.verts, "the fit moves the mesh");
    assert_eq!(read_verts(&obj), want.verts);

    // A folder of maps with --out-dir, each named like its image: `scan.1.jpg` takes
    // `scan.1.exr`, not the decoy `scan.exr` (a square map, which would be refused).
    let (images, maps, out) = (dir.join("images"), dir.join("maps"), dir.join("out"));
    for d in [&images, &maps] {
        std::fs::create_dir_all(d).unwrap();
    }
    std::os::unix::fs::symlink(
        asset("pano3dlayout_apartment1.jpg"),
        images.join("scan.1.jpg"),
    )
    .unwrap();
    std::fs::copy(&depth_file, maps.join("scan.1.exr")).unwrap();
    let square_file = dir.join("square.exr");
    DepthMap {
        width: 128,
        height: 128,
        metres: vec![2.0; 128 * 128],
    }
    .write_exr(&square_file)
    .unwrap();
    std::fs::copy(&square_file, maps.join("scan.exr")).unwrap();
    succeeded(&layout_on(
        &images,
        &[
            "--depth",
            maps.to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
            "-o",
            ".obj",
        ],
    ));
    assert_eq!(read_verts(&out.join("scan.1.obj")), want.verts);

    // Depth predicted by SliceNet weights (the shipped ones: a random network's depth
    // shows no ceiling to fit to).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let slicenet_weights = root.join("weights/slicenet_synth_256x512.safetensors");
    let obj = dir.join("fitted_slicenet.obj");
    succeeded(&layout(&[
        "--depth-weights",
        slicenet_weights.to_str().unwrap(),
        "-o",
        obj.to_str().unwrap(),
    ]));
    let sw = Weights::load(&slicenet_weights).unwrap();
    let slicenet = SliceNet::new(
        gpu(),
        &WeightSource::file(&sw),
        &SliceNet::config_of(&sw).unwrap(),
        Tilt::default(),
    )
    .unwrap();
    let predicted =
        DepthMap::from_tensor(&slicenet.predict(&rgb.to_tensor(slicenet.size())).unwrap());
    let want = fit_to_depth(&mesh, &predicted.metres, predicted.width).unwrap();
    assert_eq!(read_verts(&obj), want.verts);

    // Refused, each with its reason, and nothing written.
    let refused = dir.join("refused.obj");
    let missing = dir.join("missing.exr");
    let layout_weights = root.join("weights/layout_synth_256x512.safetensors");
    let depth_bytes = std::fs::read(&depth_file).unwrap();
    for (args, reason) in [
        (
            vec!["--depth", square_file.to_str().unwrap()],
            "not an equirectangular 2:1",
        ),
        (vec!["--depth", missing.to_str().unwrap()], "missing.exr"),
        (
            vec!["--depth", depth_file.to_str().unwrap(), "--roll", "5"],
            "needs a level camera",
        ),
        (
            vec![
                "--depth",
                depth_file.to_str().unwrap(),
                "-o",
                depth_file.to_str().unwrap(),
                "--overwrite",
            ],
            "would replace the depth map",
        ),
        (
            vec!["--depth-weights", layout_weights.to_str().unwrap()],
            "weights of Deep3DLayout, not SliceNet",
        ),
    ] {
        let mut args = args;
        args.extend(["-o", refused.to_str().unwrap()]);
        let out = layout(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(reason),
            "{args:?}: {stderr}"
        );
        assert!(!refused.exists(), "{args:?} wrote {}", refused.display());
    }
    assert_eq!(
        std::fs::read(&depth_file).unwrap(),
        depth_bytes,
        "the depth map is kept"
    );
}
