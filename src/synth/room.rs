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

use glam::{Vec2, Vec3};
use rand::Rng;
use rand::rngs::StdRng;

use crate::synth::texture::{Material, Pattern};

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
    pub height: f32,
    pub slope: Vec2,
}

impl Ceiling {
    pub fn at(&self, p: Vec2) -> f32 {
        self.height + self.slope.dot(p)
    }
}

/// A recess above the ceiling, cut out of it: part of the room's bounding surface.
#[derive(Clone, Debug)]
pub enum Cavity {
    /// A raised rectangular section (a stepped ceiling): its outline, counter-clockwise.
    Step { outline: Vec<Vec2>, rise: f32 },
    /// A dome over a circular opening.
    Dome {
        centre: Vec2,
        radius: f32,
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
    pub kind: OpeningKind,
    pub wall: usize,
    pub u0: f32,
    pub u1: f32,
    pub bottom: f32,
    pub top: f32,
    pub span: [f32; 2],
    pub depth: f32,
    pub height: f32,
}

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
    pub kind: DecalKind,
    pub wall: usize,
    pub u0: f32,
    pub u1: f32,
    pub z0: f32,
    pub z1: f32,
    pub frame: f32,
    pub material: usize,
    pub frame_material: usize,
}

/// The outdoors seen through the windows, by direction: zenith, horizon and ground
/// radiance.
#[derive(Clone, Copy, Debug)]
pub struct Sky {
    pub zenith: Vec3,
    pub horizon: Vec3,
    pub ground: Vec3,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ItemKind {
    Cabinet,
    Table,
    Column,
    Shelf,
    Sofa,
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
    pub kind: ItemKind,
    pub centre: Vec2,
    pub size: Vec3,
    pub bottom: f32,
    pub yaw: f32,
    pub material: usize,
}

impl Item {
    /// The corners of its footprint.
    pub fn corners(&self) -> [Vec2; 4] {
        turned_rect(self.centre, self.size.truncate() / 2.0, self.yaw)
    }
}

/// The corners, counter-clockwise, of a rectangle of `half` extents about `centre`
/// turned by `yaw`.
fn turned_rect(centre: Vec2, half: Vec2, yaw: f32) -> [Vec2; 4] {
    let (s, c) = yaw.sin_cos();
    let (ax, ay) = (Vec2::new(c, s), Vec2::new(-s, c));
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .map(|(i, j)| centre + ax * (i * half.x) + ay * (j * half.y))
}

/// A rug on the floor: `half` extents about `centre`, turned by `yaw`; its field of
/// `material` inside a border `border` wide of `border_material`.
#[derive(Clone, Debug)]
pub struct Rug {
    pub centre: Vec2,
    pub half: Vec2,
    pub yaw: f32,
    pub border: f32,
    pub material: usize,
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
    pub direction: Vec3,
    pub colour: Vec3,
    pub power: f32,
}

/// A point light: under a ceiling lamp (shining mostly downwards), or just inside a
/// window (daylight, every way).
#[derive(Clone, Copy, Debug)]
pub struct Light {
    pub position: Vec3,
    pub colour: Vec3,
    pub power: f32,
    pub ceiling_lamp: bool,
}

/// Materials by role; items index further into [`Room::materials`].
pub const FLOOR: usize = 0;
pub const WALL: usize = 1;
pub const CEILING: usize = 2;
pub const LAMP: usize = 3;
pub const NEIGHBOUR_FLOOR: usize = 4;
pub const NEIGHBOUR_WALL: usize = 5;
pub const NEIGHBOUR_CEILING: usize = 6;
/// The outdoors behind windows: its radiance comes from [`Room::sky`].
pub const OUTDOORS: usize = 7;
/// Baseboards and door frames.
pub const TRIM: usize = 8;
/// Kitchen worktops: stone or laminate, one for the room.
pub const WORKTOP: usize = 9;

/// Floor areas (m², log-uniform) of rectangular rooms, from a small bathroom to a
/// large living room, and of the bounding rectangle of Manhattan ones.
const BOX_AREA: std::ops::Range<f32> = 4.0..40.0;
/// Bounces of indirect light rendered: each carries the last one's light times the
/// surfaces' albedo (below 1), so each adds less than the one before.
const BOUNCES: u32 = 2;
/// The share of the ambient light kept beside the bounces: what comes from beyond the
/// room (the rest of the home, doorways); the bounces give the rest of the fill light.
const AMBIENT_SHARE: f32 = 0.5;
const MANHATTAN_AREA: std::ops::Range<f32> = 12.0..60.0;

/// How far the volume behind an opening stays from the ends of its wall, metres.
const SIDE_CLEARANCE: f32 = 0.05;

/// Everything a scene is made of, in the room's frame.
#[derive(Clone, Debug)]
pub struct Room {
    pub shape: Shape,
    /// Counter-clockwise seen from above.
    pub footprint: Vec<Vec2>,
    pub ceiling: Ceiling,
    pub cavities: Vec<Cavity>,
    pub openings: Vec<Opening>,
    pub decals: Vec<Decal>,
    pub items: Vec<Item>,
    pub rugs: Vec<Rug>,
    pub lights: Vec<Light>,
    pub sun: Option<Sun>,
    pub materials: Vec<Material>,
    /// The camera's position (its height above the floor in z).
    pub camera: Vec3,
    /// The camera's heading: the room is seen turned by -yaw about the camera.
    pub yaw: f32,
    /// Height of the baseboards (0: none).
    pub baseboard: f32,
    pub sky: Sky,
    /// Light reaching every surface from beyond the room (before occlusion).
    pub ambient: f32,
    /// Bounces of indirect light the render adds (0: the ambient light alone).
    pub bounces: u32,
}

/// Sides of a rectangle of floor area log-uniform in `area` (m²) and aspect ratio
/// uniform in 1-`max_aspect`, in random order.
fn sides(rng: &mut StdRng, area: std::ops::Range<f32>, max_aspect: f32) -> (f32, f32) {
    let a = rng.random_range(area.start.ln()..area.end.ln()).exp();
    let r = rng.random_range(1.0..max_aspect);
    let (long, short) = ((a * r).sqrt(), (a / r).sqrt());
    if rng.random_bool(0.5) {
        (long, short)
    } else {
        (short, long)
    }
}

fn rect(w: f32, d: f32) -> Vec<Vec2> {
    let (x, y) = (w / 2.0, d / 2.0);
    vec![
        Vec2::new(-x, -y),
        Vec2::new(x, -y),
        Vec2::new(x, y),
        Vec2::new(-x, y),
    ]
}

/// A rectangle with notches cut into its corners or the middle of a side.
fn manhattan(rng: &mut StdRng) -> Vec<Vec2> {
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
fn atlanta(rng: &mut StdRng) -> Vec<Vec2> {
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
fn curved(rng: &mut StdRng) -> Vec<Vec2> {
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
fn fits(poly: &[Vec2], shape: &[Vec2], margin: f32) -> bool {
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
fn overlap(a: &[Vec2], b: &[Vec2], margin: f32) -> bool {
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

fn random_point(rng: &mut StdRng, poly: &[Vec2], clearance: f32) -> Option<Vec2> {
    let lo = poly.iter().copied().reduce(Vec2::min)?;
    let hi = poly.iter().copied().reduce(Vec2::max)?;
    (0..200).find_map(|_| {
        let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
        (inside(poly, p) && edge_distance(poly, p) >= clearance).then_some(p)
    })
}

fn palette_colour(rng: &mut StdRng, value: std::ops::Range<f32>, saturation: f32) -> Vec3 {
    let hue = rng.random_range(0.0..6.0f32);
    let v = rng.random_range(value);
    let s = rng.random_range(0.0..saturation);
    let channel = |offset: f32| {
        let k = (hue + offset) % 6.0;
        v * (1.0 - s * (k.min(4.0 - k).clamp(0.0, 1.0)))
    };
    Vec3::new(channel(5.0), channel(3.0), channel(1.0))
}

fn floor_material(rng: &mut StdRng) -> Material {
    match rng.random_range(0..20) {
        0..=10 => {
            let base = Vec3::new(0.45, 0.28, 0.14) * rng.random_range(0.6..1.4);
            let gloss = if rng.random_bool(0.5) {
                rng.random_range(0.03..0.1)
            } else {
                0.0
            };
            Material::new(
                Pattern::Planks,
                base,
                base * 0.7,
                rng.random_range(0.12..0.25),
            )
            .with_gloss(gloss)
        }
        11..=15 => {
            let base = palette_colour(rng, 0.5..0.9, 0.2);
            let gloss = if rng.random_bool(0.65) {
                rng.random_range(0.05..0.15)
            } else {
                0.0
            };
            Material::new(Pattern::Tiles, base, base * 0.6, rng.random_range(0.3..0.7))
                .with_gloss(gloss)
        }
        _ => {
            let base = palette_colour(rng, 0.2..0.6, 0.5);
            Material::new(Pattern::Carpet, base, base * 0.8, 1.0)
        }
    }
}

/// Walls are mostly painted plaster in light, nearly neutral colours, as in homes;
/// a few are coloured or papered.
fn wall_material(rng: &mut StdRng) -> Material {
    match rng.random_range(0..20) {
        0..=15 => {
            let base = palette_colour(rng, 0.72..0.95, 0.12);
            Material::new(Pattern::Plaster, base, base, 1.0)
        }
        16..=18 => {
            let base = palette_colour(rng, 0.5..0.9, 0.35);
            Material::new(Pattern::Plaster, base, base, 1.0)
        }
        _ => {
            let base = palette_colour(rng, 0.6..0.95, 0.25);
            let other = palette_colour(rng, 0.5..0.9, 0.25);
            Material::new(Pattern::Stripes, base, other, rng.random_range(0.05..0.3))
        }
    }
}

/// A door leaf: painted, or wood.
fn door_material(rng: &mut StdRng) -> Material {
    if rng.random_bool(0.6) {
        let base = palette_colour(rng, 0.6..0.95, 0.1);
        Material::new(Pattern::Plain, base, base, 1.0)
    } else {
        let base = Vec3::new(0.45, 0.28, 0.14) * rng.random_range(0.6..1.4);
        Material::new(Pattern::Planks, base, base * 0.8, 2.5)
    }
}

/// The sky, the horizon and the ground as a window frames them: daylight far
/// brighter than the lamp-lit room (a few times its mean radiance).
fn sky(rng: &mut StdRng) -> Sky {
    let brightness = rng.random_range(3.0..10.0);
    let overcast = rng.random_range(0.0..1.0f32);
    let blue = Vec3::new(0.45, 0.65, 1.0).lerp(Vec3::splat(0.9), overcast);
    // Lawn, trees, paving or the buildings across the street.
    let ground = [
        Vec3::new(0.30, 0.45, 0.20),
        Vec3::new(0.22, 0.32, 0.18),
        Vec3::new(0.50, 0.48, 0.45),
        Vec3::new(0.55, 0.50, 0.42),
    ][rng.random_range(0..4)]
        * rng.random_range(0.7..1.3);
    Sky {
        zenith: blue * brightness,
        horizon: Vec3::new(1.0, 0.98, 0.95) * brightness * 1.2,
        ground: ground * brightness,
    }
}

/// A chair's footprint and the height of its back.
fn chair_size(rng: &mut StdRng) -> Vec3 {
    let w = rng.random_range(0.4..0.55);
    Vec3::new(w, w, rng.random_range(0.8..1.0))
}

fn item_material(rng: &mut StdRng) -> Material {
    let base = palette_colour(rng, 0.15..0.9, 0.7);
    match rng.random_range(0..3) {
        0 => Material::new(
            Pattern::Planks,
            base,
            base * 0.75,
            rng.random_range(0.05..0.15),
        ),
        1 => Material::new(
            Pattern::Checker,
            base,
            base * 0.8,
            rng.random_range(0.05..0.2),
        ),
        _ => Material::new(Pattern::Plain, base, base, 1.0),
    }
}

impl Room {
    /// The lowest the ceiling comes over the footprint.
    pub fn lowest_ceiling(&self) -> f32 {
        self.footprint
            .iter()
            .map(|&p| self.ceiling.at(p))
            .fold(f32::INFINITY, f32::min)
    }

    /// A random room; every random choice comes from `rng`.
    pub fn random(rng: &mut StdRng) -> Self {
        // Shares after the corner counts of real layouts (README, `pano-gpu synth`).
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

    fn add_cavities(&mut self, rng: &mut StdRng) {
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

    fn add_openings(&mut self, rng: &mut StdRng) {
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
    fn add_decals(&mut self, rng: &mut StdRng) {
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

    /// Furniture after what the room is for, then a few pieces of any kind: in a
    /// furnished Structured3D view half the pixels and more lie in front of the layout,
    /// where the 0-8 pieces placed anywhere before gave 4% of a view (README, `pano-gpu
    /// synth`). Tables get chairs, sofas a low table, beds night tables, counters wall
    /// cabinets.
    fn add_items(&mut self, rng: &mut StdRng) {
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
    fn add_bulkheads(&mut self, rng: &mut StdRng) {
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
    fn add_curtains(&mut self, rng: &mut StdRng) {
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
    fn add_rugs(&mut self, rng: &mut StdRng) {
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

    /// Sun through the windows on a clear day in half the rooms that have one: from
    /// 15-55 degrees above the horizon, within 60 degrees of a window's outward normal.
    fn add_sun(&mut self, rng: &mut StdRng) {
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

    fn add_lights(&mut self, rng: &mut StdRng) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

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
