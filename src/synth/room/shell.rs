//! The room's shell: the footprint's shapes (boxes, Manhattan notches, Atlanta
//! polygons, bowed walls) and the recesses cut into its ceiling, the random choices
//! that fix the bounding surfaces before anything is put in the room.

use glam::Vec2;
use rand::Rng;
use rand::rngs::StdRng;

use super::outline::{fits, random_point, turned_rect};
use super::parts::{Cavity, Room};

/// Floor areas (m², log-uniform) of rectangular rooms, from a small bathroom to a
/// large living room, and of the bounding rectangle of Manhattan ones.
pub(super) const BOX_AREA: std::ops::Range<f32> = 4.0..40.0;
const MANHATTAN_AREA: std::ops::Range<f32> = 12.0..60.0;

/// Sides of a rectangle of floor area log-uniform in `area` (m²) and aspect ratio
/// uniform in 1-`max_aspect`, in random order.
pub(super) fn sides(rng: &mut StdRng, area: std::ops::Range<f32>, max_aspect: f32) -> (f32, f32) {
    let a = rng.random_range(area.start.ln()..area.end.ln()).exp();
    let r = rng.random_range(1.0..max_aspect);
    let (long, short) = ((a * r).sqrt(), (a / r).sqrt());
    if rng.random_bool(0.5) {
        (long, short)
    } else {
        (short, long)
    }
}

pub(super) fn rect(w: f32, d: f32) -> Vec<Vec2> {
    let (x, y) = (w / 2.0, d / 2.0);
    vec![
        Vec2::new(-x, -y),
        Vec2::new(x, -y),
        Vec2::new(x, y),
        Vec2::new(-x, y),
    ]
}

/// A rectangle with notches cut into its corners or the middle of a side.
pub(super) fn manhattan(rng: &mut StdRng) -> Vec<Vec2> {
    let (w, d) = sides(rng, MANHATTAN_AREA, 1.8);
    let (x, y) = (w / 2.0, d / 2.0);
    let notch = |rng: &mut StdRng| {
        Vec2::new(
            w * rng.random_range(0.22..0.42),
            d * rng.random_range(0.22..0.42),
        )
    };
    // Corners counter-clockwise from (-x, -y); each may be notched.
    // L (6 corners) on half, T, Z and U (8) on 40%, cross (12) on 10%.
    let variant = [0, 0, 0, 0, 0, 1, 1, 2, 4, 4, 3][rng.random_range(0..11)];
    let cut: [bool; 4] = match variant {
        0 => [true, false, false, false],  // L
        1 => [false, false, true, true],   // T
        2 => [true, false, true, false],   // Z
        3 => [true, true, true, true],     // cross
        _ => [false, false, false, false], // U (a notch in a side)
    };
    let corners = [
        Vec2::new(-x, -y),
        Vec2::new(x, -y),
        Vec2::new(x, y),
        Vec2::new(-x, y),
    ];
    let mut ring = Vec::new();
    for (i, &c) in corners.iter().enumerate() {
        if !cut[i] {
            ring.push(c);
            continue;
        }
        let n = notch(rng);
        // Inward along both edges meeting at the corner.
        let prev = (corners[(i + 3) % 4] - c).normalize();
        let next = (corners[(i + 1) % 4] - c).normalize();
        let (a, b) = if prev.x.abs() > 0.5 {
            (prev * n.x, next * n.y)
        } else {
            (prev * n.y, next * n.x)
        };
        ring.extend([c + a, c + a + b, c + b]);
    }
    if variant == 4 {
        // A notch in the middle of the top side.
        let (half, depth) = (
            w * rng.random_range(0.12..0.25),
            d * rng.random_range(0.2..0.4),
        );
        let top = ring.split_off(2);
        ring.extend([
            Vec2::new(x, y),
            Vec2::new(half, y),
            Vec2::new(half, y - depth),
            Vec2::new(-half, y - depth),
            Vec2::new(-half, y),
        ]);
        ring.extend(top.into_iter().skip(1));
    }
    ring
}

/// Walls at any angle: vertices at increasing angles about the origin.
pub(super) fn atlanta(rng: &mut StdRng) -> Vec<Vec2> {
    let n = rng.random_range(5..9);
    let start = rng.random_range(0.0..std::f32::consts::TAU);
    (0..n)
        .map(|i| {
            let a =
                start + (i as f32 + rng.random_range(-0.3..0.3)) * std::f32::consts::TAU / n as f32;
            Vec2::from_angle(a) * rng.random_range(2.5..5.0)
        })
        .collect()
}

/// A rectangle with one or two sides bowed outwards into arcs, or a round room.
pub(super) fn curved(rng: &mut StdRng) -> Vec<Vec2> {
    if rng.random_bool(0.2) {
        let r = rng.random_range(2.5..4.5);
        return (0..40)
            .map(|i| Vec2::from_angle(i as f32 * std::f32::consts::TAU / 40.0) * r)
            .collect();
    }
    let corners = rect(rng.random_range(4.0..8.0), rng.random_range(3.5..7.0));
    let bowed = [rng.random_bool(0.7), false, rng.random_bool(0.5), false];
    let mut ring = Vec::new();
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        ring.push(a);
        if bowed[i] || (i == 1 && !bowed.contains(&true)) {
            let sagitta = rng.random_range(0.3..1.4);
            let outward = (b - a).perp() * -1.0 / (b - a).length();
            for k in 1..16 {
                let t = k as f32 / 16.0;
                let bulge = 4.0 * t * (1.0 - t) * sagitta;
                ring.push(a.lerp(b, t) + outward * bulge);
            }
        }
    }
    ring
}

impl Room {
    pub(super) fn add_cavities(&mut self, rng: &mut StdRng) {
        if !rng.random_bool(0.35) {
            return;
        }
        let dome = self.ceiling.slope == Vec2::ZERO && rng.random_bool(0.4);
        for _ in 0..20 {
            let Some(centre) = random_point(rng, &self.footprint, 0.9) else {
                return;
            };
            let cavity = if dome {
                let radius = rng.random_range(0.5..1.6f32);
                let outline: Vec<Vec2> = (0..16)
                    .map(|i| {
                        centre + Vec2::from_angle(i as f32 * std::f32::consts::FRAC_PI_8) * radius
                    })
                    .collect();
                if !fits(&self.footprint, &outline, 0.3) {
                    continue;
                }
                Cavity::Dome {
                    centre,
                    radius,
                    rise: radius * rng.random_range(0.3..0.9),
                }
            } else {
                let yaw = rng.random_range(0.0..std::f32::consts::PI);
                let h = Vec2::new(rng.random_range(0.6..2.5), rng.random_range(0.6..2.0));
                let outline = turned_rect(centre, h, yaw).to_vec();
                if !fits(&self.footprint, &outline, 0.3) {
                    continue;
                }
                Cavity::Step {
                    outline,
                    rise: rng.random_range(0.15..0.6),
                }
            };
            self.cavities.push(cavity);
            return;
        }
    }
}
