//! The project's one axis convention, shared by every model, mesh and point cloud.
//!
//! Camera at the origin, **Z up**. An equirectangular image's column `x` of `W` covers
//! longitude `-pi .. pi` left to right, row `y` of `H` latitude `+pi/2` (top, zenith)
//! to `-pi/2` (bottom), sampled at pixel centres. The image centre (longitude 0) looks
//! along **-Y**, longitude +pi/2 along **+X**, the seam along +Y: the frame in which
//! Deep3DLayout's vertex pooling (`u = atan2(x, -y) / pi`) returns its meshes.
//! Depth is the distance along the pixel's ray (range), in metres.

pub mod icosphere;
pub mod raycast;

use glam::Vec3;

/// Unit ray of pixel (x, y) of a `width` x `height` equirectangular image.
pub fn pixel_ray(x: usize, y: usize, width: usize, height: usize) -> Vec3 {
    let lon = ((x as f32 + 0.5) / width as f32 * 2.0 - 1.0) * std::f32::consts::PI;
    let lat = (1.0 - (y as f32 + 0.5) / height as f32 * 2.0) * std::f32::consts::FRAC_PI_2;
    Vec3::new(lat.cos() * lon.sin(), -lat.cos() * lon.cos(), lat.sin())
}

#[cfg(test)]
mod tests {
    use super::pixel_ray;

    #[test]
    fn rays_follow_the_convention() {
        let (w, h) = (1024, 512);
        // Centre of the image: -Y; a quarter to the right: +X; top row: near +Z.
        assert!((pixel_ray(w / 2, h / 2, w, h) - glam::Vec3::NEG_Y).length() < 0.01);
        assert!((pixel_ray(3 * w / 4, h / 2, w, h) - glam::Vec3::X).length() < 0.01);
        assert!(pixel_ray(10, 0, w, h).z > 0.99);
        assert!((pixel_ray(17, 333, w, h).length() - 1.0).abs() < 1e-6);
    }
}
