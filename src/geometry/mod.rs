//! The project's one axis convention, shared by every model, mesh and point cloud.
//!
//! Camera at the origin, **Z up**. An equirectangular image's column `x` of `W` covers
//! longitude `-pi .. pi` left to right, row `y` of `H` latitude `+pi/2` (top, zenith)
//! to `-pi/2` (bottom), sampled at pixel centres. The image centre (longitude 0) looks
//! along **-Y**, longitude +pi/2 along **+X**, the seam along +Y: the frame in which
//! Deep3DLayout's vertex pooling (`u = atan2(x, -y) / pi`) returns its meshes.
//! Depth is the distance along the pixel's ray (range), in metres.

pub mod fit;
pub mod gravity;
pub mod icosphere;
pub mod mesh;
pub mod polygon;
pub mod raycast;

use glam::Vec3;

/// Unit ray of pixel (x, y) of a `width` x `height` equirectangular image.
pub fn pixel_ray(x: usize, y: usize, width: usize, height: usize) -> Vec3 {
    ray_at([x as f32, y as f32], width, height)
}

/// Unit ray at continuous pixel coordinates `[x, y]` (pixel centres at integers, as
/// corner annotations give them).
pub fn ray_at([x, y]: [f32; 2], width: usize, height: usize) -> Vec3 {
    let lon = ((x + 0.5) / width as f32 * 2.0 - 1.0) * std::f32::consts::PI;
    let lat = (1.0 - (y + 0.5) / height as f32 * 2.0) * std::f32::consts::FRAC_PI_2;
    Vec3::new(lat.cos() * lon.sin(), -lat.cos() * lon.cos(), lat.sin())
}

/// The continuous pixel coordinates `[x, y]` a direction `d` (any length) points at:
/// the inverse of [`ray_at`].
pub fn pixel_at(d: Vec3, width: usize, height: usize) -> [f32; 2] {
    let lon = d.x.atan2(-d.y);
    let lat = (d.z / d.length()).clamp(-1.0, 1.0).asin();
    [
        (lon / std::f32::consts::TAU + 0.5) * width as f32 - 0.5,
        (0.5 - lat / std::f32::consts::PI) * height as f32 - 0.5,
    ]
}

/// Separable Gaussian blur of a row-major `width` x `height` equirectangular map, taps
/// out to 3 sigma: columns wrap around the seam, rows clamp at the poles.
pub(crate) fn blur(map: &[f32], width: usize, height: usize, sigma: f32) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil().max(1.0) as isize;
    let taps: Vec<f32> = (-radius..=radius)
        .map(|i| (-0.5 * (i as f32 / sigma).powi(2)).exp())
        .collect();
    let norm: f32 = taps.iter().sum();
    let taps: Vec<f32> = taps.iter().map(|t| t / norm).collect();
    let (w, h) = (width as isize, height as isize);
    let mut rows = vec![0.0; map.len()];
    for y in 0..h {
        let row = &map[(y * w) as usize..((y + 1) * w) as usize];
        for x in 0..w {
            let mut acc = 0.0;
            for (k, t) in taps.iter().enumerate() {
                acc += t * row[(x + k as isize - radius).rem_euclid(w) as usize];
            }
            rows[(y * w + x) as usize] = acc;
        }
    }
    let mut out = vec![0.0; map.len()];
    for y in 0..h {
        for (k, t) in taps.iter().enumerate() {
            let sy = (y + k as isize - radius).clamp(0, h - 1);
            let src = &rows[(sy * w) as usize..((sy + 1) * w) as usize];
            let dst = &mut out[(y * w) as usize..((y + 1) * w) as usize];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += t * s;
            }
        }
    }
    out
}

/// The frames meshes and point clouds can be written in. The network's own frame is a
/// mirror image of a camera's view (the image's right lies along +X while the centre
/// looks along -Y, Z up), so the two viewer frames below reflect it, and mesh faces
/// are reversed with them to keep their outward winding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axes {
    /// As the networks return it: Z up, image centre along -Y, longitude +90° (the
    /// image's right quarter) along +X.
    Network,
    /// OpenGL / glTF viewers: Y up, image centre along -Z, the image's right along +X
    /// (what a viewer at the origin looking down -Z sees is the panorama).
    YUp,
    /// Robotics (ROS REP 103): Z up, image centre along +X, the image's right along -Y.
    ZUpXForward,
}

impl Axes {
    /// `network`, `y-up` or `z-up-x-forward`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "network" => Some(Axes::Network),
            "y-up" => Some(Axes::YUp),
            "z-up-x-forward" => Some(Axes::ZUpXForward),
            _ => None,
        }
    }

    /// A point of the network frame in this frame.
    pub fn apply(self, [x, y, z]: [f32; 3]) -> [f32; 3] {
        match self {
            Axes::Network => [x, y, z],
            Axes::YUp => [x, z, y],
            Axes::ZUpXForward => [-y, -x, z],
        }
    }

    /// Whether the change of frame is a reflection (determinant -1).
    pub fn mirrors(self) -> bool {
        self != Axes::Network
    }

    /// One line for file headers.
    pub fn describe(self) -> &'static str {
        match self {
            Axes::Network => "Z up, image centre along -Y, image right along +X",
            Axes::YUp => "Y up, image centre along -Z, image right along +X",
            Axes::ZUpXForward => "Z up, image centre along +X, image right along -Y",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Axes, pixel_at, pixel_ray};

    #[test]
    fn axes_put_the_image_centre_and_right_where_they_say() {
        let (w, h) = (1024, 512);
        let centre = pixel_ray(w / 2, h / 2, w, h).to_array();
        let right = pixel_ray(3 * w / 4, h / 2, w, h).to_array();
        let up = pixel_ray(w / 2, 0, w, h).to_array();
        let near = |a: [f32; 3], b: [f32; 3]| a.iter().zip(&b).all(|(p, q)| (p - q).abs() < 0.01);
        for (axes, c, r, u) in [
            (
                Axes::YUp,
                [0.0, 0.0, -1.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
            ),
            (
                Axes::ZUpXForward,
                [1.0, 0.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
            ),
        ] {
            assert!(near(axes.apply(centre), c), "{axes:?} centre");
            assert!(near(axes.apply(right), r), "{axes:?} right");
            assert!(near(axes.apply(up), u), "{axes:?} up");
            // Right-handed views: right x up = backwards (towards the viewer).
            let back = glam::Vec3::from(r).cross(glam::Vec3::from(u));
            assert!(
                near(back.to_array(), (-glam::Vec3::from(c)).to_array()),
                "{axes:?}"
            );
            assert!(axes.mirrors());
        }
        assert_eq!(Axes::Network.apply(centre), centre);
    }

    #[test]
    fn rays_follow_the_convention() {
        let (w, h) = (1024, 512);
        // Centre of the image: -Y; a quarter to the right: +X; top row: near +Z.
        assert!((pixel_ray(w / 2, h / 2, w, h) - glam::Vec3::NEG_Y).length() < 0.01);
        assert!((pixel_ray(3 * w / 4, h / 2, w, h) - glam::Vec3::X).length() < 0.01);
        assert!(pixel_ray(10, 0, w, h).z > 0.99);
        assert!((pixel_ray(17, 333, w, h).length() - 1.0).abs() < 1e-6);
        let [x, y] = pixel_at(pixel_ray(17, 333, w, h) * 3.0, w, h);
        assert!(
            (x - 17.0).abs() < 1e-3 && (y - 333.0).abs() < 1e-3,
            "{x} {y}"
        );
    }
}
