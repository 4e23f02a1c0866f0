//! Triangle meshes of a [`Room`]: the closed layout (floor, walls, ceiling with its
//! cavities: the room's bounding surfaces, outward) and the scene that is rendered
//! (the same with doorways and windows cut, the neighbouring rooms and the outdoors
//! behind them, furniture, lamps), with a material per face.

use glam::{Vec2, Vec3};

use crate::error::{Error, Result};
use crate::geometry::mesh::{CUBOID_QUADS, TriangleMesh};
use crate::geometry::polygon;
use crate::synth::room::{
    CEILING, Cavity, FLOOR, ItemKind, LAMP, NEIGHBOUR_CEILING, NEIGHBOUR_FLOOR, NEIGHBOUR_WALL,
    OUTDOORS, OpeningKind, Room, WALL, WORKTOP,
};

/// A mesh under construction, a material per face.
#[derive(Default)]
pub struct Builder {
    /// Vertex positions, room frame (floor at z = 0, metres).
    pub verts: Vec<Vec3>,
    /// Triangles as indices into `verts`, counter-clockwise seen from the side they face.
    pub faces: Vec<[u32; 3]>,
    /// Each face's material: an index into [`Room::materials`].
    pub materials: Vec<usize>,
}

impl Builder {
    fn vert(&mut self, p: Vec3) -> u32 {
        self.verts.push(p);
        (self.verts.len() - 1) as u32
    }

    fn tri(&mut self, f: [u32; 3], material: usize) {
        self.faces.push(f);
        self.materials.push(material);
    }

    /// Two triangles (a, b, c), (a, c, d): counter-clockwise seen from the side the
    /// quad faces.
    fn quad(&mut self, [a, b, c, d]: [u32; 4], material: usize) {
        self.tri([a, b, c], material);
        self.tri([a, c, d], material);
    }

    /// A planar polygon (outer ring and hole rings of existing vertices), its
    /// triangles turned to face `normal`; `project` maps its points into the plane.
    fn polygon(
        &mut self,
        rings: &[&[u32]],
        normal: Vec3,
        project: impl Fn(Vec3) -> Vec2,
        material: usize,
    ) -> Result<()> {
        let ids: Vec<u32> = rings.iter().flat_map(|r| r.iter().copied()).collect();
        let flat: Vec<f64> = ids
            .iter()
            .flat_map(|&i| {
                let p = project(self.verts[i as usize]);
                [f64::from(p.x), f64::from(p.y)]
            })
            .collect();
        let mut holes = Vec::new();
        let mut start = 0;
        for r in &rings[..rings.len() - 1] {
            start += r.len();
            holes.push(start);
        }
        let tris = earcutr::earcut(&flat, &holes, 2).map_err(|e| Error::Input {
            name: "synthetic room".into(),
            message: format!("a polygon cannot be triangulated: {e:?}"),
        })?;
        for t in tris.chunks(3) {
            let [a, b, c] = [ids[t[0]], ids[t[1]], ids[t[2]]];
            let [pa, pb, pc] = [a, b, c].map(|i| self.verts[i as usize]);
            if (pb - pa).cross(pc - pa).dot(normal) >= 0.0 {
                self.tri([a, b, c], material);
            } else {
                self.tri([a, c, b], material);
            }
        }
        Ok(())
    }

    /// A box of half extents `half` about `centre`, turned by `yaw` about z, outward.
    fn cuboid(&mut self, centre: Vec3, half: Vec3, yaw: f32, material: usize) {
        let (s, c) = yaw.sin_cos();
        let v: Vec<u32> = (0..8)
            .map(|i| {
                let l = Vec3::new(
                    if i & 1 == 0 { -half.x } else { half.x },
                    if i & 2 == 0 { -half.y } else { half.y },
                    if i & 4 == 0 { -half.z } else { half.z },
                );
                self.vert(centre + Vec3::new(c * l.x - s * l.y, s * l.x + c * l.y, l.z))
            })
            .collect();
        for q in CUBOID_QUADS {
            self.quad(q.map(|i| v[i as usize]), material);
        }
    }

    /// A closed vertical cylinder standing on `base`.
    fn cylinder(&mut self, base: Vec3, radius: f32, height: f32, material: usize) {
        const SIDES: usize = 20;
        let ring = |b: &mut Self, z: f32| -> Vec<u32> {
            (0..SIDES)
                .map(|i| {
                    let d = Vec2::from_angle(i as f32 * std::f32::consts::TAU / SIDES as f32);
                    b.vert(base + (d * radius).extend(z))
                })
                .collect()
        };
        let (lo, hi) = (ring(self, 0.0), ring(self, height));
        let (bottom, top) = (self.vert(base), self.vert(base + Vec3::Z * height));
        for i in 0..SIDES {
            let j = (i + 1) % SIDES;
            self.quad([lo[i], lo[j], hi[j], hi[i]], material);
            self.tri([top, hi[i], hi[j]], material);
            self.tri([bottom, lo[j], lo[i]], material);
        }
    }

    /// The finished mesh with every vertex moved by `transform` (e.g. into the camera
    /// frame); the materials are dropped.
    pub fn into_mesh(self, transform: impl Fn(Vec3) -> Vec3) -> TriangleMesh {
        TriangleMesh {
            verts: self
                .verts
                .into_iter()
                .map(|v| transform(v).to_array())
                .collect(),
            faces: self.faces,
        }
    }
}

/// Side walls from the ring `lo` up to `hi` (same length, counter-clockwise from
/// above): outward from the ring's inside.
fn band(b: &mut Builder, lo: &[u32], hi: &[u32], material: usize) {
    let n = lo.len();
    for i in 0..n {
        let j = (i + 1) % n;
        b.quad([lo[i], lo[j], hi[j], hi[i]], material);
    }
}

/// The room's bounding surfaces; with `openings`, the walls have their doorways and
/// windows cut.
fn shell(room: &Room, b: &mut Builder, openings: bool) -> Result<()> {
    let ring = &room.footprint;
    let n = ring.len();
    let xy = |p: Vec3| p.truncate();
    let floor: Vec<u32> = ring.iter().map(|p| b.vert(p.extend(0.0))).collect();
    let top: Vec<u32> = ring
        .iter()
        .map(|&p| b.vert(p.extend(room.ceiling.at(p))))
        .collect();
    b.polygon(&[&floor], -Vec3::Z, xy, FLOOR)?;
    for i in 0..n {
        let j = (i + 1) % n;
        let opening = room.openings.iter().find(|o| openings && o.wall == i);
        let Some(o) = opening else {
            b.quad([floor[i], floor[j], top[j], top[i]], WALL);
            continue;
        };
        let (a, c) = (ring[i], ring[j]);
        let d = (c - a).normalize();
        let at = |u: f32, z: f32| (a + d * u).extend(z);
        let hole = [
            b.vert(at(o.u0, o.bottom)),
            b.vert(at(o.u0, o.top)),
            b.vert(at(o.u1, o.top)),
            b.vert(at(o.u1, o.bottom)),
        ];
        let outward = Vec3::new(d.y, -d.x, 0.0);
        let along_wall = |p: Vec3| Vec2::new((p.truncate() - a).dot(d), p.z);
        if o.bottom == 0.0 {
            // A doorway or French window: a notch from the floor.
            let outline = [
                floor[i], hole[0], hole[1], hole[2], hole[3], floor[j], top[j], top[i],
            ];
            b.polygon(&[&outline], outward, along_wall, WALL)?;
        } else {
            let outline = [floor[i], floor[j], top[j], top[i]];
            b.polygon(&[&outline, &hole], outward, along_wall, WALL)?;
        }
    }
    let mut rims = Vec::new();
    for cavity in &room.cavities {
        let outline: Vec<Vec2> = match cavity {
            Cavity::Step { outline, .. } => polygon::ccw(outline),
            Cavity::Dome { centre, radius, .. } => (0..32)
                .map(|k| {
                    *centre + Vec2::from_angle(k as f32 * std::f32::consts::TAU / 32.0) * *radius
                })
                .collect(),
        };
        let rim: Vec<u32> = outline
            .iter()
            .map(|&p| b.vert(p.extend(room.ceiling.at(p))))
            .collect();
        match cavity {
            Cavity::Step { rise, .. } => {
                let lid = outline
                    .iter()
                    .map(|&p| room.ceiling.at(p))
                    .fold(f32::NEG_INFINITY, f32::max)
                    + rise;
                let upper: Vec<u32> = outline.iter().map(|p| b.vert(p.extend(lid))).collect();
                band(b, &rim, &upper, CEILING);
                b.polygon(&[&upper], Vec3::Z, xy, CEILING)?;
            }
            Cavity::Dome {
                centre,
                radius,
                rise,
            } => {
                const RINGS: usize = 8;
                let base = room.ceiling.at(*centre);
                let mut lower = rim.clone();
                for k in 1..RINGS {
                    let theta = k as f32 / RINGS as f32 * std::f32::consts::FRAC_PI_2;
                    let r = radius * theta.cos();
                    let z = base + rise * theta.sin();
                    let upper: Vec<u32> = (0..32)
                        .map(|m| {
                            let d = Vec2::from_angle(m as f32 * std::f32::consts::TAU / 32.0);
                            b.vert((*centre + d * r).extend(z))
                        })
                        .collect();
                    band(b, &lower, &upper, CEILING);
                    lower = upper;
                }
                let apex = b.vert(centre.extend(base + rise));
                for m in 0..32 {
                    b.tri([lower[m], lower[(m + 1) % 32], apex], CEILING);
                }
            }
        }
        rims.push(rim);
    }
    let mut rings: Vec<&[u32]> = vec![&top];
    rings.extend(rims.iter().map(Vec::as_slice));
    // earcut takes the outer ring first, then the holes.
    b.polygon(&rings, Vec3::Z, xy, CEILING)
}

/// The closed layout mesh: floor, walls, ceiling and its cavities, outward.
pub fn layout(room: &Room) -> Result<Builder> {
    let mut b = Builder::default();
    shell(room, &mut b, false)?;
    Ok(b)
}

/// Everything the camera can see, a material per face.
pub fn scene(room: &Room) -> Result<Builder> {
    let mut b = Builder::default();
    shell(room, &mut b, true)?;
    for o in &room.openings {
        let c = room.neighbour_outline(o);
        let floor = c.map(|p| b.vert(p.extend(0.0)));
        let ceiling = c.map(|p| b.vert(p.extend(o.height)));
        let [floor_material, ceiling_material, wall_material] = match o.kind {
            OpeningKind::Doorway => [NEIGHBOUR_FLOOR, NEIGHBOUR_CEILING, NEIGHBOUR_WALL],
            OpeningKind::Window => [OUTDOORS; 3],
        };
        b.quad([floor[0], floor[3], floor[2], floor[1]], floor_material);
        b.quad(
            [ceiling[0], ceiling[1], ceiling[2], ceiling[3]],
            ceiling_material,
        );
        // Its three walls away from ours (the shared one is our wall's back).
        for k in 1..4 {
            let l = (k + 1) % 4;
            b.quad([floor[k], floor[l], ceiling[l], ceiling[k]], wall_material);
        }
    }
    for item in &room.items {
        let m = item.material;
        let c = item.centre;
        let s = item.size;
        let at = |u: f32, v: f32| {
            let (sn, cs) = item.yaw.sin_cos();
            c + Vec2::new(cs * u - sn * v, sn * u + cs * v)
        };
        match item.kind {
            ItemKind::Cabinet | ItemKind::Curtain => {
                b.cuboid(c.extend(s.z / 2.0), s / 2.0, item.yaw, m)
            }
            ItemKind::WallCabinet | ItemKind::Bulkhead => {
                let high = s.z - item.bottom;
                b.cuboid(
                    c.extend(item.bottom + high / 2.0),
                    Vec3::new(s.x / 2.0, s.y / 2.0, high / 2.0),
                    item.yaw,
                    m,
                )
            }
            // A base cabinet set back under a worktop that overhangs its front.
            ItemKind::Counter => {
                let slab = 0.04;
                let base = Vec3::new(s.x / 2.0, s.y / 2.0 - 0.03, (s.z - slab) / 2.0);
                b.cuboid(at(0.0, -0.03).extend(base.z), base, item.yaw, m);
                b.cuboid(
                    c.extend(s.z - slab / 2.0),
                    Vec3::new(s.x / 2.0, s.y / 2.0, slab / 2.0),
                    item.yaw,
                    WORKTOP,
                );
            }
            ItemKind::Chair => {
                let (seat, slab) = (0.45f32.min(s.z / 2.0), 0.05);
                b.cuboid(
                    c.extend(seat - slab / 2.0),
                    Vec3::new(s.x / 2.0, s.y / 2.0, slab / 2.0),
                    item.yaw,
                    m,
                );
                let back = at(0.0, -s.y / 2.0 + 0.02);
                b.cuboid(
                    back.extend((seat + s.z) / 2.0),
                    Vec3::new(s.x / 2.0, 0.02, (s.z - seat) / 2.0),
                    item.yaw,
                    m,
                );
                let leg = Vec3::new(0.02, 0.02, (seat - slab) / 2.0);
                for (i, j) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let p = at(i * (s.x / 2.0 - 0.03), j * (s.y / 2.0 - 0.03));
                    b.cuboid(p.extend(leg.z), leg, item.yaw, m);
                }
            }
            ItemKind::Column => b.cylinder(c.extend(0.0), s.x / 2.0, s.z, m),
            ItemKind::Table => {
                let slab = 0.04;
                b.cuboid(
                    c.extend(s.z - slab / 2.0),
                    Vec3::new(s.x / 2.0, s.y / 2.0, slab / 2.0),
                    item.yaw,
                    m,
                );
                let leg = Vec3::new(0.03, 0.03, (s.z - slab) / 2.0);
                for (i, j) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let p = at(i * (s.x / 2.0 - 0.06), j * (s.y / 2.0 - 0.06));
                    b.cuboid(p.extend(leg.z), leg, item.yaw, m);
                }
            }
            ItemKind::Shelf => {
                let board = 0.02;
                for side in [-1.0, 1.0] {
                    let p = at(side * (s.x / 2.0 - board / 2.0), 0.0);
                    b.cuboid(
                        p.extend(s.z / 2.0),
                        Vec3::new(board / 2.0, s.y / 2.0, s.z / 2.0),
                        item.yaw,
                        m,
                    );
                }
                let shelves = (s.z / 0.4).floor().max(2.0) as usize;
                for k in 0..=shelves {
                    let z = (k as f32 * (s.z - board) / shelves as f32) + board / 2.0;
                    b.cuboid(
                        c.extend(z),
                        Vec3::new(s.x / 2.0 - board, s.y / 2.0, board / 2.0),
                        item.yaw,
                        m,
                    );
                }
                let back = at(0.0, -s.y / 2.0 + 0.005);
                b.cuboid(
                    back.extend(s.z / 2.0),
                    Vec3::new(s.x / 2.0, 0.005, s.z / 2.0),
                    item.yaw,
                    m,
                );
            }
            // A seat or mattress, and a back or headboard against the wall.
            ItemKind::Sofa | ItemKind::Bed => {
                let (seat, back) = if item.kind == ItemKind::Sofa {
                    (0.45, 0.1)
                } else {
                    (0.5, 0.03)
                };
                b.cuboid(
                    c.extend(seat / 2.0),
                    Vec3::new(s.x / 2.0, s.y / 2.0, seat / 2.0),
                    item.yaw,
                    m,
                );
                let at_wall = at(0.0, -s.y / 2.0 + back);
                b.cuboid(
                    at_wall.extend(s.z / 2.0),
                    Vec3::new(s.x / 2.0, back, s.z / 2.0),
                    item.yaw,
                    m,
                );
            }
            ItemKind::Plant => {
                let pot = (0.3 * s.z).min(0.4);
                b.cylinder(c.extend(0.0), s.x * 0.3, pot, m);
                b.cylinder(c.extend(pot), s.x / 2.0, s.z - pot, m + 1);
            }
        }
    }
    for light in &room.lights {
        let p = light.position.truncate();
        let half = Vec2::splat(0.15);
        let lowest = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(i, j)| room.ceiling.at(p + Vec2::new(i, j) * half))
            .fold(f32::INFINITY, f32::min);
        b.cuboid(p.extend(lowest - 0.03), half.extend(0.02), 0.0, LAMP);
    }
    Ok(b)
}
