//! Procedural materials: an albedo pattern over a surface's own coordinates (metres).

use glam::{Vec2, Vec3};

/// How a [`Material`]'s albedo varies over a surface: `colour`, `second` and `scale`
/// are the material's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    /// `colour` with faint, smooth unevenness.
    Plain,
    /// Painted plaster: broad, faint unevenness and a fine grain.
    Plaster,
    /// Floorboards `scale` wide along x, each its own shade, with grain and seams.
    Planks,
    /// Square tiles `scale` wide with darker grout.
    Tiles,
    /// Fine noise.
    Carpet,
    /// Vertical stripes `scale` wide, alternating the two colours.
    Stripes,
    /// A checkerboard of `scale` squares.
    Checker,
    /// Blotches of the two colours at `scale` (a picture on the wall).
    Painting,
    /// Woven cloth, folds `scale` wide along x (curtains; rugs have broad ones).
    Fabric,
    /// Leaves: dark and light greens in clumps `scale` wide.
    Foliage,
}

impl Pattern {
    /// The lower-case name the scene's parameters record (`plain`, `planks`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Pattern::Plain => "plain",
            Pattern::Plaster => "plaster",
            Pattern::Planks => "planks",
            Pattern::Tiles => "tiles",
            Pattern::Carpet => "carpet",
            Pattern::Stripes => "stripes",
            Pattern::Checker => "checker",
            Pattern::Painting => "painting",
            Pattern::Fabric => "fabric",
            Pattern::Foliage => "foliage",
        }
    }
}

/// A surface's look: its albedo pattern, the light it gives off, and its gloss.
#[derive(Clone, Debug)]
pub struct Material {
    /// How the albedo varies over the surface.
    pub pattern: Pattern,
    /// The main albedo, linear RGB in [0, 1].
    pub colour: Vec3,
    /// The pattern's second albedo (grout, other boards, the other stripe), linear RGB.
    pub second: Vec3,
    /// The pattern's size, metres (a plank's width, a tile's side).
    pub scale: f32,
    /// Radiance of a light source (lamps); zero for surfaces that only reflect.
    pub emission: Vec3,
    /// Share of the light reflected like a mirror (a glossy floor shows the lamps and
    /// windows in it); 0 for matt surfaces.
    pub gloss: f32,
}

/// A 64-bit mix (splitmix64's finaliser): the project's hash for procedural noise.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform value in [0, 1) from integer coordinates.
pub fn hash01(a: i64, b: i64, seed: u64) -> f32 {
    let h = mix64(seed ^ mix64((a as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b as u64));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Smooth value noise in [0, 1].
fn value_noise(p: Vec2, seed: u64) -> f32 {
    let (i, f) = (p.floor(), p - p.floor());
    let s = f * f * (Vec2::splat(3.0) - 2.0 * f);
    let (x, y) = (i.x as i64, i.y as i64);
    let a = hash01(x, y, seed);
    let b = hash01(x + 1, y, seed);
    let c = hash01(x, y + 1, seed);
    let d = hash01(x + 1, y + 1, seed);
    let top = a + (b - a) * s.x;
    let bottom = c + (d - c) * s.x;
    top + (bottom - top) * s.y
}

/// Three octaves of value noise, in [0, 1].
pub fn fbm(p: Vec2, seed: u64) -> f32 {
    (value_noise(p, seed) * 4.0
        + value_noise(p * 2.03, seed + 1) * 2.0
        + value_noise(p * 4.1, seed + 2))
        / 7.0
}

impl Material {
    /// A matt material that gives off no light.
    pub fn new(pattern: Pattern, colour: Vec3, second: Vec3, scale: f32) -> Self {
        Self {
            pattern,
            colour,
            second,
            scale,
            emission: Vec3::ZERO,
            gloss: 0.0,
        }
    }

    /// The same material, glossy.
    pub fn with_gloss(self, gloss: f32) -> Self {
        Self { gloss, ..self }
    }

    /// A light source (a lamp's shade) of radiance `emission`, white and plain.
    pub fn emissive(emission: Vec3) -> Self {
        Self {
            emission,
            ..Self::new(Pattern::Plain, Vec3::ONE, Vec3::ONE, 1.0)
        }
    }

    /// The albedo at surface coordinates `uv` (metres); `seed` varies the noise.
    pub fn albedo(&self, uv: Vec2, seed: u64) -> Vec3 {
        let s = self.scale;
        match self.pattern {
            Pattern::Plain => self.colour * (0.92 + 0.16 * fbm(uv * 3.0, seed)),
            Pattern::Plaster => {
                self.colour * (0.96 + 0.06 * fbm(uv * 0.7, seed) + 0.03 * fbm(uv * 60.0, seed + 3))
            }
            Pattern::Planks => {
                let row = (uv.y / s).floor();
                let shift = hash01(row as i64, 7, seed) * 3.0;
                let board = ((uv.x + shift) / 1.2).floor();
                let shade = hash01(row as i64, board as i64, seed);
                let grain = fbm(Vec2::new(uv.x * 2.0, uv.y * 40.0), seed + 5);
                let seam = (uv.y / s).fract() < 0.04 || ((uv.x + shift) / 1.2).fract() < 0.006;
                let c = self.colour.lerp(self.second, shade) * (0.8 + 0.4 * grain);
                if seam { c * 0.45 } else { c }
            }
            Pattern::Tiles => {
                let cell = uv / s;
                let f = cell - cell.floor();
                if f.x < 0.04 || f.y < 0.04 {
                    self.second
                } else {
                    self.colour
                        * (0.9 + 0.2 * hash01(cell.x.floor() as i64, cell.y.floor() as i64, seed))
                }
            }
            Pattern::Carpet => {
                self.colour.lerp(self.second, fbm(uv * 25.0, seed))
                    * (0.85 + 0.3 * fbm(uv * 2.0, seed + 9))
            }
            Pattern::Stripes => {
                let c = if (uv.x / s).fract() < 0.5 {
                    self.colour
                } else {
                    self.second
                };
                c * (0.94 + 0.12 * fbm(uv * 4.0, seed))
            }
            Pattern::Checker => {
                let k = (uv.x / s).floor() as i64 + (uv.y / s).floor() as i64;
                if k.rem_euclid(2) == 0 {
                    self.colour
                } else {
                    self.second
                }
            }
            Pattern::Painting => {
                let t = fbm(uv / s, seed);
                self.colour.lerp(self.second, t) * (0.7 + 0.6 * fbm(uv / s * 3.0, seed + 4))
            }
            Pattern::Fabric => {
                let fold = 0.78 + 0.22 * (std::f32::consts::TAU * uv.x / s).cos();
                let weave = fbm(Vec2::new(uv.x * 90.0, uv.y * 30.0), seed);
                self.colour.lerp(self.second, weave) * fold * (0.9 + 0.2 * fbm(uv * 1.5, seed + 2))
            }
            Pattern::Foliage => {
                let clump = fbm(uv / s, seed);
                let leaf = fbm(uv / s * 6.0, seed + 6);
                self.colour.lerp(self.second, clump) * (0.35 + 1.0 * leaf)
            }
        }
    }
}
