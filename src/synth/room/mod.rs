//! A random furnished room: its footprint, ceiling, ceiling cavities, doorways and
//! windows, doors and pictures on the walls, furniture, lights and camera, all in the
//! room's frame (floor at z = 0, metres).
//!
//! Sizes: footprints of about 3-10 m across; ceilings peaked at 2.75 m between 2.4 and
//! 3.1 m (2.44 m, 8 ft, and 2.74 m, 9 ft, are the common ceilings of homes; 2.13 m,
//! 7 ft, the least a habitable room may have under the International Residential
//! Code, R305.1); the camera 1.4-1.8 m above the floor, peaked at 1.6 m (the
//! Structured3D validation set's camera, `../shared/data/s3d_validation/`, and a
//! tripod's usual height), nearer the middle of the room than its walls.

mod furniture;
mod lights;
mod openings;
mod outline;
mod palette;
mod parts;
mod shell;

pub use outline::{edge_distance, inside};
pub use parts::{
    CEILING, Cavity, Ceiling, Decal, DecalKind, FLOOR, Item, ItemKind, LAMP, Light,
    NEIGHBOUR_CEILING, NEIGHBOUR_FLOOR, NEIGHBOUR_WALL, OUTDOORS, Opening, OpeningKind, Room, Rug,
    Shape, Sky, Sun, TRIM, WALL, WORKTOP,
};

use glam::{Vec2, Vec3};
use rand::Rng;
use rand::rngs::StdRng;

use lights::{AMBIENT_SHARE, BOUNCES};
use outline::random_point;
use palette::{floor_material, palette_colour, sky, wall_material};
use shell::{BOX_AREA, atlanta, curved, manhattan, rect, sides};

use crate::synth::texture::{Material, Pattern};

impl Room {
    /// A random room; every random choice comes from `rng`.
    pub fn random(rng: &mut StdRng) -> Self {
        // Shares after the corner counts of real layouts (docs/synth.md).
        let shape = match rng.random_range(0..20) {
            0..=10 => Shape::Box,
            11..=16 => Shape::Manhattan,
            17..=18 => Shape::Atlanta,
            _ => Shape::Curved,
        };
        let footprint = crate::geometry::polygon::ccw(&match shape {
            Shape::Box => {
                let (w, d) = sides(rng, BOX_AREA, 2.0);
                rect(w, d)
            }
            Shape::Manhattan => manhattan(rng),
            Shape::Atlanta => atlanta(rng),
            Shape::Curved => curved(rng),
        });
        // Peaked at 2.75 m: the sum of two uniforms.
        let mut ceiling = Ceiling {
            height: 2.4 + 0.35 * (rng.random_range(0.0..1.0f32) + rng.random_range(0.0..1.0f32)),
            slope: Vec2::ZERO,
        };
        if rng.random_bool(0.25) {
            ceiling.slope = Vec2::from_angle(rng.random_range(0.0..std::f32::consts::TAU))
                * rng.random_range(0.05..0.3);
        }
        let mut room = Room {
            shape,
            footprint,
            ceiling,
            cavities: Vec::new(),
            openings: Vec::new(),
            decals: Vec::new(),
            items: Vec::new(),
            rugs: Vec::new(),
            lights: Vec::new(),
            sun: None,
            materials: Vec::new(),
            camera: Vec3::ZERO,
            yaw: rng.random_range(0.0..std::f32::consts::TAU),
            baseboard: 0.0,
            sky: sky(rng),
            ambient: rng.random_range(0.3..0.7) * AMBIENT_SHARE,
            bounces: BOUNCES,
        };
        // Keep 2.2 m of headroom everywhere.
        room.ceiling.height += (2.2 - room.lowest_ceiling()).max(0.0);
        let floor = floor_material(rng);
        let wall = wall_material(rng);
        let ceiling_colour = Vec3::splat(rng.random_range(0.82..0.97));
        let lamp = Material::emissive(Vec3::new(1.0, 0.95, 0.85) * 40.0);
        let neighbour = [floor_material(rng), wall_material(rng)];
        let trim = if rng.random_bool(0.7) {
            Vec3::splat(rng.random_range(0.8..0.95))
        } else {
            palette_colour(rng, 0.2..0.6, 0.4)
        };
        let worktop = palette_colour(rng, 0.2..0.9, 0.15);
        room.baseboard = if rng.random_bool(0.75) {
            rng.random_range(0.06..0.14)
        } else {
            0.0
        };
        room.materials = vec![
            floor,
            wall,
            Material::new(Pattern::Plain, ceiling_colour, ceiling_colour, 1.0),
            lamp,
            neighbour[0].clone(),
            neighbour[1].clone(),
            Material::new(Pattern::Plain, ceiling_colour, ceiling_colour, 1.0),
            Material::emissive(Vec3::ONE),
            Material::new(Pattern::Plain, trim, trim, 1.0),
            Material::new(Pattern::Plaster, worktop, worktop * 0.8, 0.05),
        ];
        room.camera = room.camera_position(rng).extend(0.0);
        let headroom = room.ceiling.at(room.camera.truncate()) - 0.3;
        let height = 1.6 + 0.2 * (rng.random_range(0.0..1.0f32) + rng.random_range(0.0..1.0) - 1.0);
        room.camera.z = height.min(headroom);
        room.add_cavities(rng);
        room.add_openings(rng);
        room.add_decals(rng);
        room.add_curtains(rng);
        room.add_items(rng);
        room.add_bulkheads(rng);
        room.add_rugs(rng);
        room.add_lights(rng);
        room.add_sun(rng);
        room
    }

    /// A point 0.6 m clear of the walls, pulled part of the way towards the middle of
    /// the footprint where that stays clear: people stand a panorama camera in the
    /// room, not against its walls.
    fn camera_position(&self, rng: &mut StdRng) -> Vec2 {
        let Some(p) = random_point(rng, &self.footprint, 0.6) else {
            return Vec2::ZERO;
        };
        let centre = self.footprint.iter().copied().sum::<Vec2>() / self.footprint.len() as f32;
        let pulled = p.lerp(centre, rng.random_range(0.0..0.5));
        if inside(&self.footprint, pulled) && edge_distance(&self.footprint, pulled) >= 0.6 {
            pulled
        } else {
            p
        }
    }
}
