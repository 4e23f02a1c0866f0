//! Plane geometry of outlines on the floor: turned rectangles, points inside a
//! polygon and their distance to its edges, whether an outline fits the footprint or
//! comes near another. Apart because the placement of every part of the room tests
//! with them.

use glam::Vec2;
use rand::Rng;
use rand::rngs::StdRng;

/// The corners, counter-clockwise, of a rectangle of `half` extents about `centre`
/// turned by `yaw`.
pub(super) fn turned_rect(centre: Vec2, half: Vec2, yaw: f32) -> [Vec2; 4] {
    let (s, c) = yaw.sin_cos();
    let (ax, ay) = (Vec2::new(c, s), Vec2::new(-s, c));
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .map(|(i, j)| centre + ax * (i * half.x) + ay * (j * half.y))
}

/// Point in polygon (even-odd).
pub fn inside(poly: &[Vec2], p: Vec2) -> bool {
    let mut odd = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            odd = !odd;
        }
    }
    odd
}

/// Distance from `p` to the polygon's edges.
pub fn edge_distance(poly: &[Vec2], p: Vec2) -> f32 {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
            p.distance(a + (b - a) * t)
        })
        .fold(f32::INFINITY, f32::min)
}

/// Whether the convex outline `shape` lies in `poly` with `margin` to spare: points
/// along its edges inside and clear of the walls, and no wall corner within it.
pub(super) fn fits(poly: &[Vec2], shape: &[Vec2], margin: f32) -> bool {
    let n = shape.len();
    let along_edges = (0..n).all(|i| {
        let (a, b) = (shape[i], shape[(i + 1) % n]);
        let steps = ((b - a).length() / 0.1).ceil().max(1.0) as usize;
        (0..steps).all(|k| {
            let p = a.lerp(b, k as f32 / steps as f32);
            inside(poly, p) && edge_distance(poly, p) >= margin
        })
    });
    along_edges && poly.iter().all(|&v| !inside(shape, v))
}

/// Whether two convex outlines come within `margin` of each other (separating axes).
pub(super) fn overlap(a: &[Vec2], b: &[Vec2], margin: f32) -> bool {
    let axes = |p: &[Vec2]| {
        (0..p.len())
            .map(|i| (p[(i + 1) % p.len()] - p[i]).perp().normalize_or_zero())
            .collect::<Vec<_>>()
    };
    let span = |p: &[Vec2], axis: Vec2| {
        p.iter()
            .map(|v| v.dot(axis))
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            })
    };
    axes(a).into_iter().chain(axes(b)).all(|axis| {
        let ((a0, a1), (b0, b1)) = (span(a, axis), span(b, axis));
        a0 < b1 + margin && b0 < a1 + margin
    })
}

pub(super) fn random_point(rng: &mut StdRng, poly: &[Vec2], clearance: f32) -> Option<Vec2> {
    let lo = poly.iter().copied().reduce(Vec2::min)?;
    let hi = poly.iter().copied().reduce(Vec2::max)?;
    (0..200).find_map(|_| {
        let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        (inside(poly, p) && edge_distance(poly, p) >= clearance).then_some(p)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlines_overlap_when_they_meet_within_the_margin() {
        let square = turned_rect(Vec2::ZERO, Vec2::splat(0.5), 0.0);
        let beside = turned_rect(Vec2::new(1.04, 0.0), Vec2::splat(0.5), 0.0);
        assert!(!overlap(&square, &beside, 0.0), "4 cm apart");
        assert!(overlap(&square, &beside, 0.05), "4 cm apart, 5 cm margin");
        // Diagonal neighbours whose boxes (axis-aligned bounds) overlap, the shapes not.
        let diamond = turned_rect(
            Vec2::new(1.1, 1.1),
            Vec2::splat(0.5),
            std::f32::consts::FRAC_PI_4,
        );
        assert!(!overlap(&square, &diamond, 0.0));
        let inside = turned_rect(Vec2::new(0.1, 0.0), Vec2::splat(0.1), 0.3);
        assert!(overlap(&square, &inside, 0.0), "one inside the other");
    }
}
