//! Sparse-depth simulators (dpc.md, "Sparse depth patterns"): what a LiDAR or a
//! random subsampling would give from a dense depth map. Deterministic for a seed
//! (`rand`'s StdRng). A sparse map holds depths in metres and 0 where there is none.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::io::DepthMap;

fn valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Each valid pixel kept with probability `p`.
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

/// A spinning multi-beam LiDAR head at the camera centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarHead {
    /// Number of beams (16..96 in dpc.md; 0 gives no depth at all).
    pub beams: usize,
    /// Vertical aperture in degrees, centred on the head's horizon.
    pub vfov_deg: f32,
    /// Azimuth step between shots, degrees (360° horizontal aperture).
    pub azimuth_step_deg: f32,
    /// Orientation of the head (degrees): yaw about Z, pitch about X, roll about Y.
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub roll_deg: f32,
    /// Standard deviation of the range noise, metres.
    pub noise_m: f32,
}

impl Default for LidarHead {
    /// A VLP-16-like head: 16 beams over 30°, 0.2° steps, level, no noise.
    fn default() -> Self {
        Self {
            beams: 16,
            vfov_deg: 30.0,
            azimuth_step_deg: 0.2,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            noise_m: 0.0,
        }
    }
}

/// The pixel of an equirectangular `width` x `height` image that a unit ray hits
/// (the inverse of [`crate::geometry::pixel_ray`]).
fn ray_pixel(d: glam::Vec3, width: usize, height: usize) -> (usize, usize) {
    // Inverse of `pixel_ray`: lon = atan2(x, -y), lat = asin(z).
    let lon = d.x.atan2(-d.y);
    let lat = d.z.clamp(-1.0, 1.0).asin();
    let u = (lon / std::f32::consts::PI + 1.0) * 0.5;
    let v = 0.5 - lat / std::f32::consts::PI;
    let x = ((u * width as f32) as usize).min(width - 1);
    let y = ((v * height as f32) as usize).min(height - 1);
    (x, y)
}

/// The returns of the heads: each shot's ray reads the dense depth where it meets the
/// image (the heads sit at the camera centre, so the panorama sees what they see),
/// with Gaussian range noise. Shots that land on the same pixel keep the last.
pub fn lidar(depth: &DepthMap, heads: &[LidarHead], seed: u64) -> DepthMap {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut metres = vec![0.0f32; depth.metres.len()];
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
                let (x, y) = ray_pixel(rot * local, depth.width, depth.height);
                let i = y * depth.width + x;
                let d = depth.metres[i];
                if valid(d) {
                    let noise: f32 = if head.noise_m > 0.0 {
                        // Box-Muller from two uniforms.
                        let (u1, u2): (f32, f32) =
                            (rng.random_range(f32::EPSILON..1.0), rng.random());
                        head.noise_m * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
                    } else {
                        0.0
                    };
                    metres[i] = (d + noise).max(1e-3);
                }
            }
        }
    }
    DepthMap {
        width: depth.width,
        height: depth.height,
        metres,
    }
}

/// Fraction of pixels with a sample.
pub fn coverage(sparse: &DepthMap) -> f64 {
    sparse.metres.iter().filter(|&&d| d > 0.0).count() as f64 / sparse.metres.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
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
        let s = lidar(&depth, &[head], 3);
        let c16 = coverage(&s);
        // 16 beams over 30 degrees at 0.2 degree steps: 16 rows of about 1024 columns.
        assert!((0.02..0.04).contains(&c16), "coverage {c16}");
        assert!(
            s.metres
                .iter()
                .zip(&depth.metres)
                .all(|(&a, &b)| a == 0.0 || a == b),
            "noise-free returns are exact"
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
            &depth,
            &[LidarHead {
                beams: 96,
                vfov_deg: 40.0,
                ..head
            }],
            3,
        );
        assert!(coverage(&more) > 4.0 * c16);
        assert_eq!(
            coverage(&lidar(&depth, &[LidarHead { beams: 0, ..head }], 3)),
            0.0
        );
        let tilted = lidar(
            &depth,
            &[LidarHead {
                pitch_deg: 30.0,
                ..head
            }],
            3,
        );
        assert_ne!(tilted.metres, s.metres);
    }
}
