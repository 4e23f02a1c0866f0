//! What is in the walls and flat on them: doorways into neighbouring rooms and
//! windows onto the outdoors, each with the volume behind it, then closed doors and
//! pictures clear of them.

use rand::Rng;
use rand::rngs::StdRng;

use super::outline::{edge_distance, inside};
use super::palette::{door_material, item_material, palette_colour};
use super::parts::{Decal, DecalKind, Opening, OpeningKind, Room, TRIM};
use crate::synth::texture::{Material, Pattern};

/// How far the volume behind an opening stays from the ends of its wall, metres.
const SIDE_CLEARANCE: f32 = 0.05;

impl Room {
    pub(super) fn add_openings(&mut self, rng: &mut StdRng) {
        let doorways = [0, 1, 1, 2][rng.random_range(0..4)];
        // 0.83 windows a room (ZInD: 0.86).
        let windows = [0, 0, 1, 1, 1, 2][rng.random_range(0..6)];
        for (kind, wanted) in [
            (OpeningKind::Doorway, doorways),
            (OpeningKind::Window, windows),
        ] {
            let mut made = 0;
            for _ in 0..wanted * 10 {
                if made == wanted {
                    break;
                }
                if let Some(opening) = self.random_opening(rng, kind) {
                    self.openings.push(opening);
                    made += 1;
                }
            }
        }
    }

    /// An opening of `kind` in a wall that has none yet, if the one drawn fits: its
    /// volume behind the wall (neighbouring room or outdoors) clear of this room.
    fn random_opening(&self, rng: &mut StdRng, kind: OpeningKind) -> Option<Opening> {
        let n = self.footprint.len();
        let wall = rng.random_range(0..n);
        if self.openings.iter().any(|o| o.wall == wall) {
            return None;
        }
        let (a, b) = (self.footprint[wall], self.footprint[(wall + 1) % n]);
        let length = a.distance(b);
        let wall_top = self.ceiling.at(a).min(self.ceiling.at(b));
        let (width, bottom, top) = match kind {
            OpeningKind::Doorway => {
                if length < 1.6 {
                    return None;
                }
                let width = rng.random_range(0.8..(length * 0.7).clamp(0.9, 2.4));
                (
                    width,
                    0.0,
                    rng.random_range(2.0..2.3f32).min(wall_top - 0.15),
                )
            }
            OpeningKind::Window => {
                if length < 1.2 {
                    return None;
                }
                let width = rng.random_range(0.6..(length * 0.8).clamp(0.7, 2.8));
                // A French window now and then, else a sill.
                let bottom: f32 = if rng.random_bool(0.15) {
                    0.0
                } else {
                    rng.random_range(0.3..1.0)
                };
                let top = (bottom + rng.random_range(1.0..2.0)).min(wall_top - 0.15);
                if top < bottom + 0.5 {
                    return None;
                }
                (width, bottom, top)
            }
        };
        let u0: f32 = rng.random_range(0.2..(length - width - 0.2).max(0.21));
        let u1 = u0 + width;
        // The volume behind stops short of the wall's ends: at a concave corner, a side
        // of it there would lie in the next wall's plane, and the two would fight.
        let (first, last) = (SIDE_CLEARANCE, length - SIDE_CLEARANCE);
        let (span, depth, height) = match kind {
            OpeningKind::Doorway => (
                [
                    (u0 - rng.random_range(0.2..2.0)).max(first),
                    (u1 + rng.random_range(0.2..2.0)).min(last),
                ],
                rng.random_range(1.5..5.0),
                rng.random_range(top + 0.2..top + 1.0),
            ),
            // The outdoors: a closed volume around every ray through the window.
            OpeningKind::Window => (
                [(u0 - 1.0).max(first), (u1 + 1.0).min(last)],
                2.0,
                top + 1.5,
            ),
        };
        let opening = Opening {
            kind,
            wall,
            u0,
            u1,
            bottom,
            top,
            span,
            depth,
            height,
        };
        // The volume behind must stay clear of this room.
        let corners = self.neighbour_outline(&opening);
        let clear = (1..=8).all(|i| {
            (0..=8).all(|j| {
                let s = i as f32 / 8.0;
                let u = j as f32 / 8.0;
                let p = corners[0]
                    .lerp(corners[1], u)
                    .lerp(corners[3].lerp(corners[2], u), s);
                !inside(&self.footprint, p)
            })
        }) && self
            .footprint
            .iter()
            .all(|&v| !inside(&corners, v) || edge_distance(&corners[..2], v) < 1e-3);
        clear.then_some(opening)
    }

    /// Closed doors and pictures, clear of the openings and of each other.
    pub(super) fn add_decals(&mut self, rng: &mut StdRng) {
        let n = self.footprint.len();
        let doors = [0, 0, 1, 1, 2][rng.random_range(0..5)];
        let pictures = rng.random_range(0..4);
        for attempt in 0..(doors + pictures) * 10 {
            let door = attempt % 2 == 0;
            let kind = if door {
                DecalKind::Door
            } else {
                DecalKind::Picture
            };
            let made = self.decals.iter().filter(|d| d.kind == kind).count();
            if made >= if door { doors } else { pictures } {
                continue;
            }
            let wall = rng.random_range(0..n);
            let (a, b) = (self.footprint[wall], self.footprint[(wall + 1) % n]);
            let length = a.distance(b);
            let (width, z0, z1) = if door {
                (rng.random_range(0.75..1.0), 0.0, rng.random_range(2.0..2.2))
            } else {
                let (w, h) = (rng.random_range(0.3..1.3), rng.random_range(0.3..0.9));
                let centre = rng.random_range(1.3..1.7);
                (w, centre - h / 2.0, centre + h / 2.0)
            };
            if length <= width + 0.5 || z1 > self.ceiling.at(a).min(self.ceiling.at(b)) - 0.1 {
                continue;
            }
            let u0 = rng.random_range(0.25..length - width - 0.25);
            let u1 = u0 + width;
            let overlaps = self
                .openings
                .iter()
                .any(|o| o.wall == wall && u1 > o.u0 - 0.2 && u0 < o.u1 + 0.2 && z1 > o.bottom)
                || self
                    .decals
                    .iter()
                    .any(|d| d.wall == wall && u1 > d.u0 - 0.2 && u0 < d.u1 + 0.2);
            if overlaps {
                continue;
            }
            let material = self.materials.len();
            self.materials.push(if door {
                door_material(rng)
            } else {
                let base = palette_colour(rng, 0.2..0.9, 0.8);
                let other = palette_colour(rng, 0.1..0.9, 0.8);
                Material::new(Pattern::Painting, base, other, rng.random_range(0.1..0.4))
            });
            let frame_material = if door || rng.random_bool(0.5) {
                TRIM
            } else {
                self.materials.push(item_material(rng));
                self.materials.len() - 1
            };
            self.decals.push(Decal {
                kind,
                wall,
                u0,
                u1,
                z0,
                z1,
                frame: if door {
                    0.07
                } else {
                    rng.random_range(0.02..0.06)
                },
                material,
                frame_material,
            });
        }
    }
}
