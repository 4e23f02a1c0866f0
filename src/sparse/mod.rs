//! Sparse-depth simulators (docs/networks/dpc.md, "Sparse depth patterns"): what a LiDAR or a
//! random subsampling would give from a dense depth map. Deterministic for a seed
//! (`rand`'s StdRng). A sparse map holds depths in metres and 0 where there is none.

pub mod anchor;
pub mod features;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};
use crate::geometry::raycast::Scene;
use crate::io::{DepthMap, RgbImage};

fn valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Each pixel with a depth (finite, above zero) kept with probability `p`. A map from a
/// dataset goes through [`DepthMap::keep_valid`] first, so that its "no depth" markers
/// (1e10 and the like) are not sampled as depths; `feature_points` the same.
pub fn bernoulli(depth: &DepthMap, p: f64, seed: u64) -> DepthMap {
    let mut rng = StdRng::seed_from_u64(seed);
    let metres = depth
        .metres
        .iter()
        .map(|&d| {
            if valid(d) && rng.random_bool(p.clamp(0.0, 1.0)) {
                d
            } else {
                0.0
            }
        })
        .collect();
    DepthMap {
        width: depth.width,
        height: depth.height,
        metres,
    }
}

/// A spinning multi-beam LiDAR head, anywhere in the camera's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarHead {
    /// Number of beams (16..96 in docs/networks/dpc.md; 0 gives no depth at all).
    pub beams: usize,
    /// Vertical aperture in degrees, centred on the head's horizon.
    pub vfov_deg: f32,
    /// Azimuth step between shots, degrees (360° horizontal aperture).
    pub azimuth_step_deg: f32,
    /// Position of the head in the camera frame (metres; Z up, see [`crate::geometry`]).
    pub position: glam::Vec3,
    /// Orientation of the head (degrees): yaw about Z, pitch about X, roll about Y.
    pub yaw_deg: f32,
    /// Pitch of the head about X, degrees ([`LidarHead::yaw_deg`]).
    pub pitch_deg: f32,
    /// Roll of the head about Y, degrees ([`LidarHead::yaw_deg`]).
    pub roll_deg: f32,
    /// Standard deviation of the isotropic 3D noise on each return, metres per axis.
    pub noise_m: f32,
    /// The sensor's range: returns farther than this from the head are lost, metres.
    pub range_m: f32,
}

impl Default for LidarHead {
    /// A VLP-16-like head at the camera centre: 16 beams over 30°, 0.2° steps, level,
    /// no noise.
    fn default() -> Self {
        Self {
            position: glam::Vec3::ZERO,
            beams: 16,
            vfov_deg: 30.0,
            azimuth_step_deg: 0.2,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            noise_m: 0.0,
            range_m: crate::io::DEFAULT_MAX_RANGE,
        }
    }
}

/// The pixel of an equirectangular `width` x `height` image that a ray hits.
fn ray_pixel(d: glam::Vec3, width: usize, height: usize) -> (usize, usize) {
    let [x, y] = crate::geometry::pixel_at(d, width, height);
    let clamp = |v: f32, n: usize| ((v + 0.5).max(0.0) as usize).min(n - 1);
    (clamp(x, width), clamp(y, height))
}

/// When a depth map becomes a mesh for heads away from the camera, triangles the camera
/// sees at less than this angle (degrees) from their plane are depth discontinuities
/// (see [`Scene::from_depth`]); real surfaces that grazing are rare indoors.
pub const SURFACE_MIN_ANGLE_DEG: f32 = 3.0;

/// Where the shots of the heads meet the room.
#[derive(Clone, Copy)]
pub enum Room<'a> {
    /// The camera's own dense depth (heads at the camera centre read it directly;
    /// heads elsewhere cast rays at its surface, see [`SURFACE_MIN_ANGLE_DEG`]).
    Depth(&'a DepthMap),
    /// A triangle mesh in the camera frame, and the size of the sparse map to make.
    Mesh(&'a Scene, [usize; 2]),
}

/// The returns of the heads, registered to the camera's panorama: each shot's ray
/// meets the room, the return (plus isotropic 3D noise) is projected into the camera
/// and kept as its range there; where several land on one pixel the nearest stays.
/// A head away from the camera sees what it really would (occlusions, other sides of
/// furniture), and its points may lie behind what the camera sees at that pixel, as
/// with a real rig.
pub fn lidar(room: Room, heads: &[LidarHead], seed: u64) -> Result<DepthMap> {
    // Heads away from the camera need a surface to cast at: a depth map's own.
    let surface;
    let room = match room {
        Room::Depth(depth) if heads.iter().any(|h| h.position != glam::Vec3::ZERO) => {
            surface = Scene::from_depth(&depth.metres, depth.width, SURFACE_MIN_ANGLE_DEG)?;
            Room::Mesh(&surface, [depth.height, depth.width])
        }
        room => room,
    };
    let [height, width] = match room {
        Room::Depth(depth) => [depth.height, depth.width],
        Room::Mesh(_, size) => size,
    };
    let mut rng = StdRng::seed_from_u64(seed);
    let mut metres = vec![0.0f32; width * height];
    for head in heads {
        let rot = glam::Mat3::from_rotation_z(head.yaw_deg.to_radians())
            * glam::Mat3::from_rotation_x(head.pitch_deg.to_radians())
            * glam::Mat3::from_rotation_y(head.roll_deg.to_radians());
        let shots = (360.0 / head.azimuth_step_deg.max(1e-3)).round() as usize;
        for b in 0..head.beams {
            let t = if head.beams == 1 {
                0.5
            } else {
                b as f32 / (head.beams - 1) as f32
            };
            let elevation = (t - 0.5) * head.vfov_deg.to_radians();
            for s in 0..shots {
                let azimuth = s as f32 * head.azimuth_step_deg.to_radians();
                let local = glam::Vec3::new(
                    elevation.cos() * azimuth.sin(),
                    -elevation.cos() * azimuth.cos(),
                    elevation.sin(),
                );
                let dir = rot * local;
                let hit = match room {
                    Room::Mesh(scene, _) => scene
                        .cast(head.position, dir)
                        .map(|t| head.position + t * dir),
                    // At the camera centre the panorama sees what the head sees.
                    Room::Depth(depth) => {
                        let (x, y) = ray_pixel(dir, width, height);
                        let d = depth.metres[y * width + x];
                        // The pixel centre's ray: it projects back into this pixel.
                        valid(d).then(|| crate::geometry::pixel_ray(x, y, width, height) * d)
                    }
                };
                let Some(mut point) = hit else { continue };
                if head.noise_m > 0.0 {
                    point += head.noise_m
                        * glam::Vec3::from_array(std::array::from_fn(|_| gaussian(&mut rng)));
                }
                let range = point.length();
                if range < 1e-3 || (point - head.position).length() > head.range_m {
                    continue;
                }
                let (x, y) = ray_pixel(point / range, width, height);
                let cell = &mut metres[y * width + x];
                if *cell == 0.0 || range < *cell {
                    *cell = range;
                }
            }
        }
    }
    Ok(DepthMap {
        width,
        height,
        metres,
    })
}

/// A standard normal sample (Box-Muller from two uniforms).
fn gaussian(rng: &mut StdRng) -> f32 {
    let (u1, u2): (f32, f32) = (rng.random_range(f32::EPSILON..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Depth kept at the keypoints of the registered panorama `image` (any size of the same
/// aspect as `depth`: keypoints map to the depth pixel they fall in), as an SfM
/// pipeline would triangulate them. Keypoints on invalid depth give nothing.
pub fn feature_points(
    depth: &DepthMap,
    image: &RgbImage,
    params: &features::FeatureParams,
) -> Result<DepthMap> {
    if depth.width * image.height != image.width * depth.height {
        return Err(Error::Input {
            name: "image".into(),
            message: format!(
                "{}x{} against a {}x{} depth map: feature points need the depth's own panorama (same aspect)",
                image.width, image.height, depth.width, depth.height
            ),
        });
    }
    let points = features::detect(&image.luminance(), image.width, image.height, params);
    let mut metres = vec![0.0f32; depth.metres.len()];
    let (sx, sy) = (
        depth.width as f32 / image.width as f32,
        depth.height as f32 / image.height as f32,
    );
    for p in points {
        let x = (((p.x + 0.5) * sx) as usize).min(depth.width - 1);
        let y = (((p.y + 0.5) * sy).max(0.0) as usize).min(depth.height - 1);
        let i = y * depth.width + x;
        if valid(depth.metres[i]) {
            metres[i] = depth.metres[i];
        }
    }
    Ok(DepthMap {
        width: depth.width,
        height: depth.height,
        metres,
    })
}

/// Fraction of pixels with a sample.
pub fn coverage(sparse: &DepthMap) -> f64 {
    sparse.metres.iter().filter(|&&d| d > 0.0).count() as f64 / sparse.metres.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::TriangleMesh;
    use crate::geometry::pixel_ray;

    /// A room-like depth: 3 m walls, floor and ceiling 1.5 m away vertically.
    fn room(width: usize, height: usize) -> DepthMap {
        let mut metres = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let r = pixel_ray(x, y, width, height);
                let horizontal = (r.x * r.x + r.y * r.y).sqrt().max(1e-6);
                let to_wall = 3.0 / horizontal;
                let to_plane = 1.5 / r.z.abs().max(1e-6);
                metres.push(to_wall.min(to_plane));
            }
        }
        DepthMap {
            width,
            height,
            metres,
        }
    }

    #[test]
    fn bernoulli_keeps_the_asked_fraction_deterministically() {
        let depth = room(512, 256);
        for p in [0.2468, 0.0617, 0.0197] {
            let s = bernoulli(&depth, p, 7);
            let n = depth.metres.len() as f64;
            // Five standard deviations of a binomial count.
            let tolerance = 5.0 * (p * (1.0 - p) / n).sqrt();
            assert!(
                (coverage(&s) - p).abs() < tolerance,
                "p {p}: coverage {}",
                coverage(&s)
            );
            assert!(
                s.metres
                    .iter()
                    .zip(&depth.metres)
                    .all(|(&a, &b)| a == 0.0 || a == b)
            );
            assert_eq!(
                s.metres,
                bernoulli(&depth, p, 7).metres,
                "same seed, same samples"
            );
        }
        assert_ne!(
            bernoulli(&depth, 0.1, 1).metres,
            bernoulli(&depth, 0.1, 2).metres
        );
    }

    #[test]
    fn lidar_beams_read_the_depth_along_their_rays() {
        let depth = room(1024, 512);
        let head = LidarHead::default();
        let s = lidar(Room::Depth(&depth), &[head], 3).unwrap();
        let c16 = coverage(&s);
        // 16 beams over 30 degrees at 0.2 degree steps: 16 rows of about 1024 columns.
        assert!((0.02..0.04).contains(&c16), "coverage {c16}");
        assert!(
            s.metres
                .iter()
                .zip(&depth.metres)
                .all(|(&a, &b)| a == 0.0 || (a - b).abs() <= 1e-6 * b),
            "noise-free returns are the depth at their pixel"
        );
        // Samples lie within the vertical aperture: rows near the horizon only.
        let rows: Vec<usize> = (0..512)
            .filter(|y| s.metres[y * 1024..(y + 1) * 1024].iter().any(|&d| d > 0.0))
            .collect();
        assert!(
            rows.iter()
                .all(|&y| (y as f32 - 255.5).abs() < 512.0 * 15.5 / 180.0)
        );
        let more = lidar(
            Room::Depth(&depth),
            &[LidarHead {
                beams: 96,
                vfov_deg: 40.0,
                ..head
            }],
            3,
        )
        .unwrap();
        assert!(coverage(&more) > 4.0 * c16);
        assert_eq!(
            coverage(&lidar(Room::Depth(&depth), &[LidarHead { beams: 0, ..head }], 3).unwrap()),
            0.0
        );
        let tilted = lidar(
            Room::Depth(&depth),
            &[LidarHead {
                pitch_deg: 30.0,
                ..head
            }],
            3,
        )
        .unwrap();
        assert_ne!(tilted.metres, s.metres);
    }

    /// The box a `room` depth map would be, as a mesh: walls 3 m out (a square
    /// approximating the round room is enough for the offset tests), floor and ceiling.
    fn box_room() -> TriangleMesh {
        TriangleMesh::cuboid([-3.0, -3.0, -1.5], [3.0, 3.0, 1.5])
    }

    /// Distance from `p` to the surface of `box_room`.
    fn off_box(p: glam::Vec3) -> f32 {
        let d = glam::Vec3::new(3.0, 3.0, 1.5) - p.abs();
        d.min_element().abs()
    }

    #[test]
    fn offset_heads_see_the_mesh_from_where_they_are() {
        let scene = Scene::from_mesh(&box_room()).unwrap();
        let (w, h) = (1024, 512);
        let head = LidarHead {
            position: glam::Vec3::new(1.0, -0.5, 0.4),
            pitch_deg: 20.0,
            ..LidarHead::default()
        };
        let s = lidar(Room::Mesh(&scene, [h, w]), &[head], 1).unwrap();
        let mut n = 0;
        for (i, &r) in s.metres.iter().enumerate() {
            if r > 0.0 {
                // Back-projected from the camera, every return lies on the box; the
                // pixel quantises the direction (0.35 degrees: 2 cm at 3.5 m).
                let p = pixel_ray(i % w, i / w, w, h) * r;
                assert!(
                    off_box(p) < 0.03,
                    "pixel {i}: {p} is off the box by {}",
                    off_box(p)
                );
                n += 1;
            }
        }
        assert!(n > 8000, "{n} returns");
        // The same head at the camera centre lands elsewhere: the offset matters.
        let centred = LidarHead {
            position: glam::Vec3::ZERO,
            ..head
        };
        let c = lidar(Room::Mesh(&scene, [h, w]), &[centred], 1).unwrap();
        assert_ne!(c.metres, s.metres);
        // A dense depth map of the room gives the same returns through its surface.
        let depth = DepthMap::of_scene(&scene, w, h);
        let d = lidar(Room::Depth(&depth), &[head], 1).unwrap();
        let both = s
            .metres
            .iter()
            .zip(&d.metres)
            .filter(|(a, b)| **a > 0.0 && **b > 0.0);
        let (mut agree, mut total) = (0, 0);
        for (a, b) in both {
            total += 1;
            agree += usize::from((a - b).abs() < 0.02 * a);
        }
        assert!(
            total > n / 2 && agree as f32 > 0.95 * total as f32,
            "{agree} of {total}"
        );
    }

    #[test]
    fn returns_beyond_the_heads_range_are_lost() {
        let depth = room(1024, 512);
        let head = LidarHead::default();
        let all = lidar(Room::Depth(&depth), &[head], 3).unwrap();
        let near = lidar(
            Room::Depth(&depth),
            &[LidarHead {
                range_m: 3.02,
                ..head
            }],
            3,
        )
        .unwrap();
        let kept = near.metres.iter().filter(|&&d| d > 0.0).count();
        assert!(kept > 0 && near.metres.iter().all(|&d| d <= 3.02));
        assert!(
            coverage(&near) < 0.5 * coverage(&all),
            "{kept} returns kept"
        );
        assert!(
            near.metres
                .iter()
                .zip(&all.metres)
                .all(|(&n, &a)| n == 0.0 || n == a),
            "the returns within range are those of an unlimited head"
        );
    }

    #[test]
    fn noise_moves_returns_by_about_its_sigma() {
        let scene = Scene::from_mesh(&box_room()).unwrap();
        let head = LidarHead::default();
        let size = [512, 1024];
        let clean = lidar(Room::Mesh(&scene, size), &[head], 5).unwrap();
        let sigma = 0.02;
        let noisy_head = LidarHead {
            noise_m: sigma,
            ..head
        };
        let noisy = lidar(Room::Mesh(&scene, size), &[noisy_head], 5).unwrap();
        assert_eq!(
            noisy.metres,
            lidar(Room::Mesh(&scene, size), &[noisy_head], 5)
                .unwrap()
                .metres
        );
        // The returns stay near the box: 3D noise of sigma per axis.
        let mut off = Vec::new();
        for (i, &r) in noisy.metres.iter().enumerate() {
            if r > 0.0 {
                off.push(off_box(
                    pixel_ray(i % size[1], i / size[1], size[1], size[0]) * r,
                ));
            }
        }
        let mean = off.iter().sum::<f32>() / off.len() as f32;
        // Mean |N(0, sigma)| along the wall normal is 0.8 sigma; quantisation adds a little.
        assert!(
            (0.5 * sigma..1.5 * sigma).contains(&mean),
            "mean distance {mean}"
        );
        assert_ne!(clean.metres, noisy.metres);
    }

    #[test]
    fn feature_points_keep_depth_at_keypoints_only() {
        let (w, h) = (512, 256);
        let depth = room(w, h);
        // A panorama with a few blobs on a textureless wall.
        let mut img = image::Rgb32FImage::from_pixel(w as u32, h as u32, image::Rgb([0.5; 3]));
        for (cx, cy) in [(100.0, 80.0), (300.0, 120.0), (420.0, 200.0)] {
            for (x, y, p) in img.enumerate_pixels_mut() {
                let r2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                let v = 0.5 + 0.4 * (-r2 / 32.0).exp();
                p.0 = [p.0[0].max(v); 3];
            }
        }
        let rgb = RgbImage::from_pixels(img);
        let params = features::FeatureParams::default();
        let s = feature_points(&depth, &rgb, &params).unwrap();
        let kept: Vec<usize> = (0..w * h).filter(|&i| s.metres[i] > 0.0).collect();
        assert!((3..=6).contains(&kept.len()), "{} samples", kept.len());
        assert!(kept.iter().all(|&i| s.metres[i] == depth.metres[i]));
        let half = DepthMap {
            width: w / 2,
            height: h / 2,
            metres: vec![2.0; w * h / 4],
        };
        // A depth map of half the size takes the keypoints at half the coordinates.
        assert_eq!(
            coverage(&feature_points(&half, &rgb, &params).unwrap()) * (w * h / 4) as f64,
            kept.len() as f64
        );
        let other = DepthMap {
            width: w,
            height: w,
            metres: vec![2.0; w * w],
        };
        assert!(feature_points(&other, &rgb, &params).is_err());
    }
}
