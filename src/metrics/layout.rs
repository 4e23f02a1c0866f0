//! Layout metrics of two closed room meshes: 3D IoU of their volumes (voxel centres
//! tested inside by ray parity), 2D IoU of their floor footprints (vertical rays),
//! Chamfer distance and F-scores on uniformly sampled surface points; and the ground
//! truth of the common corner annotation (`label_cor`).

use glam::Vec3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::raycast::Scene;

/// Resolution and sampling of the layout metrics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutParams {
    /// Grid cells along the longest side of the two meshes' joint bounding box (3D
    /// IoU), and of its floor rectangle (2D IoU).
    pub voxels: usize,
    /// Points sampled on each surface for Chamfer and F-scores.
    pub samples: usize,
    /// Seed of the surface sampling (the same for both meshes, so a mesh compared with
    /// itself gets the same points).
    pub seed: u64,
}

impl Default for LayoutParams {
    fn default() -> Self {
        Self {
            voxels: 128,
            samples: 10_000,
            seed: 0,
        }
    }
}

/// Distances (metres) at which F-scores are reported.
pub const F_SCORE_TAUS: [f32; 3] = [0.1, 0.3, 0.5];

fn not_closed(which: &str, problem: String) -> Error {
    Error::Input {
        name: which.into(),
        message: format!("the mesh is not closed, so it has no inside: {problem}"),
    }
}

/// `iou3d`, `iou2d`, `chamfer` (PyTorch3D's: the mean squared distance from each
/// sample to the other set's nearest, summed over both directions, m^2) and
/// `fscore_{tau}` for [`F_SCORE_TAUS`], in that order. Both meshes must be closed.
pub fn layout_metrics(
    pred: &TriangleMesh,
    gt: &TriangleMesh,
    params: &LayoutParams,
) -> Result<Vec<(String, f64)>> {
    for (which, m) in [("prediction", pred), ("ground truth", gt)] {
        if let Some(problem) = m.closedness_problem() {
            return Err(not_closed(which, problem));
        }
    }
    let (sp, sg) = (Scene::from_mesh(pred)?, Scene::from_mesh(gt)?);
    let (lo, hi) = joint_bounds(pred, gt);
    let mut out = vec![
        ("iou3d".to_string(), iou3d(&sp, &sg, lo, hi, params.voxels)),
        ("iou2d".to_string(), iou2d(&sp, &sg, lo, hi, params.voxels)),
    ];
    // The same seed for both: a mesh compared with itself gets the same points.
    let sample = |m| sample_surface(m, params.samples, &mut StdRng::seed_from_u64(params.seed));
    let (a, b) = (sample(pred), sample(gt));
    let (ab, ba) = (nearest_distances(&a, &b), nearest_distances(&b, &a));
    let mean_sq = |d: &[f32]| d.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / d.len() as f64;
    out.push(("chamfer".to_string(), mean_sq(&ab) + mean_sq(&ba)));
    for tau in F_SCORE_TAUS {
        let within = |d: &[f32]| d.iter().filter(|&&x| x <= tau).count() as f64 / d.len() as f64;
        let (precision, recall) = (within(&ab), within(&ba));
        let f = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
        };
        out.push((format!("fscore_{tau}"), f));
    }
    Ok(out)
}

fn joint_bounds(a: &TriangleMesh, b: &TriangleMesh) -> (Vec3, Vec3) {
    a.verts.iter().chain(&b.verts).fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), v| (lo.min(Vec3::from(*v)), hi.max(Vec3::from(*v))),
    )
}

/// Whether each cell centre along the ray from `origin` along `dir` is inside: the
/// number of surface crossings before it is odd.
fn inside_along(scene: &Scene, origin: Vec3, dir: Vec3, centres: &[f32]) -> Vec<bool> {
    let hits = scene.all_hits(origin, dir);
    centres
        .iter()
        .map(|&t| hits.iter().filter(|&&h| h < t).count() % 2 == 1)
        .collect()
}

/// Grid cells of side `step` over [lo, hi] on one axis; the grid is offset by an odd
/// fraction of a cell so that no centre lies on an axis-aligned face or edge.
fn cell_centres(lo: f32, hi: f32, step: f32) -> Vec<f32> {
    let n = ((hi - lo) / step).ceil() as usize + 1;
    (0..n)
        .map(|i| lo - 0.37 * step + (i as f32 + 0.5) * step)
        .collect()
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let both = a.iter().zip(b).filter(|(a, b)| **a && **b).count();
    let either = a.iter().zip(b).filter(|(a, b)| **a || **b).count();
    if either == 0 {
        0.0
    } else {
        both as f64 / either as f64
    }
}

fn iou3d(a: &Scene, b: &Scene, lo: Vec3, hi: Vec3, voxels: usize) -> f64 {
    let step = (hi - lo).max_element() / voxels.max(1) as f32;
    let (xs, ys, zs) = (
        cell_centres(lo.x, hi.x, step),
        cell_centres(lo.y, hi.y, step),
        cell_centres(lo.z, hi.z, step),
    );
    let start = lo.x - 1.0;
    let along: Vec<f32> = xs.iter().map(|x| x - start).collect();
    let (mut ia, mut ib) = (Vec::new(), Vec::new());
    for &y in &ys {
        for &z in &zs {
            let origin = Vec3::new(start, y, z);
            ia.extend(inside_along(a, origin, Vec3::X, &along));
            ib.extend(inside_along(b, origin, Vec3::X, &along));
        }
    }
    iou(&ia, &ib)
}

fn iou2d(a: &Scene, b: &Scene, lo: Vec3, hi: Vec3, voxels: usize) -> f64 {
    let step = (hi.x - lo.x).max(hi.y - lo.y) / voxels.max(1) as f32;
    let below = lo.z - 1.0;
    let (mut fa, mut fb) = (Vec::new(), Vec::new());
    for &x in &cell_centres(lo.x, hi.x, step) {
        for &y in &cell_centres(lo.y, hi.y, step) {
            // A vertical line through the footprint crosses the surface twice or more.
            let origin = Vec3::new(x, y, below);
            fa.push(a.all_hits(origin, Vec3::Z).len() >= 2);
            fb.push(b.all_hits(origin, Vec3::Z).len() >= 2);
        }
    }
    iou(&fa, &fb)
}

/// `n` points uniformly distributed over the mesh's surface (area-weighted faces,
/// uniform barycentric coordinates).
pub fn sample_surface(mesh: &TriangleMesh, n: usize, rng: &mut StdRng) -> Vec<Vec3> {
    let tri = |f: &[u32; 3]| f.map(|i| Vec3::from(mesh.verts[i as usize]));
    let mut cumulative = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0f64;
    for f in &mesh.faces {
        let [a, b, c] = tri(f);
        total += f64::from((b - a).cross(c - a).length() * 0.5);
        cumulative.push(total);
    }
    (0..n)
        .map(|_| {
            let r = rng.random::<f64>() * total;
            let k = cumulative
                .partition_point(|&c| c < r)
                .min(mesh.faces.len() - 1);
            let [a, b, c] = tri(&mesh.faces[k]);
            let (u, v): (f32, f32) = (rng.random(), rng.random());
            let su = u.sqrt();
            a * (1.0 - su) + b * (su * (1.0 - v)) + c * (su * v)
        })
        .collect()
}

/// For each point of `from`, the distance to the nearest point of `to` (k-d tree).
fn nearest_distances(from: &[Vec3], to: &[Vec3]) -> Vec<f32> {
    let points: Vec<[f32; 3]> = to.iter().map(|p| p.to_array()).collect();
    let tree: kiddo::ImmutableKdTree<f32, 3> = kiddo::ImmutableKdTree::new_from_slice(&points);
    from.iter()
        .map(|p| {
            tree.nearest_one::<kiddo::SquaredEuclidean>(&p.to_array())
                .distance
                .sqrt()
        })
        .collect()
}

/// The room of a `label_cor` annotation (HorizonNet's format: one `x y` pixel pair per
/// line in a `width` x `height` panorama, 1024x512 for the public datasets; for each
/// wall corner its ceiling point, then its floor point, corners in order around the
/// room), with the camera `camera_height` metres above the floor: floor corners are
/// where their rays meet the floor plane, the ceiling at the mean height their ceiling
/// points give. A closed prism in the project's frame (camera at the origin, Z up),
/// outward faces.
pub fn room_from_corners(
    text: &str,
    [width, height]: [usize; 2],
    camera_height: f32,
) -> Result<TriangleMesh> {
    let bad = |message: String| Error::Input {
        name: "label_cor".into(),
        message,
    };
    let mut points = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: Vec<f32> = line
            .split_whitespace()
            .map(|x| x.parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad(format!("line {}: {line:?} is not two numbers", n + 1)))?;
        if v.len() != 2 {
            return Err(bad(format!("line {}: {line:?} is not two numbers", n + 1)));
        }
        points.push((n + 1, v[0], v[1]));
    }
    if points.len() < 6 || points.len() % 2 != 0 {
        return Err(bad(format!(
            "{} points: a room needs ceiling/floor pairs for at least 3 corners",
            points.len()
        )));
    }
    let ray = |x: f32, y: f32| crate::geometry::ray_at([x, y], width, height);
    let mut floor = Vec::new();
    let mut ceiling_heights = Vec::new();
    for pair in points.chunks(2) {
        let [(lc, xc, yc), (lf, xf, yf)] = [pair[0], pair[1]];
        let (up, down) = (ray(xc, yc), ray(xf, yf));
        if down.z >= -1e-4 {
            return Err(bad(format!(
                "line {lf}: a floor corner must lie below the horizon"
            )));
        }
        if up.z <= 1e-4 {
            return Err(bad(format!(
                "line {lc}: a ceiling corner must lie above the horizon"
            )));
        }
        let p = down * (camera_height / -down.z);
        floor.push([p.x, p.y]);
        let r = p.x.hypot(p.y);
        ceiling_heights.push(r * up.z / up.x.hypot(up.y));
    }
    let ceiling = ceiling_heights.iter().sum::<f32>() / ceiling_heights.len() as f32;
    prism(&floor, -camera_height, ceiling)
}

/// The closed prism over the simple polygon `floor` (XY) from `z0` to `z1`, outward.
pub fn prism(floor: &[[f32; 2]], z0: f32, z1: f32) -> Result<TriangleMesh> {
    let n = floor.len();
    // Counter-clockwise seen from above, so that the winding below is outward.
    let area: f32 = (0..n)
        .map(|i| {
            let (a, b) = (floor[i], floor[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    let ring: Vec<[f32; 2]> = if area < 0.0 {
        floor.iter().rev().copied().collect()
    } else {
        floor.to_vec()
    };
    let flat: Vec<f64> = ring
        .iter()
        .flat_map(|p| [f64::from(p[0]), f64::from(p[1])])
        .collect();
    let caps = earcutr::earcut(&flat, &[], 2).map_err(|e| Error::Input {
        name: "floor polygon".into(),
        message: format!("cannot be triangulated: {e:?}"),
    })?;
    if caps.len() != 3 * (n - 2) {
        return Err(Error::Input {
            name: "floor polygon".into(),
            message: "is not a simple polygon (its edges cross)".into(),
        });
    }
    let mut verts: Vec<[f32; 3]> = ring.iter().map(|p| [p[0], p[1], z0]).collect();
    verts.extend(ring.iter().map(|p| [p[0], p[1], z1]));
    let n32 = n as u32;
    let mut faces = Vec::new();
    for t in caps.chunks(3) {
        let [a, b, c] = [t[0] as u32, t[1] as u32, t[2] as u32];
        // earcut keeps the ring's (counter-clockwise) order: the ceiling faces up, the
        // floor is reversed to face down.
        let ccw = {
            let (p, q, r) = (ring[t[0]], ring[t[1]], ring[t[2]]);
            (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]) > 0.0
        };
        let [a, b, c] = if ccw { [a, b, c] } else { [a, c, b] };
        faces.push([a + n32, b + n32, c + n32]);
        faces.push([a, c, b]);
    }
    for i in 0..n32 {
        let j = (i + 1) % n32;
        faces.push([i, j, j + n32]);
        faces.push([i, j + n32, i + n32]);
    }
    Ok(TriangleMesh { verts, faces })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(m: &[(String, f64)], name: &str) -> f64 {
        m.iter().find(|(n, _)| n == name).unwrap().1
    }

    fn params() -> LayoutParams {
        LayoutParams {
            voxels: 80,
            samples: 20_000,
            seed: 1,
        }
    }

    #[test]
    fn a_box_against_itself_and_moved_boxes() {
        let a = TriangleMesh::cuboid([0.0, 0.0, 0.0], [4.0, 3.0, 2.5]);
        let m = layout_metrics(&a, &a, &params()).unwrap();
        assert_eq!(get(&m, "iou3d"), 1.0);
        assert_eq!(get(&m, "iou2d"), 1.0);
        assert_eq!(
            get(&m, "chamfer"),
            0.0,
            "the same points on the same surface"
        );
        assert_eq!(get(&m, "fscore_0.1"), 1.0, "{m:?}");
        // Shifted 1 m along X: overlap 3 x 3 x 2.5 of a union 5 x 3 x 2.5.
        let shifted = TriangleMesh::cuboid([1.0, 0.0, 0.0], [5.0, 3.0, 2.5]);
        let m = layout_metrics(&shifted, &a, &params()).unwrap();
        assert!((get(&m, "iou3d") - 0.6).abs() < 0.02, "{m:?}");
        assert!((get(&m, "iou2d") - 0.6).abs() < 0.02, "{m:?}");
        // Twice as long and wide, same height, same corner: a quarter of the volume.
        let big = TriangleMesh::cuboid([0.0, 0.0, 0.0], [8.0, 6.0, 2.5]);
        let m = layout_metrics(&a, &big, &params()).unwrap();
        assert!((get(&m, "iou3d") - 0.25).abs() < 0.02, "{m:?}");
        assert!((get(&m, "iou2d") - 0.25).abs() < 0.02, "{m:?}");
    }

    #[test]
    fn f_scores_of_a_box_raised_by_20_cm() {
        let a = TriangleMesh::cuboid([0.0, 0.0, 0.0], [4.0, 3.0, 2.5]);
        let b = TriangleMesh::cuboid([0.0, 0.0, 0.2], [4.0, 3.0, 2.7]);
        let m = layout_metrics(&a, &b, &params()).unwrap();
        // Floor and ceiling points are 0.2 m from the other surface; wall points below
        // z = 0.1 (or above 2.6 for the other box) are more than 0.1 m away. Area 59 m^2
        // of which walls above 0.1 m: 14 m x 2.4 m.
        let within = 14.0 * 2.4 / 59.0;
        assert!((get(&m, "fscore_0.1") - within).abs() < 0.04, "{m:?}");
        assert!(get(&m, "fscore_0.3") > 0.99, "{m:?}");
        assert!((get(&m, "iou3d") - 2.3 / 2.7).abs() < 0.02, "{m:?}");
        assert!((get(&m, "iou2d") - 1.0).abs() < 1e-9, "{m:?}");
        // Chamfer: about (24/59) of the points 0.2 m off, squared, both directions.
        assert!(
            (get(&m, "chamfer") - 2.0 * (24.0 / 59.0) * 0.04).abs() < 0.01,
            "{m:?}"
        );
    }

    #[test]
    fn open_meshes_are_refused() {
        let a = TriangleMesh::cuboid([0.0; 3], [1.0; 3]);
        let mut open = a.clone();
        open.faces.pop();
        let e = layout_metrics(&open, &a, &params())
            .unwrap_err()
            .to_string();
        assert!(e.contains("prediction") && e.contains("not closed"), "{e}");
    }

    #[test]
    fn corners_build_the_room_they_annotate() {
        // An L-shaped room, floor 1.6 m below the camera, ceiling 1.2 m above it.
        let floor = [
            [-2.0, -3.0],
            [3.0, -3.0],
            [3.0, 1.0],
            [0.5, 1.0],
            [0.5, 2.5],
            [-2.0, 2.5],
        ];
        let pixel = |p: Vec3| {
            let [x, y] = crate::geometry::pixel_at(p, 1024, 512);
            format!("{x} {y}\n")
        };
        let mut text = String::new();
        for [x, y] in floor {
            text += &pixel(Vec3::new(x, y, 1.2));
            text += &pixel(Vec3::new(x, y, -1.6));
        }
        let room = room_from_corners(&text, [1024, 512], 1.6).unwrap();
        assert_eq!(room.closedness_problem(), None);
        assert_eq!(room.verts.len(), 12);
        for (v, [x, y]) in room.verts.iter().zip(floor) {
            assert!(
                (v[0] - x).abs() < 1e-3 && (v[1] - y).abs() < 1e-3 && (v[2] + 1.6).abs() < 1e-4,
                "{v:?}"
            );
        }
        assert!(room.verts[6..].iter().all(|v| (v[2] - 1.2).abs() < 1e-3));
        // Its volume, by the divergence theorem (outward faces): L area x height.
        let volume: f32 = room
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| Vec3::from(room.verts[i as usize]));
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        let area = 5.0 * 4.0 + 2.5 * 1.5;
        assert!((volume - area * 2.8).abs() < 0.01, "volume {volume}");
        // Against the prism built directly: the same room.
        let m = layout_metrics(&room, &prism(&floor, -1.6, 1.2).unwrap(), &params()).unwrap();
        assert!(get(&m, "iou3d") > 0.99, "{m:?}");
        for bad in [
            "1 2\n3\n",
            "1 2\n3 4\n",
            "10 400\n20 100\n30 400\n40 100\n50 400\n60 100\n",
        ] {
            assert!(room_from_corners(bad, [1024, 512], 1.6).is_err(), "{bad:?}");
        }
    }
}
