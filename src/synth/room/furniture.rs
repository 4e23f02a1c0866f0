//! What stands, hangs or lies in the room: furniture after what the room is for with
//! its companions (chairs at tables, night tables by beds, wall cabinets over
//! counters), curtains beside windows, bulkheads along the walls and rugs, each placed
//! clear of the camera, the doors and the rest.

use glam::{Vec2, Vec3};
use rand::Rng;
use rand::rngs::StdRng;

use super::outline::{edge_distance, fits, inside, overlap, random_point, turned_rect};
use super::palette::{item_material, palette_colour};
use super::parts::{CEILING, DecalKind, Item, ItemKind, Opening, OpeningKind, Room, Rug};
use crate::synth::texture::{Material, Pattern};

/// A chair's footprint and the height of its back.
fn chair_size(rng: &mut StdRng) -> Vec3 {
    let w = rng.random_range(0.4..0.55);
    Vec3::new(w, w, rng.random_range(0.8..1.0))
}

impl Room {
    /// Furniture after what the room is for, then a few pieces of any kind: in a
    /// furnished Structured3D view half the pixels and more lie in front of the layout,
    /// where 0-8 pieces placed anywhere gave 4% of a view (docs/synth.md, CHANGELOG.md).
    /// Tables get chairs, sofas a low table, beds night tables, counters wall
    /// cabinets.
    pub(super) fn add_items(&mut self, rng: &mut StdRng) {
        use ItemKind::*;
        let (program, extra): (&[(ItemKind, u32, u32)], u32) = match rng.random_range(0..20) {
            // Bare.
            0..=3 => (&[], 2),
            // Living.
            4..=8 => (
                &[
                    (Sofa, 1, 2),
                    (Cabinet, 1, 2),
                    (Shelf, 0, 2),
                    (Plant, 1, 3),
                    (Chair, 0, 2),
                ],
                4,
            ),
            // Bedroom.
            9..=12 => (
                &[(Bed, 1, 1), (Cabinet, 1, 3), (Table, 0, 1), (Plant, 0, 1)],
                3,
            ),
            // Kitchen.
            13..=15 => (
                &[
                    (Counter, 2, 4),
                    (Cabinet, 0, 2),
                    (Table, 0, 1),
                    (Plant, 0, 1),
                ],
                2,
            ),
            // Dining, study.
            _ => (
                &[(Table, 1, 3), (Shelf, 1, 3), (Cabinet, 0, 2), (Plant, 0, 2)],
                4,
            ),
        };
        let any = [
            Cabinet, Table, Column, Shelf, Sofa, Plant, Plant, Chair, Counter,
        ];
        let mut wanted = Vec::new();
        for &(kind, lo, hi) in program {
            let n = rng.random_range(lo..=hi) as usize;
            wanted.extend(std::iter::repeat_n(kind, n));
        }
        for _ in 0..rng.random_range(0..=extra) {
            wanted.push(any[rng.random_range(0..any.len())]);
        }
        let top = self.lowest_ceiling() - 0.1;
        for kind in wanted {
            for _ in 0..8 {
                if self.add_item(rng, kind, top) {
                    break;
                }
            }
        }
    }

    /// One try at placing a `kind` of a random size, with its companions; whether it
    /// was placed.
    fn add_item(&mut self, rng: &mut StdRng, kind: ItemKind, top: f32) -> bool {
        let size = match kind {
            ItemKind::Cabinet => Vec3::new(
                rng.random_range(0.4..2.0),
                rng.random_range(0.3..0.8),
                rng.random_range(0.4..2.2),
            ),
            ItemKind::Table => Vec3::new(
                rng.random_range(0.7..1.8),
                rng.random_range(0.6..1.1),
                rng.random_range(0.68..0.8),
            ),
            ItemKind::Column => {
                let r = rng.random_range(0.12..0.4);
                let full = rng.random_bool(0.3);
                Vec3::new(
                    2.0 * r,
                    2.0 * r,
                    if full {
                        top
                    } else {
                        rng.random_range(0.3..1.2)
                    },
                )
            }
            ItemKind::Shelf => Vec3::new(
                rng.random_range(0.6..1.6),
                rng.random_range(0.28..0.45),
                rng.random_range(1.0..2.1),
            ),
            ItemKind::Sofa => Vec3::new(
                rng.random_range(1.4..2.4),
                rng.random_range(0.8..1.0),
                rng.random_range(0.7..0.9),
            ),
            // Width along the wall, length from it, the headboard's height.
            ItemKind::Bed => Vec3::new(
                rng.random_range(0.9..1.9),
                rng.random_range(1.9..2.1),
                rng.random_range(0.8..1.2),
            ),
            ItemKind::Plant => {
                let bush = rng.random_range(0.35..0.9);
                Vec3::new(bush, bush, rng.random_range(0.5..1.8))
            }
            ItemKind::Chair => chair_size(rng),
            ItemKind::Counter => Vec3::new(
                rng.random_range(1.2..3.5),
                rng.random_range(0.55..0.65),
                rng.random_range(0.86..0.94),
            ),
            ItemKind::Curtain | ItemKind::WallCabinet | ItemKind::Bulkhead => {
                unreachable!("placed beside windows, over counters and under the ceiling")
            }
        };
        let size = Vec3::new(size.x, size.y, size.z.min(top));
        let against_wall = matches!(
            kind,
            ItemKind::Cabinet
                | ItemKind::Shelf
                | ItemKind::Sofa
                | ItemKind::Bed
                | ItemKind::Counter
        ) || rng.random_bool(0.3);
        let spot = if against_wall {
            self.against_wall(rng, size)
        } else {
            random_point(rng, &self.footprint, 0.3)
                .map(|p| (p, rng.random_range(0.0..std::f32::consts::PI)))
        };
        let Some((centre, yaw)) = spot else {
            return false;
        };
        let item = Item {
            kind,
            centre,
            size,
            bottom: 0.0,
            yaw,
            material: self.materials.len(),
        };
        let Some(index) = self.place(rng, item, None) else {
            return false;
        };
        match kind {
            ItemKind::Table if rng.random_bool(0.7) => self.add_chairs(rng, index, against_wall),
            ItemKind::Sofa if rng.random_bool(0.6) => self.add_low_table(rng, index),
            ItemKind::Bed => self.add_night_tables(rng, index),
            ItemKind::Counter if top > 2.2 && rng.random_bool(0.6) => {
                self.add_wall_cabinet(rng, index, top)
            }
            _ => {}
        }
        true
    }

    /// Where an item of `size` stands against a wall: its centre, and the wall's
    /// direction as its yaw (its back, local -y, to the wall).
    fn against_wall(&self, rng: &mut StdRng, size: Vec3) -> Option<(Vec2, f32)> {
        let n = self.footprint.len();
        let wall = rng.random_range(0..n);
        let (a, b) = (self.footprint[wall], self.footprint[(wall + 1) % n]);
        let length = a.distance(b);
        if length <= size.x + 0.1 {
            return None;
        }
        let d = (b - a) / length;
        let inward = Vec2::new(-d.y, d.x);
        let u = rng.random_range(size.x / 2.0 + 0.05..length - size.x / 2.0 - 0.05);
        Some((a + d * u + inward * (size.y / 2.0 + 0.02), d.y.atan2(d.x)))
    }

    /// The floor in front of each opening and door, 0.1 m past its sides and 0.6 m
    /// into the room: what stands on the floor keeps out of it.
    fn door_zones(&self) -> Vec<[Vec2; 4]> {
        let n = self.footprint.len();
        let spans = self.openings.iter().map(|o| (o.wall, o.u0, o.u1)).chain(
            self.decals
                .iter()
                .filter(|d| d.kind == DecalKind::Door)
                .map(|d| (d.wall, d.u0, d.u1)),
        );
        spans
            .map(|(wall, u0, u1)| {
                let (a, b) = (self.footprint[wall], self.footprint[(wall + 1) % n]);
                let d = (b - a).normalize();
                let inward = Vec2::new(-d.y, d.x);
                let centre = a + d * ((u0 + u1) / 2.0) + inward * 0.3;
                turned_rect(
                    centre,
                    Vec2::new((u1 - u0) / 2.0 + 0.1, 0.3),
                    d.y.atan2(d.x),
                )
            })
            .collect()
    }

    /// Adds `item` if it stands inside the room, clear of the camera and of every other
    /// item but `companion` (the table a chair stands at: those may touch), with a new
    /// material unless `item.material` names an existing one. Its index, if placed.
    fn place(&mut self, rng: &mut StdRng, item: Item, companion: Option<usize>) -> Option<usize> {
        let corners = item.corners();
        let camera = self.camera.truncate();
        let clear_of_camera = item.bottom > self.camera.z + 0.3
            || (edge_distance(&corners, camera) > 0.4 && !inside(&corners, camera));
        let clear_of_doors = item.bottom > 0.0
            || self
                .door_zones()
                .iter()
                .all(|zone| !overlap(&corners, zone, 0.0));
        let clear_of_others = self.items.iter().enumerate().all(|(i, o)| {
            Some(i) == companion
                || item.bottom >= o.size.z
                || o.bottom >= item.size.z
                || !overlap(&corners, &o.corners(), 0.05)
        });
        if !(clear_of_camera
            && clear_of_doors
            && clear_of_others
            && fits(&self.footprint, &corners, 0.0))
        {
            return None;
        }
        if item.material == self.materials.len() {
            if item.kind == ItemKind::Plant {
                // The pot, then the leaves (material + 1).
                let pot = palette_colour(rng, 0.3..0.9, 0.5);
                self.materials
                    .push(Material::new(Pattern::Plain, pot, pot, 1.0));
                let green = Vec3::new(0.12, 0.3, 0.08) * rng.random_range(0.6..1.4);
                self.materials.push(Material::new(
                    Pattern::Foliage,
                    green * 0.5,
                    green * Vec3::new(1.4, 1.3, 1.0),
                    rng.random_range(0.05..0.15),
                ));
            } else {
                self.materials.push(item_material(rng));
            }
        }
        self.items.push(item);
        Some(self.items.len() - 1)
    }

    /// Matching chairs along the long sides of table `table` (the side away from the
    /// wall for one `against_wall`), facing it.
    fn add_chairs(&mut self, rng: &mut StdRng, table: usize, against_wall: bool) {
        let t = self.items[table].clone();
        let size = chair_size(rng);
        let per_side = ((t.size.x / 0.6).floor() as usize).max(1);
        // One material for the set: the first chair placed adds it (`place`).
        let material = self.materials.len();
        let sides: &[f32] = if against_wall { &[1.0] } else { &[-1.0, 1.0] };
        for &side in sides {
            for k in 0..per_side {
                if rng.random_bool(0.2) {
                    continue;
                }
                let u = ((k as f32 + 0.5) / per_side as f32 - 0.5) * t.size.x;
                // Its front 2 cm under the top: clear of the legs, 3 cm in from its edge.
                let v = side * (t.size.y / 2.0 + size.y / 2.0 - 0.02);
                let centre = t.centre + Vec2::from_angle(t.yaw).rotate(Vec2::new(u, v));
                // Local +y, away from the back, towards the table.
                let yaw = if side < 0.0 {
                    t.yaw
                } else {
                    t.yaw + std::f32::consts::PI
                };
                let chair = Item {
                    kind: ItemKind::Chair,
                    centre,
                    size,
                    bottom: 0.0,
                    yaw,
                    material,
                };
                self.place(rng, chair, Some(table));
            }
        }
    }

    /// A low table in front of sofa `sofa`.
    fn add_low_table(&mut self, rng: &mut StdRng, sofa: usize) {
        let s = self.items[sofa].clone();
        let size = Vec3::new(
            rng.random_range(0.6..1.2f32).min(s.size.x),
            rng.random_range(0.4..0.7),
            rng.random_range(0.35..0.5),
        );
        let v = s.size.y / 2.0 + rng.random_range(0.3..0.5) + size.y / 2.0;
        let table = Item {
            kind: ItemKind::Table,
            centre: s.centre + Vec2::from_angle(s.yaw).rotate(Vec2::new(0.0, v)),
            size,
            bottom: 0.0,
            yaw: s.yaw,
            material: self.materials.len(),
        };
        self.place(rng, table, Some(sofa));
    }

    /// Bulkheads along up to three walls of a third of the rooms with a flat ceiling
    /// and no cavities: 0.1-0.45 m deep, 0.25-0.9 m out from the wall, along all of it
    /// or part, over the room's openings, doors and pictures and 0.3 m over the camera.
    pub(super) fn add_bulkheads(&mut self, rng: &mut StdRng) {
        if self.ceiling.slope != Vec2::ZERO || !self.cavities.is_empty() || !rng.random_bool(0.35) {
            return;
        }
        let n = self.footprint.len();
        let height = self.ceiling.height;
        let lowest = (self.camera.z + 0.3).max(2.1);
        for _ in 0..rng.random_range(1..4) {
            let wall = rng.random_range(0..n);
            let (a, b) = (self.footprint[wall], self.footprint[(wall + 1) % n]);
            let length = a.distance(b);
            let d = (b - a) / length;
            // Over every opening, door and picture of the room: it may meet them at a corner.
            let openings_top = self
                .openings
                .iter()
                .map(|o| o.top)
                .chain(self.decals.iter().map(|d| d.z1))
                .fold(0.0, f32::max);
            let drop = rng
                .random_range(0.15..0.45f32)
                .min(height - lowest)
                .min(height - openings_top - 0.05);
            let width = rng.random_range(0.25..0.9);
            let (u0, u1) = if rng.random_bool(0.6) {
                (0.0, length)
            } else {
                let part = rng.random_range(0.3..0.8) * length;
                let u0 = rng.random_range(0.0..length - part);
                (u0, u0 + part)
            };
            if drop < 0.1 {
                continue;
            }
            // Shrunk by 5 mm so that it stays inside the walls it meets.
            let item = Item {
                kind: ItemKind::Bulkhead,
                centre: a + d * ((u0 + u1) / 2.0) + Vec2::new(-d.y, d.x) * (width / 2.0 + 0.005),
                size: Vec3::new(u1 - u0 - 0.01, width, height + 0.01),
                bottom: height - drop,
                yaw: d.y.atan2(d.x),
                material: CEILING,
            };
            self.place(rng, item, None);
        }
    }

    /// A night table on either side of bed `bed`, against the wall, on most beds.
    fn add_night_tables(&mut self, rng: &mut StdRng, bed: usize) {
        let b = self.items[bed].clone();
        let size = Vec3::new(
            rng.random_range(0.35..0.55),
            rng.random_range(0.3..0.45),
            rng.random_range(0.45..0.65),
        );
        // One material for the pair: the first placed adds it (`place`).
        let material = self.materials.len();
        for side in [-1.0f32, 1.0] {
            if rng.random_bool(0.3) {
                continue;
            }
            let u = side * (b.size.x / 2.0 + 0.05 + size.x / 2.0);
            let v = -(b.size.y - size.y) / 2.0;
            let table = Item {
                kind: ItemKind::Cabinet,
                centre: b.centre + Vec2::from_angle(b.yaw).rotate(Vec2::new(u, v)),
                size,
                bottom: 0.0,
                yaw: b.yaw,
                material,
            };
            self.place(rng, table, Some(bed));
        }
    }

    /// Wall cabinets over counter `counter`, 0.35 m deep, 0.45 m above its worktop at
    /// least, their tops at `top` at most.
    fn add_wall_cabinet(&mut self, rng: &mut StdRng, counter: usize, top: f32) {
        let c = self.items[counter].clone();
        let depth = 0.35;
        let back = Vec2::from_angle(c.yaw).rotate(Vec2::new(0.0, -(c.size.y - depth) / 2.0));
        let top = rng.random_range(2.0..2.3f32).min(top);
        let cabinet = Item {
            kind: ItemKind::WallCabinet,
            centre: c.centre + back,
            size: Vec3::new(c.size.x, depth, top),
            bottom: top - rng.random_range(0.5..0.75f32).min(top - c.size.z - 0.45),
            yaw: c.yaw,
            material: c.material,
        };
        self.place(rng, cabinet, Some(counter));
    }

    /// Curtain panels beside some of the windows, hanging to the floor from just above
    /// them, one material for a window's pair.
    pub(super) fn add_curtains(&mut self, rng: &mut StdRng) {
        let n = self.footprint.len();
        let camera = self.camera.truncate();
        let windows: Vec<Opening> = self
            .openings
            .iter()
            .filter(|o| o.kind == OpeningKind::Window)
            .cloned()
            .collect();
        for o in windows {
            if !rng.random_bool(0.5) {
                continue;
            }
            let (a, b) = (self.footprint[o.wall], self.footprint[(o.wall + 1) % n]);
            let length = a.distance(b);
            let d = (b - a) / length;
            let inward = Vec2::new(-d.y, d.x);
            let top = (o.top + rng.random_range(0.1..0.3))
                .min(self.ceiling.at(a).min(self.ceiling.at(b)) - 0.05);
            let thickness = rng.random_range(0.04..0.1);
            let colour = palette_colour(rng, 0.3..0.95, 0.5);
            let material = self.materials.len();
            self.materials.push(Material::new(
                Pattern::Fabric,
                colour,
                colour * 0.8,
                rng.random_range(0.08..0.18),
            ));
            for side in [-1.0f32, 1.0] {
                let width = rng.random_range(0.25..0.6);
                // Over the window's edge by a third of the panel.
                let edge = if side < 0.0 { o.u0 } else { o.u1 };
                let u = edge + side * width / 6.0;
                let (lo, hi) = (u - width / 2.0, u + width / 2.0);
                let clear_of_decals = lo > 0.05
                    && hi < length - 0.05
                    && !self
                        .decals
                        .iter()
                        .any(|k| k.wall == o.wall && hi > k.u0 - 0.05 && lo < k.u1 + 0.05);
                let centre = a + d * u + inward * (0.06 + thickness / 2.0);
                let item = Item {
                    kind: ItemKind::Curtain,
                    centre,
                    size: Vec3::new(width, thickness, top),
                    bottom: 0.0,
                    yaw: d.y.atan2(d.x),
                    material,
                };
                let corners = item.corners();
                if clear_of_decals
                    && edge_distance(&corners, camera) > 0.5
                    && fits(&self.footprint, &corners, 0.0)
                {
                    self.items.push(item);
                }
            }
        }
    }

    /// A rug on the floor of about half the rooms, square to a wall, clear of the
    /// walls by 0.2 m.
    pub(super) fn add_rugs(&mut self, rng: &mut StdRng) {
        if !rng.random_bool(0.55) {
            return;
        }
        let n = self.footprint.len();
        for _ in 0..10 {
            let Some(centre) = random_point(rng, &self.footprint, 0.6) else {
                return;
            };
            let wall = rng.random_range(0..n);
            let d = self.footprint[(wall + 1) % n] - self.footprint[wall];
            let yaw = d.y.atan2(d.x);
            let half = Vec2::new(rng.random_range(0.6..1.8), rng.random_range(0.4..1.3));
            if !fits(&self.footprint, &turned_rect(centre, half, yaw), 0.2) {
                continue;
            }
            let colour = palette_colour(rng, 0.15..0.85, 0.7);
            let other = palette_colour(rng, 0.1..0.8, 0.7);
            let material = self.materials.len();
            self.materials.push(if rng.random_bool(0.5) {
                Material::new(Pattern::Fabric, colour, colour * 0.85, 40.0)
            } else {
                Material::new(Pattern::Painting, colour, other, rng.random_range(0.1..0.3))
            });
            let border_colour = palette_colour(rng, 0.1..0.8, 0.6);
            self.materials.push(Material::new(
                Pattern::Fabric,
                border_colour,
                border_colour * 0.85,
                40.0,
            ));
            self.rugs.push(Rug {
                centre,
                half,
                yaw,
                border: rng.random_range(0.0..0.2),
                material,
                border_material: material + 1,
            });
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Furniture keeps out of the camera's 0.4 m unless it hangs over its head; what
    /// stands on the floor, out of the floor in front of doors and openings and clear
    /// of every other piece, but chairs at their tables.
    #[test]
    fn furniture_keeps_clear_of_the_camera_the_doors_and_each_other() {
        let mut furnished = 0;
        for i in 0..80 {
            let seed = crate::synth::scene_seed(9, i);
            let room = Room::random(&mut StdRng::seed_from_u64(seed));
            let camera = room.camera.truncate();
            let zones = room.door_zones();
            let floor: Vec<&Item> = room
                .items
                .iter()
                .filter(|i| i.bottom == 0.0 && i.kind != ItemKind::Curtain)
                .collect();
            furnished += usize::from(floor.len() >= 4);
            for item in room.items.iter().filter(|i| i.kind != ItemKind::Curtain) {
                let c = item.corners();
                assert!(
                    item.bottom > room.camera.z + 0.3
                        || (!inside(&c, camera) && edge_distance(&c, camera) > 0.4),
                    "scene {seed}: {item:?} at the camera"
                );
                if item.bottom == 0.0 {
                    for zone in &zones {
                        assert!(!overlap(&c, zone, 0.0), "scene {seed}: {item:?} at a door");
                    }
                }
            }
            for (k, a) in floor.iter().enumerate() {
                for b in &floor[k + 1..] {
                    let at_table = matches!(
                        (a.kind, b.kind),
                        (ItemKind::Chair, ItemKind::Table) | (ItemKind::Table, ItemKind::Chair)
                    );
                    assert!(
                        at_table || !overlap(&a.corners(), &b.corners(), 0.0),
                        "scene {seed}: {a:?} and {b:?} overlap"
                    );
                }
            }
        }
        assert!(
            furnished >= 30,
            "{furnished} of 80 rooms with 4 pieces or more"
        );
    }
}
