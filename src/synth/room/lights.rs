//! The room's light: ceiling lamps clear of the bulkheads, daylight just inside each
//! window, sun through one of them, and how much light the render adds from beyond the
//! room and between its surfaces.

use glam::{Vec2, Vec3};
use rand::Rng;
use rand::rngs::StdRng;

use super::outline::{edge_distance, inside, random_point};
use super::parts::{ItemKind, Light, Opening, OpeningKind, Room, Sun};

/// Bounces of indirect light rendered: each carries the last one's light times the
/// surfaces' albedo (below 1), so each adds less than the one before.
pub(super) const BOUNCES: u32 = 2;

/// The share of the ambient light kept beside the bounces: what comes from beyond the
/// room (the rest of the home, doorways); the bounces give the rest of the fill light.
pub(super) const AMBIENT_SHARE: f32 = 0.5;

impl Room {
    /// Sun through the windows on a clear day in half the rooms that have one: from
    /// 15-55 degrees above the horizon, within 60 degrees of a window's outward normal.
    pub(super) fn add_sun(&mut self, rng: &mut StdRng) {
        let n = self.footprint.len();
        let windows: Vec<&Opening> = self
            .openings
            .iter()
            .filter(|o| o.kind == OpeningKind::Window)
            .collect();
        if windows.is_empty() || !rng.random_bool(0.5) {
            return;
        }
        let o = windows[rng.random_range(0..windows.len())];
        let d = (self.footprint[(o.wall + 1) % n] - self.footprint[o.wall]).normalize();
        let outward = Vec2::new(d.y, -d.x);
        let azimuth = Vec2::from_angle(rng.random_range(-1.05..1.05f32)).rotate(outward);
        let (sin_e, cos_e) = rng.random_range(0.26..0.96f32).sin_cos();
        self.sun = Some(Sun {
            direction: (azimuth * cos_e).extend(sin_e),
            colour: Vec3::new(
                1.0,
                rng.random_range(0.88..0.97),
                rng.random_range(0.72..0.9),
            ),
            power: rng.random_range(4.0..12.0),
        });
    }

    pub(super) fn add_lights(&mut self, rng: &mut StdRng) {
        let count = rng.random_range(1..4);
        let tint = Vec3::new(
            1.0,
            rng.random_range(0.85..1.0),
            rng.random_range(0.65..1.0),
        );
        for _ in 0..count * 10 {
            if self.lights.len() == count {
                break;
            }
            let Some(p) = random_point(rng, &self.footprint, 0.5) else {
                break;
            };
            let under_bulkhead = self.items.iter().any(|i| {
                i.kind == ItemKind::Bulkhead
                    && (inside(&i.corners(), p) || edge_distance(&i.corners(), p) < 0.3)
            });
            if under_bulkhead
                || self
                    .lights
                    .iter()
                    .any(|l| l.position.truncate().distance(p) < 1.0)
            {
                continue;
            }
            self.lights.push(Light {
                position: p.extend(self.ceiling.at(p) - 0.12),
                colour: tint,
                power: rng.random_range(1.5..4.0),
                ceiling_lamp: true,
            });
        }
        let n = self.footprint.len();
        let daylight = self.sky.horizon / self.sky.horizon.max_element();
        for o in self
            .openings
            .iter()
            .filter(|o| o.kind == OpeningKind::Window)
        {
            let (a, b) = (self.footprint[o.wall], self.footprint[(o.wall + 1) % n]);
            let d = (b - a).normalize();
            let inward = Vec2::new(-d.y, d.x);
            let centre = a + d * ((o.u0 + o.u1) / 2.0) + inward * 0.5;
            let area = (o.u1 - o.u0) * (o.top - o.bottom);
            self.lights.push(Light {
                position: centre.extend((o.bottom + o.top) / 2.0),
                colour: daylight,
                power: area * rng.random_range(0.8..2.5),
                ceiling_lamp: false,
            });
        }
    }
}
