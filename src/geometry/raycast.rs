//! Ray casting against triangle meshes (a compressed wide BVH from obvhs): what a sensor
//! anywhere in the room sees, and the depth map of a mesh seen from the camera.

use glam::{Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::cwbvh::CwBvh;
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;

use crate::error::{Error, Result};
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::pixel_ray;

/// Triangles with a BVH over them.
pub struct Scene {
    triangles: Vec<Triangle>,
    bvh: CwBvh,
}

impl Scene {
    /// The scene of a mesh; a mesh without faces or with a face that names a missing
    /// vertex is an error.
    pub fn from_mesh(mesh: &TriangleMesh) -> Result<Self> {
        let vertex = |i: u32| {
            mesh.verts
                .get(i as usize)
                .map(|v| Vec3A::from_array(*v))
                .ok_or_else(|| Error::Input {
                    name: "mesh".into(),
                    message: format!("a face names vertex {i} of {}", mesh.verts.len()),
                })
        };
        let triangles = mesh
            .faces
            .iter()
            .map(|f| {
                Ok(Triangle {
                    v0: vertex(f[0])?,
                    v1: vertex(f[1])?,
                    v2: vertex(f[2])?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Self::from_triangles(triangles)
    }

    /// The surface a depth map sees from the camera: every 2x2 block of valid pixels
    /// gives two triangles, but a triangle the camera sees at less than
    /// `min_angle_deg` from its plane is taken for a depth discontinuity (a foreground
    /// edge against the background) and left out. Columns wrap around the seam.
    /// `metres` holds the map's rows, each `width` pixels.
    pub fn from_depth(metres: &[f32], width: usize, min_angle_deg: f32) -> Result<Self> {
        let (w, h) = (width, metres.len() / width.max(1));
        let point = |x: usize, y: usize| {
            let d = metres[y * w + x];
            (d.is_finite() && d > 0.0).then(|| Vec3A::from(pixel_ray(x, y, w, h) * d))
        };
        let min_sin = min_angle_deg.to_radians().sin();
        let mut triangles = Vec::new();
        for y in 0..h.saturating_sub(1) {
            for x in 0..w {
                let x1 = (x + 1) % w;
                let corners = [point(x, y), point(x1, y), point(x, y + 1), point(x1, y + 1)];
                let [Some(a), Some(b), Some(c), Some(d)] = corners else {
                    continue;
                };
                for t in [[a, c, b], [b, c, d]] {
                    let normal = (t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero();
                    let view = (t[0] + t[1] + t[2]).normalize_or_zero();
                    if normal.dot(view).abs() >= min_sin {
                        triangles.push(Triangle {
                            v0: t[0],
                            v1: t[1],
                            v2: t[2],
                        });
                    }
                }
            }
        }
        Self::from_triangles(triangles)
    }

    fn from_triangles(triangles: Vec<Triangle>) -> Result<Self> {
        if triangles.is_empty() {
            return Err(Error::Input {
                name: "mesh".into(),
                message: "no triangles to cast rays at".into(),
            });
        }
        let bvh = build_cwbvh_from_tris(
            &triangles,
            BvhBuildParams::fast_build(),
            &mut std::time::Duration::default(),
        );
        Ok(Self { triangles, bvh })
    }

    /// Distance along the unit ray `dir` from `origin` to the nearest surface, if any.
    pub fn cast(&self, origin: Vec3, dir: Vec3) -> Option<f32> {
        self.hit(origin, dir).map(|(t, _)| t)
    }

    /// The nearest surface along the unit ray: its distance and the index of its
    /// triangle (the mesh's face order).
    pub fn hit(&self, origin: Vec3, dir: Vec3) -> Option<(f32, usize)> {
        let ray = Ray::new_inf(origin.into(), dir.into());
        let mut hit = RayHit::none();
        self.bvh
            .ray_traverse(ray, &mut hit, |ray, id| {
                self.triangles[self.bvh.primitive_indices[id] as usize].intersect(ray)
            })
            .then(|| {
                (
                    hit.t,
                    self.bvh.primitive_indices[hit.primitive_id as usize] as usize,
                )
            })
    }

    /// Whether a surface lies on the unit ray within `distance` (shadow rays).
    pub fn blocked(&self, origin: Vec3, dir: Vec3, distance: f32) -> bool {
        let ray = Ray::new(origin.into(), dir.into(), 0.0, distance);
        !self.bvh.ray_traverse_miss(ray, |ray, id| {
            self.triangles[self.bvh.primitive_indices[id] as usize].intersect(ray)
        })
    }

    /// Distances to every surface crossing along the unit ray, ascending; crossings
    /// closer than 1e-5 of the ray's scale (one point on a shared edge of two
    /// triangles) count once.
    pub fn all_hits(&self, origin: Vec3, dir: Vec3) -> Vec<f32> {
        let ray = Ray::new_inf(origin.into(), dir.into());
        let mut hits = Vec::new();
        let mut none = RayHit::none();
        // Reporting no hit to the traversal keeps the ray whole: every triangle on it
        // is visited.
        self.bvh.ray_traverse(ray, &mut none, |ray, id| {
            let t = self.triangles[self.bvh.primitive_indices[id] as usize].intersect(ray);
            if t.is_finite() {
                hits.push(t);
            }
            f32::INFINITY
        });
        hits.sort_by(f32::total_cmp);
        let scale = hits.last().copied().unwrap_or(0.0).max(1.0);
        hits.dedup_by(|b, a| *b - *a < 1e-5 * scale);
        hits
    }

    /// The equirectangular range map seen from the origin (the camera), `width` x
    /// `height`, row by row, 0 where a ray hits nothing.
    pub fn ranges(&self, width: usize, height: usize) -> Vec<f32> {
        (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| {
                self.cast(Vec3::ZERO, pixel_ray(x, y, width, height))
                    .unwrap_or(0.0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room_box(lo: Vec3, hi: Vec3) -> TriangleMesh {
        TriangleMesh::cuboid(lo.to_array(), hi.to_array())
    }

    #[test]
    fn casts_hit_the_walls_of_a_box_at_their_distance() {
        let lo = Vec3::new(-2.0, -3.0, -1.5);
        let hi = Vec3::new(4.0, 1.0, 1.0);
        let scene = Scene::from_mesh(&room_box(lo, hi)).unwrap();
        let near = |a: Option<f32>, b: f32| (a.unwrap() - b).abs() < 1e-4;
        assert!(near(scene.cast(Vec3::ZERO, Vec3::X), 4.0));
        assert!(near(scene.cast(Vec3::ZERO, Vec3::NEG_Y), 3.0));
        assert!(near(scene.cast(Vec3::ZERO, Vec3::NEG_Z), 1.5));
        assert!(near(scene.cast(Vec3::new(1.0, 0.0, 0.0), Vec3::NEG_X), 3.0));
        let diagonal = Vec3::new(1.0, 0.0, 1.0).normalize();
        assert!(near(scene.cast(Vec3::ZERO, diagonal), 2f32.sqrt()));
        // From outside, looking away: nothing.
        assert_eq!(scene.cast(Vec3::new(10.0, 0.0, 0.0), Vec3::X), None);
    }

    #[test]
    fn a_depth_map_round_trips_through_its_surface() {
        let mesh = room_box(Vec3::new(-2.0, -3.0, -1.5), Vec3::new(4.0, 1.0, 1.0));
        let depth = Scene::from_mesh(&mesh).unwrap().ranges(256, 128);
        assert!(depth.iter().all(|&d| d > 1.0 && d < 6.0));
        let surface = Scene::from_depth(&depth, 256, 3.0).unwrap();
        // Seen again at another resolution (rays between the vertices), the surface
        // gives the box's ranges but where its triangles cut the box's edges.
        let truth = Scene::from_mesh(&mesh).unwrap().ranges(200, 100);
        let again = surface.ranges(200, 100);
        let errors: Vec<f32> = again
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).abs() / b)
            .collect();
        let close = errors.iter().filter(|&&e| e < 1e-3).count();
        assert!(close as f32 > 0.97 * errors.len() as f32, "{close} close");
        assert!(errors.iter().all(|&e| e < 0.05), "a ray missed or went far");
    }

    #[test]
    fn bad_meshes_are_errors() {
        let empty = TriangleMesh {
            verts: vec![],
            faces: vec![],
        };
        assert!(Scene::from_mesh(&empty).is_err());
        let dangling = TriangleMesh {
            verts: vec![[0.0; 3]; 3],
            faces: vec![[0, 1, 3]],
        };
        let e = Scene::from_mesh(&dangling).err().unwrap().to_string();
        assert!(e.contains("vertex 3"), "{e}");
    }
}
