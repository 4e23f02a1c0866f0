//! Ray-cast shading of a synthetic room: one ray per pixel (the depth is its range;
//! none through windows, as in Structured3D), textured albedo with doors, pictures and
//! baseboards on the walls and rugs on the floor, point lights with shadow rays (lamps
//! and the daylight of windows), sunlight where a ray towards the sun leaves through a
//! window, mirror reflections of the lamps and the outdoors in glossy floors, ambient
//! light and a few bounces of indirect light (`Irradiance`), both with ambient
//! occlusion, the outdoors by direction; then the camera: exposure,
//! vignetting, white balance, tone mapping, blur, sensor noise, sRGB, JPEG.

use glam::{Vec2, Vec3};

use crate::error::{Error, Result};
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::pixel_ray;
use crate::geometry::raycast::Scene;
use crate::synth::room::{
    DecalKind, FLOOR, Light, NEIGHBOUR_WALL, OUTDOORS, Room, Sky, Sun, TRIM, WALL,
};
use crate::synth::texture::{fbm, hash01, mix64};

/// Ambient-occlusion rays per pixel and how far they look.
const AO_RAYS: usize = 8;
const AO_REACH: f32 = 0.6;

/// What the camera sees of one scene.
pub struct Frame {
    /// Linear radiance per pixel, row-major.
    pub radiance: Vec<Vec3>,
    /// Range along each pixel's ray, metres (0 where nothing is hit and through
    /// windows).
    pub depth: Vec<f32>,
}

/// The outdoors in room-frame direction `dir`: sky above a skyline of trees and
/// buildings, the ground below the horizon.
fn outdoors(sky: &Sky, dir: Vec3, seed: u64) -> Vec3 {
    let e = dir.z;
    let azimuth = dir.y.atan2(dir.x);
    let skyline = 0.25 * fbm(Vec2::new(azimuth * 3.0, 0.5), seed);
    let texture = 0.7 + 0.6 * fbm(Vec2::new(azimuth * 12.0, e * 12.0), seed + 1);
    if e < 0.0 {
        sky.ground * texture * (1.0 + 0.5 * e)
    } else if e < skyline {
        sky.ground * texture * 0.8
    } else {
        sky.horizon.lerp(sky.zenith, e.sqrt()) * (0.9 + 0.2 * texture)
    }
}

/// A cosine-weighted direction about `n` from two uniforms.
fn cosine_direction(n: Vec3, u: f32, v: f32) -> Vec3 {
    let (b1, b2) = n.any_orthonormal_pair();
    let r = u.sqrt();
    let phi = v * std::f32::consts::TAU;
    (b1 * (r * phi.cos()) + b2 * (r * phi.sin()) + n * (1.0 - u).max(0.0).sqrt()).normalize()
}

/// Renders `mesh` (camera frame, a material per face in `materials`) as the room's
/// camera sees it, lit by `lights` and `sun` (camera frame too). `to_room` maps
/// camera-frame points back into the room's frame, where the textures lie. Rows are
/// shared among the machine's threads; every random number comes from `seed` and the
/// pixel, so the result does not depend on them.
#[allow(clippy::too_many_arguments)]
pub fn render(
    room: &Room,
    mesh: &TriangleMesh,
    materials: &[usize],
    lights: &[Light],
    sun: Option<Sun>,
    to_room: impl Fn(Vec3) -> Vec3 + Sync,
    [h, w]: [usize; 2],
    seed: u64,
) -> Result<Frame> {
    let scene = Scene::from_mesh(mesh)?;
    let normals: Vec<Vec3> = mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| Vec3::from_array(mesh.verts[i as usize]));
            (b - a).cross(c - a).normalize_or_zero()
        })
        .collect();
    let shade = |x: usize, y: usize| -> Shaded {
        let dir = pixel_ray(x, y, w, h);
        let Some((t, face)) = scene.hit(Vec3::ZERO, dir) else {
            return Shaded::light(Vec3::ZERO, 0.0);
        };
        let mut chosen = materials[face];
        if chosen == OUTDOORS {
            let dir_room = to_room(dir) - to_room(Vec3::ZERO);
            return Shaded::light(outdoors(&room.sky, dir_room, seed), 0.0);
        }
        let material = &room.materials[chosen];
        if material.emission != Vec3::ZERO {
            return Shaded::light(material.emission, t);
        }
        let p = dir * t;
        let mut n = normals[face];
        if n.dot(dir) > 0.0 {
            n = -n;
        }
        let q = to_room(p);
        let n_room = to_room(n) - to_room(Vec3::ZERO);
        let mut uv = if n_room.z.abs() > 0.7 {
            q.truncate()
        } else {
            let along = Vec2::new(-n_room.y, n_room.x).normalize_or_zero();
            Vec2::new(q.truncate().dot(along), q.z)
        };
        if chosen == WALL
            && let Some((d, u)) = room.decal_at(q)
        {
            let f = d.frame;
            let in_frame = q.z > d.z1 - f
                || (d.kind == DecalKind::Picture && q.z < d.z0 + f)
                || u < d.u0 + f
                || u > d.u1 - f;
            chosen = if in_frame {
                d.frame_material
            } else {
                d.material
            };
        } else if (chosen == WALL || chosen == NEIGHBOUR_WALL) && q.z < room.baseboard {
            chosen = TRIM;
        } else if chosen == FLOOR
            && let Some((rug, local)) = room.rug_at(q)
        {
            (chosen, uv) = (rug, local);
        }
        let material = &room.materials[chosen];
        let albedo = material.albedo(uv, seed ^ chosen as u64);
        let origin = p + n * 1e-3;
        let mut light_sum = Vec3::ZERO;
        for light in lights {
            let to_light = light.position - origin;
            let distance = to_light.length();
            let l = to_light / distance;
            let cos = n.dot(l);
            if cos > 0.0 && !scene.blocked(origin, l, distance - 1e-3) {
                // Lamps shine mostly downwards: the ceiling above them gets a little.
                let lobe = if light.ceiling_lamp {
                    0.15 + 0.85 * (-l.z).max(0.0)
                } else {
                    1.0
                };
                light_sum += light.colour * (light.power * lobe * cos / distance.powi(2).max(0.3));
            }
        }
        let pixel = (y * w + x) as i64;
        // Stratified in the cosine's radius: far less grain than independent rays.
        let blocked = (0..AO_RAYS)
            .filter(|&k| {
                let u = (k as f32 + hash01(pixel, 2 * k as i64, seed)) / AO_RAYS as f32;
                let v = hash01(pixel, 2 * k as i64 + 1, seed);
                scene.blocked(origin, cosine_direction(n, u, v), AO_REACH)
            })
            .count();
        if let Some(sun) = sun {
            let cos = n.dot(sun.direction);
            if cos > 0.0
                && matches!(scene.hit(origin, sun.direction), Some((_, f)) if materials[f] == OUTDOORS)
            {
                light_sum += sun.colour * (sun.power * cos);
            }
        }
        let mut reflected = Vec3::ZERO;
        if material.gloss > 0.0 {
            let mirror = dir - 2.0 * dir.dot(n) * n;
            // Only the light sources are reflected: the rest is dim beside them.
            let seen = match scene.hit(origin, mirror) {
                Some((_, f)) if materials[f] == OUTDOORS => {
                    outdoors(&room.sky, to_room(mirror) - to_room(Vec3::ZERO), seed)
                }
                Some((_, f)) => room.materials[materials[f]].emission,
                None => Vec3::ZERO,
            };
            reflected = material.gloss * seen;
        }
        Shaded {
            emitted: reflected,
            albedo,
            direct: light_sum,
            exposed: 1.0 - 0.7 * blocked as f32 / AO_RAYS as f32,
            normal: n,
            depth: t,
        }
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rows_per_thread = h.div_ceil(threads);
    let mut shaded = vec![Shaded::light(Vec3::ZERO, 0.0); h * w];
    std::thread::scope(|s| {
        for (chunk, rows) in shaded.chunks_mut(rows_per_thread * w).enumerate() {
            let shade = &shade;
            s.spawn(move || {
                for (i, out) in rows.iter_mut().enumerate() {
                    let pixel = chunk * rows_per_thread * w + i;
                    *out = shade(pixel % w, pixel / w);
                }
            });
        }
    });
    let radiance_with = |indirect: &dyn Fn(Vec3) -> Vec3| -> Vec<Vec3> {
        let ambient = Vec3::splat(room.ambient);
        shaded
            .iter()
            .map(|s| s.emitted + s.albedo * (s.direct + s.exposed * (ambient + indirect(s.normal))))
            .collect()
    };
    let mut radiance = radiance_with(&|_| Vec3::ZERO);
    for _ in 0..room.bounces {
        // Only what the surfaces reflect diffusely bounces: the lamps' and windows'
        // own light is in `direct` already (as point lights), and the mirror
        // reflections are of them.
        let reflected: Vec<Vec3> = radiance
            .iter()
            .zip(&shaded)
            .map(|(r, s)| *r - s.emitted)
            .collect();
        let light = Irradiance::of(&reflected, [h, w]);
        radiance = radiance_with(&|n| light.at(n) / std::f32::consts::PI);
    }
    let depth = shaded.iter().map(|s| s.depth).collect();
    Ok(Frame { radiance, depth })
}

/// One pixel's light before the indirect bounces: `emitted` reaches the camera as it
/// is (light sources, the outdoors, mirror reflections); a surface adds `albedo` times
/// its `direct` light plus the ambient and indirect light, the latter two weakened by
/// occlusion (`exposed`, 0.3-1), arriving about its `normal` (camera frame).
#[derive(Clone, Copy)]
struct Shaded {
    emitted: Vec3,
    albedo: Vec3,
    direct: Vec3,
    exposed: f32,
    normal: Vec3,
    depth: f32,
}

impl Shaded {
    /// A light source (or nothing) seen at range `depth`.
    fn light(emitted: Vec3, depth: f32) -> Self {
        Shaded {
            emitted,
            albedo: Vec3::ZERO,
            direct: Vec3::ZERO,
            exposed: 0.0,
            normal: Vec3::Z,
            depth,
        }
    }
}

/// Irradiance from the panorama's (reflected) radiance, by its spherical harmonics up
/// to order 2 (Ramamoorthi & Hanrahan 2001, "An efficient representation for
/// irradiance environment maps"): every surface is taken to see the room as the camera does,
/// which holds at the camera and roughly elsewhere in a room. What order 2 keeps is
/// the light's broad direction and colour (a lit floor brightens the ceiling, a red
/// wall tints the room), not its shadows: the occlusion term stands in for those.
struct Irradiance {
    /// Coefficients times the cosine lobe's convolution weights, per channel.
    weighted: [Vec3; 9],
}

impl Irradiance {
    fn of(radiance: &[Vec3], [h, w]: [usize; 2]) -> Self {
        let mut sum = [Vec3::ZERO; 9];
        let pixel = std::f32::consts::TAU / w as f32 * (std::f32::consts::PI / h as f32);
        for y in 0..h {
            // Solid angle of a pixel: cos(latitude) times its angular area.
            let solid = pixel
                * (std::f32::consts::FRAC_PI_2
                    - (y as f32 + 0.5) * std::f32::consts::PI / h as f32)
                    .cos();
            for x in 0..w {
                let basis = sh9(pixel_ray(x, y, w, h));
                let l = radiance[y * w + x] * solid;
                for (s, b) in sum.iter_mut().zip(basis) {
                    *s += l * b;
                }
            }
        }
        // The clamped cosine's zonal weights: pi, 2 pi / 3, pi / 4 for orders 0, 1, 2.
        let band = |k: usize| match k {
            0 => std::f32::consts::PI,
            1..=3 => std::f32::consts::TAU / 3.0,
            _ => std::f32::consts::FRAC_PI_4,
        };
        let mut weighted = sum;
        for (k, c) in weighted.iter_mut().enumerate() {
            *c *= band(k);
        }
        Irradiance { weighted }
    }

    /// Irradiance on a surface facing `n` (never negative: order 2 rings near bright
    /// small lights).
    fn at(&self, n: Vec3) -> Vec3 {
        let basis = sh9(n);
        self.weighted
            .iter()
            .zip(basis)
            .fold(Vec3::ZERO, |e, (c, b)| e + *c * b)
            .max(Vec3::ZERO)
    }
}

/// The real spherical harmonics of orders 0-2 at unit direction `d`.
fn sh9(d: Vec3) -> [f32; 9] {
    let Vec3 { x, y, z } = d;
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// What the camera does to the light that reaches it.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    /// Exposure: the median luminance maps to this grey (before the tone curve).
    pub key: f32,
    /// Per-channel gains of an imperfect white balance.
    pub white_balance: Vec3,
    /// Light lost at the edge of each lens of the rig the panorama was stitched from
    /// (0: none, 0.3: 30% at the seams and the poles).
    pub vignetting: f32,
    /// Lenses around the rig; the first is centred at longitude `lens_phase` (radians).
    pub lenses: u32,
    /// The longitude of the first lens's centre, radians.
    pub lens_phase: f32,
    /// Gaussian blur, standard deviation in pixels (0: none): focus and stitching.
    pub blur: f32,
    /// Sensor noise, standard deviation in 8-bit steps.
    pub noise: f32,
    /// JPEG compression at this quality, if any.
    pub jpeg: Option<u8>,
}

/// One axis of a Gaussian blur of an `[h, w]` image: along x (`along_x`) circular, as
/// the panorama's longitude; along y clamped, as its latitude.
fn blur_axis(image: &[Vec3], [h, w]: [usize; 2], sigma: f32, along_x: bool) -> Vec<Vec3> {
    let radius = (2.0 * sigma).ceil() as isize;
    let weights: Vec<f32> = (-radius..=radius)
        .map(|k| (-(k * k) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f32 = weights.iter().sum();
    (0..h * w)
        .map(|i| {
            let (y, x) = ((i / w) as isize, (i % w) as isize);
            let sum: Vec3 = (-radius..=radius)
                .zip(&weights)
                .map(|(k, &wt)| {
                    let at = if along_x {
                        (y * w as isize + (x + k).rem_euclid(w as isize)) as usize
                    } else {
                        ((y + k).clamp(0, h as isize - 1) * w as isize + x) as usize
                    };
                    image[at] * wt
                })
                .sum();
            sum / total
        })
        .collect()
}

/// The share of the light that reaches pixel `(x, y)` of a `[h, w]` panorama through
/// `camera`'s lenses: 1 at the centre of each, less towards its seams and the poles.
fn lens_gain(camera: &Camera, x: usize, y: usize, [h, w]: [usize; 2]) -> f32 {
    use std::f32::consts::TAU;
    let sector = TAU / camera.lenses.max(1) as f32;
    let longitude = (x as f32 + 0.5) / w as f32 * TAU - camera.lens_phase;
    let across = (longitude.rem_euclid(sector) - sector / 2.0) / (sector / 2.0);
    let up = ((y as f32 + 0.5) / h as f32 - 0.5) * 2.0;
    1.0 - camera.vignetting * (across * across + up * up) / 2.0
}

/// The camera's picture of `radiance` (`[h, w]`): exposure, vignetting, white balance,
/// a filmic tone curve, blur, triangular sensor noise and sRGB, then JPEG where asked;
/// 8-bit RGB triples.
pub fn develop(
    radiance: &[Vec3],
    [h, w]: [usize; 2],
    camera: &Camera,
    seed: u64,
) -> Result<Vec<u8>> {
    let mut luma: Vec<f32> = radiance
        .iter()
        .map(|c| c.dot(Vec3::new(0.2126, 0.7152, 0.0722)))
        .collect();
    let mid = luma.len() / 2;
    let median = *luma.select_nth_unstable_by(mid, f32::total_cmp).1;
    let exposure = camera.key / median.max(1e-6);
    let mut mapped: Vec<Vec3> = radiance
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let gain = exposure * lens_gain(camera, i % w, i / w, [h, w]);
            (*c * camera.white_balance * gain).map(|v| 1.0 - (-1.6 * v).exp())
        })
        .collect();
    if camera.blur > 0.0 {
        mapped = blur_axis(&mapped, [h, w], camera.blur, true);
        mapped = blur_axis(&mapped, [h, w], camera.blur, false);
    }
    let srgb = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        if v <= 0.003_130_8 {
            12.92 * v
        } else {
            1.055 * v.powf(1.0 / 2.4) - 0.055
        }
    };
    let rgb: Vec<u8> = mapped
        .iter()
        .enumerate()
        .flat_map(|(i, c)| {
            (0..3).map(move |k| {
                // A triangular distribution: the sum of two uniforms, centred.
                let a = hash01(i as i64, k, seed) + hash01(i as i64, k + 3, mix64(seed));
                let jitter = (a - 1.0) * camera.noise * 2.45;
                (srgb(c[k as usize]) * 255.0 + jitter)
                    .round()
                    .clamp(0.0, 255.0) as u8
            })
        })
        .collect();
    let Some(quality) = camera.jpeg else {
        return Ok(rgb);
    };
    let jpeg_error = |e: image::ImageError| Error::Input {
        name: "synthetic panorama".into(),
        message: format!("JPEG round trip: {e}"),
    };
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(&rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(jpeg_error)?;
    let decoded = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
        .map_err(jpeg_error)?;
    Ok(decoded.to_rgb8().into_raw())
}
