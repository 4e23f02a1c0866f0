//! The room's colours: the materials drawn for floors, walls, doors and furniture,
//! and the outdoors that windows frame. Apart so that every part draws its materials
//! the same way.

use glam::Vec3;
use rand::Rng;
use rand::rngs::StdRng;

use super::parts::Sky;
use crate::synth::texture::{Material, Pattern};

pub(super) fn palette_colour(
    rng: &mut StdRng,
    value: std::ops::Range<f32>,
    saturation: f32,
) -> Vec3 {
    let hue = rng.random_range(0.0..6.0f32);
    let v = rng.random_range(value);
    let s = rng.random_range(0.0..saturation);
    let channel = |offset: f32| {
        let k = (hue + offset) % 6.0;
        v * (1.0 - s * (k.min(4.0 - k).clamp(0.0, 1.0)))
    };
    Vec3::new(channel(5.0), channel(3.0), channel(1.0))
}

pub(super) fn floor_material(rng: &mut StdRng) -> Material {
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
pub(super) fn wall_material(rng: &mut StdRng) -> Material {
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
pub(super) fn door_material(rng: &mut StdRng) -> Material {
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
pub(super) fn sky(rng: &mut StdRng) -> Sky {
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

pub(super) fn item_material(rng: &mut StdRng) -> Material {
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
