//! Synthetic indoor panoramas (`pano-gpu synth`): procedural furnished rooms (box,
//! Manhattan, Atlanta and curved footprints; flat, sloped, stepped and domed ceilings;
//! doorways into neighbouring rooms, windows onto a bright outdoors; closed doors,
//! pictures and baseboards on the walls; curtains, rugs; cabinets, tables, columns,
//! shelves, sofas, beds, plants; procedural plaster, wood, tile, carpet and fabric,
//! glossy floors; ceiling lamps, daylight and sun patches with shadows, ambient light
//! with occlusion), ray cast with obvhs from a gravity-aligned camera 1.4-1.8 m high,
//! developed by an imperfect camera (exposure, vignetting, white balance, blur, noise,
//! JPEG). Per scene: the RGB panorama, its metric range map (0 through
//! windows), the closed layout mesh of the room's bounding surfaces (the project's axis
//! convention, camera at the origin) and the parameters as JSON. A scene is a function
//! of its seed alone.

pub mod build;
pub mod render;
pub mod room;
pub mod texture;

use std::path::{Path, PathBuf};

use glam::{Mat3, Vec2, Vec3};
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::geometry::Axes;
use crate::geometry::mesh::TriangleMesh;
use crate::io::DepthMap;
use crate::synth::render::Camera;
use crate::synth::room::{Cavity, OpeningKind, Room};

/// One synthetic scene.
pub struct Sample {
    /// Columns of the panorama and the depth map (twice `height`).
    pub width: usize,
    /// Rows of the panorama and the depth map.
    pub height: usize,
    /// 8-bit sRGB triples, row-major.
    pub rgb: Vec<u8>,
    /// Range along each pixel's ray from the camera, metres; 0 through windows.
    pub depth: DepthMap,
    /// The room's bounding surfaces, closed, outward, camera frame (network axes).
    pub layout: TriangleMesh,
    /// The scene's parameters (seed, footprint, ceiling, openings, items, materials,
    /// lights, camera), as written to its `.json` file.
    pub params: Value,
}

/// The seed of scene `index` of a set made with `seed`: sets with different seeds
/// share no scene (but by a 2^-64 chance).
pub fn scene_seed(seed: u64, index: u64) -> u64 {
    texture::mix64(texture::mix64(seed) ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

fn points(ps: &[Vec2]) -> Value {
    json!(ps.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>())
}

fn describe(room: &Room, seed: u64, camera: &Camera) -> Value {
    json!({
        "seed": seed,
        "shape": room.shape.name(),
        "footprint": points(&room.footprint),
        "ceiling": {"height": room.ceiling.height, "slope": [room.ceiling.slope.x, room.ceiling.slope.y]},
        "cavities": room.cavities.iter().map(|c| match c {
            Cavity::Step { outline, rise } => json!({"kind": "step", "outline": points(outline), "rise": rise}),
            Cavity::Dome { centre, radius, rise } => json!({"kind": "dome", "centre": [centre.x, centre.y], "radius": radius, "rise": rise}),
        }).collect::<Vec<_>>(),
        "openings": room.openings.iter().map(|o| json!({
            "kind": match o.kind { OpeningKind::Doorway => "doorway", OpeningKind::Window => "window" },
            "wall": o.wall, "from": o.u0, "to": o.u1, "bottom": o.bottom, "top": o.top,
            "behind": {"span": o.span, "depth": o.depth, "height": o.height},
        })).collect::<Vec<_>>(),
        "decals": room.decals.iter().map(|d| json!({
            "kind": match d.kind { room::DecalKind::Door => "door", room::DecalKind::Picture => "picture" },
            "wall": d.wall, "from": d.u0, "to": d.u1, "bottom": d.z0, "top": d.z1,
        })).collect::<Vec<_>>(),
        "rugs": room.rugs.iter().map(|r| json!({
            "centre": [r.centre.x, r.centre.y], "size": [2.0 * r.half.x, 2.0 * r.half.y],
            "yaw": r.yaw, "border": r.border,
        })).collect::<Vec<_>>(),
        "sun": room.sun.map(|s| json!({
            "direction": s.direction.to_array(), "colour": s.colour.to_array(), "power": s.power,
        })),
        "baseboard": room.baseboard,
        "ambient": room.ambient,
        "items": room.items.iter().map(|i| json!({
            "kind": i.kind.name(), "centre": [i.centre.x, i.centre.y],
            "size": [i.size.x, i.size.y, i.size.z], "bottom": i.bottom, "yaw": i.yaw,
            "material": room.materials[i.material].pattern.name(),
        })).collect::<Vec<_>>(),
        "lights": room.lights.iter().map(|l| json!({
            "position": l.position.to_array(), "colour": l.colour.to_array(), "power": l.power,
        })).collect::<Vec<_>>(),
        "materials": {
            "floor": room.materials[room::FLOOR].pattern.name(),
            "walls": room.materials[room::WALL].pattern.name(),
            "floor_gloss": room.materials[room::FLOOR].gloss,
        },
        "camera": {
            "position": room.camera.to_array(), "height": room.camera.z, "yaw": room.yaw,
            "exposure_key": camera.key, "white_balance": camera.white_balance.to_array(),
            "vignetting": camera.vignetting, "lenses": camera.lenses, "lens_phase": camera.lens_phase,
            "blur": camera.blur, "noise": camera.noise, "jpeg_quality": camera.jpeg,
        },
        "frame": "room: floor at z = 0, metres; outputs are in the camera frame (network axes)",
    })
}

/// Generates the scene of `seed` at `[h, w]` (2:1).
pub fn generate(seed: u64, [h, w]: [usize; 2]) -> Result<Sample> {
    if w != 2 * h || h < 8 {
        return Err(Error::Input {
            name: "size".into(),
            message: format!("{h}x{w}: synthetic panoramas are 2:1 and at least 8x16"),
        });
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let room = Room::random(&mut rng);
    let (frame, layout) = shoot(&room, [h, w], seed)?;
    let camera = random_camera(&mut rng, h);
    let rgb = render::develop(&frame.radiance, [h, w], &camera, seed)?;
    Ok(Sample {
        width: w,
        height: h,
        rgb,
        depth: DepthMap {
            width: w,
            height: h,
            metres: frame.depth,
        },
        layout,
        params: describe(&room, seed, &camera),
    })
}

/// What the camera at `room.camera` sees at `[h, w]` (radiance and range), and the
/// room's layout mesh in its frame.
fn shoot(room: &Room, [h, w]: [usize; 2], seed: u64) -> Result<(render::Frame, TriangleMesh)> {
    // Camera frame: the camera at the origin, the room turned by -yaw about it.
    let turn = Mat3::from_rotation_z(-room.yaw);
    let camera = room.camera;
    let to_camera = |p: Vec3| turn * (p - camera);
    let to_room = |p: Vec3| turn.transpose() * p + camera;
    let layout = build::layout(room)?.into_mesh(to_camera);
    let built = build::scene(room)?;
    let materials = built.materials.clone();
    let mesh = built.into_mesh(to_camera);
    let lights: Vec<room::Light> = room
        .lights
        .iter()
        .map(|l| room::Light {
            position: to_camera(l.position),
            ..*l
        })
        .collect();
    let sun = room.sun.map(|s| room::Sun {
        direction: turn * s.direction,
        ..s
    });
    let frame = render::render(room, &mesh, &materials, &lights, sun, to_room, [h, w], seed)?;
    Ok((frame, layout))
}

/// An imperfect camera: exposure, white balance within a few percent, the vignetting
/// of a rig of 2-6 lenses on most (up to 35% at the seams), blur up to a pixel at 512
/// rows (scaled with the height), noise, and JPEG compression in most.
fn random_camera(rng: &mut StdRng, h: usize) -> Camera {
    use rand::Rng;
    let tint = rng.random_range(-0.08..0.08f32);
    let green = rng.random_range(-0.03..0.03f32);
    Camera {
        key: rng.random_range(0.22..0.42),
        white_balance: Vec3::new(1.0 + tint, 1.0 + green, 1.0 - tint),
        vignetting: if rng.random_bool(0.7) {
            rng.random_range(0.0..0.35)
        } else {
            0.0
        },
        lenses: [2, 3, 4, 6][rng.random_range(0..4)],
        lens_phase: rng.random_range(0.0..std::f32::consts::TAU),
        blur: if rng.random_bool(0.5) {
            rng.random_range(0.0..1.0) * h as f32 / 512.0
        } else {
            0.0
        },
        noise: rng.random_range(0.3..2.0),
        jpeg: rng.random_bool(0.7).then(|| rng.random_range(60..96)),
    }
}

/// The files of scene `stem` in `dir`: panorama, depth, layout, parameters.
pub fn paths(dir: &Path, stem: &str) -> [PathBuf; 4] {
    [
        dir.join(format!("{stem}.png")),
        dir.join(format!("{stem}_depth.exr")),
        dir.join(format!("{stem}_layout.obj")),
        dir.join(format!("{stem}.json")),
    ]
}

impl Sample {
    /// Writes the four files of [`paths`].
    pub fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        let [png, exr, obj, params] = paths(dir, stem);
        let io = |path: &Path, e: &dyn std::fmt::Display| Error::Io {
            path: path.display().to_string(),
            source: std::io::Error::other(e.to_string()),
        };
        let image =
            image::RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.clone())
                .expect("w x h RGB triples");
        crate::io::write_image(&png, &image)?;
        self.depth.write_exr(&exr)?;
        self.layout.write(&obj, Axes::Network)?;
        let text = serde_json::to_string_pretty(&self.params).map_err(|e| io(&params, &e))?;
        crate::io::write_file(&params, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::raycast::Scene;
    use crate::synth::texture::{Material, Pattern};

    /// Volume by the divergence theorem: positive when the faces wind outward.
    fn signed_volume(m: &TriangleMesh) -> f32 {
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| Vec3::from_array(m.verts[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn layouts_are_closed_outward_around_the_camera_and_varied() {
        let mut shapes = std::collections::HashSet::new();
        let (mut sloped, mut steps, mut domes, mut openings, mut items) = (0, 0, 0, 0, 0);
        let (mut rugs, mut suns, mut glossy) = (0, 0, 0);
        let mut kinds = std::collections::HashMap::new();
        for i in 0..80 {
            let seed = scene_seed(7, i);
            let mut rng = StdRng::seed_from_u64(seed);
            let room = Room::random(&mut rng);
            let mesh = build::layout(&room).unwrap().into_mesh(|p| p - room.camera);
            assert_eq!(mesh.closedness_problem(), None, "scene {seed}");
            assert!(
                signed_volume(&mesh) > 1.0,
                "scene {seed}: faces wind inward"
            );
            let scene = Scene::from_mesh(&mesh).unwrap();
            let crossings = scene.all_hits(Vec3::ZERO, Vec3::new(0.3, 0.5, 0.81).normalize());
            assert_eq!(
                crossings.len() % 2,
                1,
                "scene {seed}: the camera is outside"
            );
            shapes.insert(room.shape.name());
            sloped += usize::from(room.ceiling.slope != Vec2::ZERO);
            steps += room
                .cavities
                .iter()
                .filter(|c| matches!(c, Cavity::Step { .. }))
                .count();
            domes += room
                .cavities
                .iter()
                .filter(|c| matches!(c, Cavity::Dome { .. }))
                .count();
            openings += room.openings.len();
            items += room.items.len();
            rugs += room.rugs.len();
            suns += usize::from(room.sun.is_some());
            glossy += usize::from(room.materials[room::FLOOR].gloss > 0.0);
            for item in &room.items {
                *kinds.entry(item.kind.name()).or_insert(0) += 1;
            }
            assert!(
                (1.4..=1.8).contains(&room.camera.z),
                "camera height {}",
                room.camera.z
            );
        }
        assert_eq!(shapes.len(), 4, "{shapes:?}");
        for (what, n) in [
            ("sloped", sloped),
            ("steps", steps),
            ("domes", domes),
            ("openings", openings),
            ("items", items),
            ("rugs", rugs),
            ("suns", suns),
            ("glossy floors", glossy),
            ("beds", kinds.get("bed").copied().unwrap_or(0)),
            ("plants", kinds.get("plant").copied().unwrap_or(0)),
            ("curtains", kinds.get("curtain").copied().unwrap_or(0)),
            ("chairs", kinds.get("chair").copied().unwrap_or(0)),
            ("counters", kinds.get("counter").copied().unwrap_or(0)),
            (
                "wall cabinets",
                kinds.get("wall cabinet").copied().unwrap_or(0),
            ),
            ("bulkheads", kinds.get("bulkhead").copied().unwrap_or(0)),
        ] {
            assert!(n >= 3, "only {n} {what} in 80 scenes");
        }
    }

    #[test]
    fn depth_is_the_range_to_the_scene_inside_the_layout() {
        let (mut occluded, mut through_doors, mut through_windows) = (0, 0, 0);
        for i in 0..16 {
            let sample = generate(scene_seed(3, i), [32, 64]).unwrap();
            let room_depth = Scene::from_mesh(&sample.layout).unwrap().ranges(64, 32);
            let count = |kind: &str| {
                sample.params["openings"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|o| o["kind"] == kind)
                    .count()
            };
            let (doorways, windows) = (count("doorway"), count("window"));
            for (d, l) in sample.depth.metres.iter().zip(&room_depth) {
                assert!(*d >= 0.0 && d.is_finite(), "ranges are finite");
                if *d == 0.0 {
                    // No range through a window, as in Structured3D.
                    assert!(windows > 0, "a ray without a range and no window");
                    through_windows += 1;
                } else if *d > l + 1e-3 {
                    assert!(
                        doorways > 0,
                        "seen beyond the room's walls without a doorway"
                    );
                    through_doors += 1;
                } else if *d < l - 0.05 {
                    occluded += 1;
                }
            }
        }
        assert!(
            occluded > 0 && through_doors > 0 && through_windows > 0,
            "{occluded} {through_doors} {through_windows}"
        );
    }

    /// The first room of `seed`'s set for which `wanted` holds.
    fn room_where(seed: u64, wanted: impl Fn(&Room) -> bool) -> Room {
        (0..200)
            .map(|i| Room::random(&mut StdRng::seed_from_u64(scene_seed(seed, i))))
            .find(|r| wanted(r))
            .expect("such a room among the first 200")
    }

    /// Radiance of `room` as rendered, and with `change` made to it.
    fn radiance_before_and_after(room: &Room, change: impl Fn(&mut Room)) -> [Vec<Vec3>; 2] {
        let mut changed = room.clone();
        change(&mut changed);
        [room, &changed].map(|r| shoot(r, [48, 96], 1).unwrap().0.radiance)
    }

    #[test]
    fn sunlight_enters_through_the_windows_and_only_adds_light() {
        let mut room = room_where(11, |r| r.sun.is_some());
        room.bounces = 0; // the direct light alone: the bounces spread it everywhere
        let [sunny, dark] = radiance_before_and_after(&room, |r| r.sun = None);
        assert!(dark.iter().zip(&sunny).all(|(d, s)| s.cmpge(*d).all()));
        let lit = dark
            .iter()
            .zip(&sunny)
            .filter(|(d, s)| s.cmpgt(**d + 1e-4).any())
            .count();
        // Patches, not the whole room: the sun reaches what it sees through a window.
        assert!(
            lit > 0 && lit < dark.len() / 3,
            "{lit} of {} pixels sunlit",
            dark.len()
        );
    }

    #[test]
    fn glossy_floors_mirror_the_light_sources_and_nothing_else_changes() {
        // A bare room with a window: furniture can hide the mirror images from the
        // camera, and a lamp's is too small to be sure of at this size.
        let mut room = room_where(12, |r| {
            r.materials[room::FLOOR].gloss == 0.0
                && r.items.is_empty()
                && r.openings
                    .iter()
                    .any(|o| o.kind == room::OpeningKind::Window)
        });
        room.bounces = 0; // the reflection alone: the bounces spread its light
        let [matt, glossy] =
            radiance_before_and_after(&room, |r| r.materials[room::FLOOR].gloss = 0.3);
        let mut brighter = 0;
        for (i, (m, g)) in matt.iter().zip(&glossy).enumerate() {
            if g != m {
                // The floor lies below the camera's horizon.
                assert!(g.cmpge(*m).all() && i / 96 >= 24, "pixel {i}");
                brighter += 1;
            }
        }
        assert!(brighter > 0, "no reflection in a glossy floor");
    }

    /// The bounces only add light, to every surface, and carry colour: a red floor
    /// tints the white ceiling above it (the light it throws up is red), and not the
    /// ceiling's own shading alone.
    #[test]
    fn indirect_light_brightens_every_surface_and_carries_the_floors_colour() {
        let mut room = room_where(13, |r| r.bounces > 0);
        room.materials[room::FLOOR] =
            Material::new(Pattern::Plain, Vec3::new(0.8, 0.1, 0.1), Vec3::ZERO, 1.0);
        room.materials[room::CEILING] =
            Material::new(Pattern::Plain, Vec3::splat(0.8), Vec3::ZERO, 1.0);
        let [lit, flat] = radiance_before_and_after(&room, |r| r.bounces = 0);
        assert!(lit.iter().zip(&flat).all(|(l, f)| l.cmpge(*f).all()));
        let brighter = lit
            .iter()
            .zip(&flat)
            .filter(|(l, f)| l.x > f.x * 1.02)
            .count();
        assert!(
            brighter > lit.len() / 2,
            "{brighter} of {} pixels",
            lit.len()
        );
        // The ceiling is the top rows (48 rows: above 60 degrees of elevation).
        let redness = |image: &[Vec3]| {
            let ceiling: Vec<f32> = (image[..8 * 96].iter())
                .filter(|c| c.y < 5.0) // not the lamps
                .map(|c| c.x / c.y)
                .collect();
            ceiling.iter().sum::<f32>() / ceiling.len() as f32
        };
        let (with, without) = (redness(&lit), redness(&flat));
        assert!(
            with > 1.1 * without,
            "red / green on the ceiling: {without} -> {with}"
        );
    }

    #[test]
    fn a_scene_is_a_function_of_its_seed() {
        let a = generate(scene_seed(5, 1), [32, 64]).unwrap();
        let b = generate(scene_seed(5, 1), [32, 64]).unwrap();
        let c = generate(scene_seed(5, 2), [32, 64]).unwrap();
        assert!(a.rgb == b.rgb && a.depth.metres == b.depth.metres && a.params == b.params);
        assert!(a.rgb != c.rgb);
        assert_ne!(scene_seed(5, 1), scene_seed(6, 1));
        assert!(generate(1, [32, 48]).is_err());
    }
}
