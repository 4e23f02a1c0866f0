//! Gravity alignment: the rotation kernel against the formula it implements, and a
//! tilted camera in a box room levelled back to the level camera's view.

use glam::Vec3;
use pano_gpu::HostTensor;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::geometry::pixel_ray;
use pano_gpu::geometry::raycast::Scene;
use pano_gpu::io::mesh::TriangleMesh;

use crate::common::gpu;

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
    let level = tilt.level(gpu(), &camera, false).unwrap();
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
    let back = tilt.unlevel(gpu(), &level, false).unwrap();
    let worst = back
        .data
        .iter()
        .zip(&camera.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 8e-3, "round trip worst {worst}");
    // No tilt: the map itself, up to the trigonometry's rounding.
    let same = Tilt::default().level(gpu(), &camera, false).unwrap();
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
    let levelled = tilt.level(gpu(), &tilted, true).unwrap();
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
    // A levelled mesh vertex goes back to the camera frame by R^T.
    let v = [1.0, 2.0, 0.5];
    let back = r * Vec3::from(tilt.to_camera(v));
    assert!((back - Vec3::from(v)).length() < 1e-5);
}
