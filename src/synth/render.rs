//! Ray-cast shading of a synthetic room: one ray per pixel (the depth is its range),
//! textured albedo, point lights with shadow rays, ambient light with ambient
//! occlusion, then exposure, tone mapping, sensor noise and sRGB.

use glam::{Vec2, Vec3};

use crate::error::Result;
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::pixel_ray;
use crate::geometry::raycast::Scene;
use crate::synth::room::{Light, Room};
use crate::synth::texture::{hash01, mix64};

/// Ambient-occlusion rays per pixel and how far they look.
const AO_RAYS: usize = 8;
const AO_REACH: f32 = 0.6;

/// What the camera sees of one scene.
pub struct Frame {
    /// Linear radiance per pixel, row-major.
    pub radiance: Vec<Vec3>,
    /// Range along each pixel's ray, metres (0 where nothing is hit).
    pub depth: Vec<f32>,
}

/// A cosine-weighted direction about `n` from two uniforms.
fn cosine_direction(n: Vec3, u: f32, v: f32) -> Vec3 {
    let (b1, b2) = n.any_orthonormal_pair();
    let r = u.sqrt();
    let phi = v * std::f32::consts::TAU;
    (b1 * (r * phi.cos()) + b2 * (r * phi.sin()) + n * (1.0 - u).max(0.0).sqrt()).normalize()
}

/// Renders `mesh` (camera frame, a material per face in `materials`) as the room's
/// camera sees it. `to_room` maps camera-frame points back into the room's frame,
/// where the textures lie. Rows are shared among the machine's threads; every random
/// number comes from `seed` and the pixel, so the result does not depend on them.
pub fn render(
    room: &Room,
    mesh: &TriangleMesh,
    materials: &[usize],
    lights: &[Light],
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
    let shade = |x: usize, y: usize| -> (Vec3, f32) {
        let dir = pixel_ray(x, y, w, h);
        let Some((t, face)) = scene.hit(Vec3::ZERO, dir) else {
            return (Vec3::ZERO, 0.0);
        };
        let material = &room.materials[materials[face]];
        if material.emission != Vec3::ZERO {
            return (material.emission, t);
        }
        let p = dir * t;
        let mut n = normals[face];
        if n.dot(dir) > 0.0 {
            n = -n;
        }
        let q = to_room(p);
        let n_room = to_room(n) - to_room(Vec3::ZERO);
        let uv = if n_room.z.abs() > 0.7 {
            q.truncate()
        } else {
            let along = Vec2::new(-n_room.y, n_room.x).normalize_or_zero();
            Vec2::new(q.truncate().dot(along), q.z)
        };
        let albedo = material.albedo(uv, seed ^ materials[face] as u64);
        let origin = p + n * 1e-3;
        let mut light_sum = Vec3::ZERO;
        for light in lights {
            let to_light = light.position - origin;
            let distance = to_light.length();
            let l = to_light / distance;
            let cos = n.dot(l);
            if cos > 0.0 && !scene.blocked(origin, l, distance - 1e-3) {
                // Lamps shine mostly downwards: the ceiling above them gets a little.
                let lobe = 0.15 + 0.85 * (-l.z).max(0.0);
                light_sum += light.colour * (light.power * lobe * cos / distance.powi(2).max(0.3));
            }
        }
        let pixel = (y * w + x) as i64;
        let blocked = (0..AO_RAYS)
            .filter(|&k| {
                let u = hash01(pixel, 2 * k as i64, seed);
                let v = hash01(pixel, 2 * k as i64 + 1, seed);
                scene.blocked(origin, cosine_direction(n, u, v), AO_REACH)
            })
            .count();
        let ambient = 0.35 * (1.0 - 0.7 * blocked as f32 / AO_RAYS as f32);
        (albedo * (light_sum + Vec3::splat(ambient)), t)
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rows_per_thread = h.div_ceil(threads);
    let mut radiance = vec![Vec3::ZERO; h * w];
    let mut depth = vec![0.0; h * w];
    std::thread::scope(|s| {
        for (chunk, (r, d)) in radiance
            .chunks_mut(rows_per_thread * w)
            .zip(depth.chunks_mut(rows_per_thread * w))
            .enumerate()
        {
            let shade = &shade;
            s.spawn(move || {
                for (i, (r, d)) in r.iter_mut().zip(d.iter_mut()).enumerate() {
                    let pixel = chunk * rows_per_thread * w + i;
                    (*r, *d) = shade(pixel % w, pixel / w);
                }
            });
        }
    });
    Ok(Frame { radiance, depth })
}

/// Exposure to a median grey of `key`, filmic tone curve, sensor noise of `noise`
/// (standard deviation, 8-bit steps), sRGB: 8-bit RGB triples.
pub fn develop(radiance: &[Vec3], key: f32, noise: f32, seed: u64) -> Vec<u8> {
    let mut luma: Vec<f32> = radiance
        .iter()
        .map(|c| c.dot(Vec3::new(0.2126, 0.7152, 0.0722)))
        .collect();
    let mid = luma.len() / 2;
    let median = *luma.select_nth_unstable_by(mid, f32::total_cmp).1;
    let exposure = key / median.max(1e-6);
    let srgb = |v: f32| {
        let v = v.clamp(0.0, 1.0);
        if v <= 0.003_130_8 {
            12.92 * v
        } else {
            1.055 * v.powf(1.0 / 2.4) - 0.055
        }
    };
    radiance
        .iter()
        .enumerate()
        .flat_map(|(i, c)| {
            let mapped = (*c * exposure).map(|v| 1.0 - (-1.6 * v).exp());
            (0..3).map(move |k| {
                // A triangular distribution: the sum of two uniforms, centred.
                let a = hash01(i as i64, k, seed) + hash01(i as i64, k + 3, mix64(seed));
                let jitter = (a - 1.0) * noise * 2.45;
                (srgb(mapped[k as usize]) * 255.0 + jitter)
                    .round()
                    .clamp(0.0, 255.0) as u8
            })
        })
        .collect()
}
