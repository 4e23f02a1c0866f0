//! What a room is made of, as plain data that the mesh builder and the renderer
//! read: the footprint's family, the ceiling and its cavities, openings, wall decals,
//! furniture, rugs, lights, the sky, the materials by role and the [`Room`] that holds
//! them, with the lookups made in a built room. Apart from the random choices that
//! fill them in.

use glam::{Vec2, Vec3};

use super::outline::turned_rect;
use crate::synth::texture::Material;

/// The footprint families `synth` draws from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// A rectangle.
    Box,
    /// A rectangle with notches: L, T, U, Z and cross shapes.
    Manhattan,
    /// A star-shaped polygon with walls at any angle.
    Atlanta,
    /// A rectangle with one or two walls bowed into arcs, or a round room.
    Curved,
}

impl Shape {
    /// The lower-case name the scene's parameters record (`box`, `manhattan`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Shape::Box => "box",
            Shape::Manhattan => "manhattan",
            Shape::Atlanta => "atlanta",
            Shape::Curved => "curved",
        }
    }
}

/// A planar ceiling `z = height + slope . p`.
#[derive(Clone, Copy, Debug)]
pub struct Ceiling {
    /// Its height over the room's origin, metres above the floor.
    pub height: f32,
    /// Metres of rise per metre along x and y (zero: a flat ceiling).
    pub slope: Vec2,
}

impl Ceiling {
    /// The ceiling's height over floor point `p`, metres.
    pub fn at(&self, p: Vec2) -> f32 {
        self.height + self.slope.dot(p)
    }
}

/// A recess above the ceiling, cut out of it: part of the room's bounding surface.
#[derive(Clone, Debug)]
pub enum Cavity {
    /// A raised rectangular section (a stepped ceiling): its outline, counter-clockwise.
    Step {
        /// The section's corners on the floor plane, metres.
        outline: Vec<Vec2>,
        /// How far its flat top lies above the ceiling's highest point over the
        /// outline, metres.
        rise: f32,
    },
    /// A dome over a circular opening.
    Dome {
        /// The opening's centre on the floor plane, metres.
        centre: Vec2,
        /// The opening's radius, metres.
        radius: f32,
        /// The apex's height above the ceiling at `centre`, metres.
        rise: f32,
    },
}

/// What lies behind an opening.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OpeningKind {
    /// A doorway from the floor into a neighbouring room.
    Doorway,
    /// A window onto the bright outdoors (the sky and the ground, `Room::sky`).
    Window,
}

/// An opening in wall `wall` (the edge from footprint vertex `wall` to the next), from
/// `u0` to `u1` metres along it and from `bottom` (0 for a doorway, the sill for a
/// window) to `top` high. Behind it, a volume that spans `span` along the wall and
/// reaches `depth` behind it, `height` high: the neighbouring room or the outdoors.
#[derive(Clone, Debug)]
pub struct Opening {
    /// A doorway or a window.
    pub kind: OpeningKind,
    /// The wall: the edge from footprint vertex `wall` to the next.
    pub wall: usize,
    /// Where the opening starts along the wall, metres from its first vertex.
    pub u0: f32,
    /// Where it ends along the wall, metres from its first vertex.
    pub u1: f32,
    /// Its lower edge above the floor, metres (0 for a doorway).
    pub bottom: f32,
    /// Its upper edge above the floor, metres.
    pub top: f32,
    /// Where the volume behind starts and ends along the wall, metres.
    pub span: [f32; 2],
    /// How far the volume reaches behind the wall, metres.
    pub depth: f32,
    /// The height of the volume's ceiling above the floor, metres.
    pub height: f32,
}

/// What a [`Decal`] on a wall is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecalKind {
    /// A closed door, standing on the floor.
    Door,
    /// A picture hung on the wall.
    Picture,
}

/// A flat rectangle on wall `wall`, `u0..u1` along it and `z0..z1` high: a closed
/// door or a picture, its own material inside a frame `frame` wide.
#[derive(Clone, Debug)]
pub struct Decal {
    /// A door or a picture.
    pub kind: DecalKind,
    /// The wall: the edge from footprint vertex `wall` to the next.
    pub wall: usize,
    /// Where it starts along the wall, metres from its first vertex.
    pub u0: f32,
    /// Where it ends along the wall, metres from its first vertex.
    pub u1: f32,
    /// Its lower edge above the floor, metres (0 for a door).
    pub z0: f32,
    /// Its upper edge above the floor, metres.
    pub z1: f32,
    /// The width of its frame, metres.
    pub frame: f32,
    /// Its material inside the frame: an index into [`Room::materials`].
    pub material: usize,
    /// The frame's material: an index into [`Room::materials`].
    pub frame_material: usize,
}

/// The outdoors seen through the windows, by direction: zenith, horizon and ground
/// radiance.
#[derive(Clone, Copy, Debug)]
pub struct Sky {
    /// Radiance straight up, linear RGB.
    pub zenith: Vec3,
    /// Radiance at the horizon, linear RGB (also the daylight's colour).
    pub horizon: Vec3,
    /// Radiance of the ground, linear RGB.
    pub ground: Vec3,
}

/// What an [`Item`] is; each kind has its own shape in the mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItemKind {
    /// A box standing on the floor.
    Cabinet,
    /// A top on four legs.
    Table,
    /// A round pillar standing on the floor.
    Column,
    /// Open shelving: two sides, a back and boards about 0.4 m apart.
    Shelf,
    /// A seat with a back against the wall (local -y).
    Sofa,
    /// A mattress with a headboard against the wall (local -y).
    Bed,
    /// A potted plant: a pot and a bush of leaves above it.
    Plant,
    /// A curtain panel hanging to the floor beside a window.
    Curtain,
    /// A seat on four legs with a back (local -y).
    Chair,
    /// A kitchen counter against a wall: a base cabinet under a worktop.
    Counter,
    /// Cabinets on a wall over a counter.
    WallCabinet,
    /// A lowered band of ceiling along a wall (a soffit hiding ducts), up into the
    /// ceiling: not part of the room's layout, as in Structured3D's annotations.
    Bulkhead,
}

impl ItemKind {
    /// The lower-case name the scene's parameters record (`cabinet`, `wall cabinet`,
    /// ...).
    pub fn name(self) -> &'static str {
        match self {
            ItemKind::Cabinet => "cabinet",
            ItemKind::Table => "table",
            ItemKind::Column => "column",
            ItemKind::Shelf => "shelf",
            ItemKind::Sofa => "sofa",
            ItemKind::Bed => "bed",
            ItemKind::Plant => "plant",
            ItemKind::Curtain => "curtain",
            ItemKind::Chair => "chair",
            ItemKind::Counter => "counter",
            ItemKind::WallCabinet => "wall cabinet",
            ItemKind::Bulkhead => "bulkhead",
        }
    }
}

/// A piece of furniture: footprint `size.x` by `size.y` centred at `centre`, turned by
/// `yaw`, from `bottom` (0 for what stands on the floor) up to `size.z`.
#[derive(Clone, Debug)]
pub struct Item {
    /// What it is.
    pub kind: ItemKind,
    /// The footprint's centre on the floor plane, metres.
    pub centre: Vec2,
    /// The footprint's extents along its own x and y, and the height of its top above
    /// the floor, metres.
    pub size: Vec3,
    /// The height of its underside above the floor, metres (0: it stands on the floor).
    pub bottom: f32,
    /// Its turn about Z, radians, counter-clockwise seen from above.
    pub yaw: f32,
    /// Its material: an index into [`Room::materials`] (a plant's leaves take the next
    /// one).
    pub material: usize,
}

impl Item {
    /// The corners of its footprint.
    pub fn corners(&self) -> [Vec2; 4] {
        turned_rect(self.centre, self.size.truncate() / 2.0, self.yaw)
    }
}

/// A rug on the floor: `half` extents about `centre`, turned by `yaw`; its field of
/// `material` inside a border `border` wide of `border_material`.
#[derive(Clone, Debug)]
pub struct Rug {
    /// Its centre on the floor, metres.
    pub centre: Vec2,
    /// Half its extents along its own x and y, metres.
    pub half: Vec2,
    /// Its turn about Z, radians, counter-clockwise seen from above.
    pub yaw: f32,
    /// The border's width, metres.
    pub border: f32,
    /// The field's material: an index into [`Room::materials`].
    pub material: usize,
    /// The border's material: an index into [`Room::materials`].
    pub border_material: usize,
}

impl Rug {
    /// Room point `q` (on the floor) in the rug's own coordinates, if it lies on it.
    pub fn local(&self, q: Vec2) -> Option<Vec2> {
        let local = Vec2::from_angle(-self.yaw).rotate(q - self.centre);
        (local.abs().cmple(self.half).all()).then_some(local)
    }
}

/// Sunlight: parallel rays from `direction` (unit, towards the sun), reaching the
/// surfaces it sees through a window.
#[derive(Clone, Copy, Debug)]
pub struct Sun {
    /// Unit vector towards the sun.
    pub direction: Vec3,
    /// Its colour, linear RGB: a warm white, red 1.
    pub colour: Vec3,
    /// The irradiance it gives a surface facing it, times `colour`.
    pub power: f32,
}

/// A point light: under a ceiling lamp (shining mostly downwards), or just inside a
/// window (daylight, every way).
#[derive(Clone, Copy, Debug)]
pub struct Light {
    /// Where it is, metres.
    pub position: Vec3,
    /// Its colour, linear RGB.
    pub colour: Vec3,
    /// Its intensity: a surface facing it at distance d gets `power / d²` times
    /// `colour` (before a ceiling lamp's downward lobe).
    pub power: f32,
    /// A ceiling lamp, shining mostly downwards; else a window's daylight, shining
    /// every way.
    pub ceiling_lamp: bool,
}

/// The floor's material. This and the constants after it index [`Room::materials`] by
/// role; decals, items and rugs index further into it.
pub const FLOOR: usize = 0;
/// The walls' material.
pub const WALL: usize = 1;
/// The ceiling's material (cavities included).
pub const CEILING: usize = 2;
/// The lamps' emissive material.
pub const LAMP: usize = 3;
/// The floor of the rooms behind doorways.
pub const NEIGHBOUR_FLOOR: usize = 4;
/// The walls of the rooms behind doorways.
pub const NEIGHBOUR_WALL: usize = 5;
/// The ceiling of the rooms behind doorways.
pub const NEIGHBOUR_CEILING: usize = 6;
/// The outdoors behind windows: its radiance comes from [`Room::sky`].
pub const OUTDOORS: usize = 7;
/// Baseboards and door frames.
pub const TRIM: usize = 8;
/// Kitchen worktops: stone or laminate, one for the room.
pub const WORKTOP: usize = 9;

/// Everything a scene is made of, in the room's frame.
#[derive(Clone, Debug)]
pub struct Room {
    /// The footprint's family.
    pub shape: Shape,
    /// The floor polygon's corners, metres, counter-clockwise seen from above.
    pub footprint: Vec<Vec2>,
    /// The ceiling plane.
    pub ceiling: Ceiling,
    /// Recesses cut into the ceiling.
    pub cavities: Vec<Cavity>,
    /// Doorways and windows.
    pub openings: Vec<Opening>,
    /// Closed doors and pictures on the walls.
    pub decals: Vec<Decal>,
    /// Furniture, curtains, columns and bulkheads.
    pub items: Vec<Item>,
    /// Rugs on the floor.
    pub rugs: Vec<Rug>,
    /// Ceiling lamps and windows' daylight.
    pub lights: Vec<Light>,
    /// Sunlight through a window, on a clear day.
    pub sun: Option<Sun>,
    /// Every material of the scene: first by role ([`FLOOR`] .. [`WORKTOP`]), then
    /// those of decals, items and rugs.
    pub materials: Vec<Material>,
    /// The camera's position (its height above the floor in z).
    pub camera: Vec3,
    /// The camera's heading: the room is seen turned by -yaw about the camera.
    pub yaw: f32,
    /// Height of the baseboards (0: none).
    pub baseboard: f32,
    /// The outdoors seen through the windows.
    pub sky: Sky,
    /// Light reaching every surface from beyond the room (before occlusion).
    pub ambient: f32,
    /// Bounces of indirect light the render adds (0: the ambient light alone).
    pub bounces: u32,
}

impl Room {
    /// The lowest the ceiling comes over the footprint.
    pub fn lowest_ceiling(&self) -> f32 {
        self.footprint
            .iter()
            .map(|&p| self.ceiling.at(p))
            .fold(f32::INFINITY, f32::min)
    }

    /// The decal at room point `q`, if it lies on one, and how far along its wall.
    pub fn decal_at(&self, q: Vec3) -> Option<(&Decal, f32)> {
        let n = self.footprint.len();
        self.decals.iter().find_map(|d| {
            let (a, b) = (self.footprint[d.wall], self.footprint[(d.wall + 1) % n]);
            let along = (b - a).normalize();
            let rel = q.truncate() - a;
            let u = rel.dot(along);
            let on = rel.perp_dot(along).abs() < 0.01
                && (d.u0..d.u1).contains(&u)
                && (d.z0..d.z1).contains(&q.z);
            on.then_some((d, u))
        })
    }

    /// The neighbouring room's footprint: along the wall, then behind it.
    pub fn neighbour_outline(&self, o: &Opening) -> [Vec2; 4] {
        let n = self.footprint.len();
        let (a, b) = (self.footprint[o.wall], self.footprint[(o.wall + 1) % n]);
        let d = (b - a).normalize();
        let outward = Vec2::new(d.y, -d.x);
        let at = |u: f32, s: f32| a + d * u + outward * s;
        [
            at(o.span[0], 0.0),
            at(o.span[1], 0.0),
            at(o.span[1], o.depth),
            at(o.span[0], o.depth),
        ]
    }

    /// The rug at room point `q` on the floor, if any: its material there, and the point
    /// in its own coordinates.
    pub fn rug_at(&self, q: Vec3) -> Option<(usize, Vec2)> {
        if q.z.abs() > 1e-3 {
            return None;
        }
        self.rugs.iter().find_map(|r| {
            let local = r.local(q.truncate())?;
            let in_border = (r.half - local.abs()).min_element() < r.border;
            Some((
                if in_border {
                    r.border_material
                } else {
                    r.material
                },
                local,
            ))
        })
    }
}
