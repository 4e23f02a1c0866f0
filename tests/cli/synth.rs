//! `pano-gpu synth`: the scenes the library generates, existing ones kept.

use pano_gpu::io::DepthMap;

use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;

#[test]
fn synth_writes_the_scenes_the_library_generates_and_keeps_existing_ones() {
    use pano_gpu::synth;
    let scratch = scratch_dir("synth");
    let dir = scratch.path();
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
        let [png, exr, obj, json] = synth::paths(dir, &stem);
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
