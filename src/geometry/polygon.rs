//! Polygons in the floor plane.

use glam::Vec2;

/// `ring`, reversed if needed to run counter-clockwise seen from above.
pub fn ccw(ring: &[Vec2]) -> Vec<Vec2> {
    let area: f32 = (0..ring.len())
        .map(|i| ring[i].perp_dot(ring[(i + 1) % ring.len()]))
        .sum();
    if area < 0.0 {
        ring.iter().rev().copied().collect()
    } else {
        ring.to_vec()
    }
}
