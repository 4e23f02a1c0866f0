//! Gravity alignment: the rotation kernel against the formula it implements, a tilted
//! camera in a box room levelled back to the level camera's view, and the networks'
//! graphs for a tilted camera against levelling, the level network and unlevelling.

use glam::Vec3;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::geometry::pixel_ray;
use pano_gpu::geometry::raycast::Scene;
use pano_gpu::layers::encoder::Encoder;
use pano_gpu::layers::resnet::ResNetConfig;
use pano_gpu::models::Network;
use pano_gpu::models::deep3dlayout::Deep3DLayout;
use pano_gpu::models::dpc::Dpc;
use pano_gpu::{HostTensor, WeightSource};

use crate::common::{gpu, random, run_graph};

/// `map` `[1, C, H, W]` under the rotation `rows` (`Tilt::levelling`, `unlevelling`).
fn rotated(map: &HostTensor, rows: [[f32; 3]; 3], nearest: bool) -> HostTensor {
    run_graph(&[("map", map)], |g, x| {
        g.rotate_equirect("rotated", x[0], rows, nearest).unwrap()
    })
}

/// A smooth function of direction, sampled on a `w` x `h` panorama.
fn field(w: usize, h: usize, f: impl Fn(Vec3) -> f32) -> HostTensor {
    let data = (0..w * h)
        .map(|i| f(pixel_ray(i % w, i / w, w, h)))
        .collect();
    HostTensor::new(&[1, 1, h, w], data)
}

#[test]
fn levelling_samples_the_camera_map_along_the_rotated_rays() {
    let (w, h) = (128, 64);
    let f = |d: Vec3| 1.0 + 0.5 * d.x - 0.3 * d.y + 0.4 * d.z * d.z;
    let tilt = Tilt {
        roll_deg: 12.0,
        pitch_deg: -20.0,
    };
    let camera = field(w, h, f);
    let level = rotated(&camera, tilt.levelling(), false);
    // Level ray r looks along R^T r in the camera: the camera's map there is f(R^T r).
    let r = tilt.rotation();
    let want = field(w, h, |d| f(r.transpose() * d));
    let worst = level
        .data
        .iter()
        .zip(&want.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    // Bilinear interpolation of a field with curvature ~1 at a 2.8-degree pixel pitch.
    assert!(worst < 4e-3, "worst {worst}");
    // And back: the round trip returns the camera's map.
    let back = rotated(&level, tilt.unlevelling(), false);
    let worst = back
        .data
        .iter()
        .zip(&camera.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 8e-3, "round trip worst {worst}");
    // No tilt: the map itself, up to the trigonometry's rounding.
    let same = rotated(&camera, Tilt::default().levelling(), false);
    let worst = same
        .data
        .iter()
        .zip(&camera.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "identity worst {worst}");
}

#[test]
fn a_tilted_camera_in_a_box_room_levels_to_the_level_view() {
    let room =
        Scene::from_mesh(&TriangleMesh::cuboid([-2.0, -3.0, -1.5], [4.0, 1.0, 1.0])).unwrap();
    let (w, h) = (256, 128);
    let tilt = Tilt {
        roll_deg: -8.0,
        pitch_deg: 15.0,
    };
    let r = tilt.rotation();
    // The tilted camera's ray d points along R d in the room (the gravity frame).
    let seen = |rot: glam::Mat3| -> HostTensor {
        let data = (0..w * h)
            .map(|i| {
                room.cast(Vec3::ZERO, rot * pixel_ray(i % w, i / w, w, h))
                    .unwrap()
            })
            .collect();
        HostTensor::new(&[1, 1, h, w], data)
    };
    let tilted = seen(r);
    let level = seen(glam::Mat3::IDENTITY);
    let levelled = rotated(&tilted, tilt.levelling(), true);
    let close = levelled
        .data
        .iter()
        .zip(&level.data)
        .filter(|(a, b)| (*a - *b).abs() < 0.05 * *b)
        .count();
    // Nearest resampling: all but pixels next to the room's edges agree.
    assert!(close as f32 > 0.97 * (w * h) as f32, "{close} of {}", w * h);
    // Without levelling, far fewer agree: the test sees the tilt.
    let unlevelled = tilted
        .data
        .iter()
        .zip(&level.data)
        .filter(|(a, b)| (*a - *b).abs() < 0.05 * *b)
        .count();
    assert!(unlevelled < close * 3 / 4, "{unlevelled} vs {close}");
}

/// For a tilted camera the networks level their inputs and return their outputs to the
/// camera's frame inside their graphs: DPC's depth is the level network's depth of the
/// levelled RGB and sparse depth, unlevelled (the same kernels on the same values: bit
/// for bit); Deep3DLayout's vertices are the level network's rotated by R^T.
#[test]
fn networks_for_a_tilted_camera_level_inside_their_graphs() {
    // DPC's smallest size (its compression needs two rows at the last level), narrowed
    // as the tests' tiny networks are: the wiring is what is tested.
    let size = [256, 512];
    let [h, w] = size;
    let tilt = Tilt {
        roll_deg: 7.0,
        pitch_deg: -12.0,
    };
    let rgb: Vec<f32> = random(3, 3 * h * w).iter().map(|v| v.abs()).collect();
    let rgb = HostTensor::new(&[1, 3, h, w], rgb);
    let sparse: Vec<f32> = random(4, h * w)
        .iter()
        .map(|v| if v.abs() < 0.05 { 2.0 + v } else { 0.0 })
        .collect();
    let sparse = HostTensor::new(&[1, 1, h, w], sparse);
    let source = WeightSource::random(5);

    let mut config = Dpc::published(size).unwrap();
    (config.base, config.ff) = (8, 64);
    let tilted = Dpc::new(gpu(), &source, &config, tilt).unwrap();
    let level = Dpc::new(gpu(), &source, &config, Tilt::default()).unwrap();
    let got = tilted.predict(&rgb, &sparse).unwrap();
    let depth = level
        .predict(
            &rotated(&rgb, tilt.levelling(), false),
            &rotated(&sparse, tilt.levelling(), true),
        )
        .unwrap()
        .reshaped(&[1, 1, h, w]);
    let want = rotated(&depth, tilt.unlevelling(), true);
    assert_eq!(got.data, want.data);
    let untilted = level.predict(&rgb, &sparse).unwrap();
    assert_ne!(got.data, untilted.data, "the tilt changes the depth");

    let mut config = Deep3DLayout::published(size).unwrap();
    config.encoder = Encoder::ResNet(ResNetConfig {
        base: 8,
        ..ResNetConfig::RESNET18
    });
    (config.hidden, config.ff, config.level) = (16, 64, 2);
    let tilted = Deep3DLayout::new(gpu(), &source, &config, tilt).unwrap();
    let level = Deep3DLayout::new(gpu(), &source, &config, Tilt::default()).unwrap();
    let got = tilted.predict(&rgb).unwrap();
    let want = level
        .predict(&rotated(&rgb, tilt.levelling(), false))
        .unwrap();
    let r_t = tilt.rotation().transpose();
    let worst = got
        .verts
        .iter()
        .zip(&want.verts)
        .map(|(&a, &b)| (Vec3::from(a) - r_t * Vec3::from(b)).length())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "worst vertex {worst}");
    assert_eq!(got.faces, want.faces);
}
