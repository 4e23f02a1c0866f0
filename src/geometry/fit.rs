//! Fitting a room mesh to a depth map of the same view: the layout network's shape, at
//! the distances the depth gives.
//!
//! The shipped Deep3DLayout draws a room's shape better than its size: on the validation
//! set its walls stood about 1.5 times too far (floor areas 2-5 times too large) while
//! its floor and ceiling heights were right, and an earlier SliceNet's depth of the
//! same views was within 5% in six rooms of nine. `fit_to_depth` takes
//! the size from the depth:
//!
//! - **Walls.** In each image column the wall's horizontal distance is where the
//!   ceiling meets it: the farthest horizontal distance `d cos(latitude)` in the run
//!   of the column's pixels, down from the zenith, that lie near the ceiling's height
//!   (no lower than CEILING_TOLERANCE of the column's ceiling height below it, taken
//!   near the zenith; higher ones are passed over), up to the first lower one. Lower
//!   down a column sees past furniture and through doorways, windows and alcoves to
//!   what lies beyond the room (a high percentile of a column's distances put two of
//!   the example room's walls about 2.5 times too far); the ceiling's edge is seldom
//!   hidden. The mesh's own wall distance
//!   is where a horizontal ray from the camera meets it at that longitude. The log of
//!   their ratio, smoothed along the longitude (a Gaussian of SMOOTHING_DEGREES,
//!   wrapping; columns without depth or without a hit count for nothing, and those
//!   far from any that counts take the median), scales every vertex horizontally at
//!   its longitude.
//! - **Far views.** A network's depth may carry the ceiling on past a near wall into
//!   what a window or a doorway near the ceiling's height shows (on the validation set
//!   up to 6 times the wall's distance, in a room where the camera stood 0.77 m from a
//!   window). A column whose ratio is more than FAR_VIEW_FACTOR times the median ratio
//!   of the known columns within FAR_VIEW_DEGREES either side (itself included)
//!   counts for nothing. Only too far: a ceiling's edge hidden nearer than its wall
//!   is rare, and a mesh whose shape is wrong (a box for an L-shaped room) needs the
//!   columns that differ from it. A wing that far beyond the mesh's wall over less
//!   than half the window is dropped too, and keeps the mesh's shape there.
//! - **Floor and ceiling.** The median ratio of the depth's height (`d sin(latitude)`) to
//!   the mesh's, over pixels within CAP_DEGREES of the nadir (zenith), scales the
//!   vertices below (above) the camera vertically.
//!
//! The walls' and caps' rule and constants were chosen on synthetic rooms (20 held out
//! of `synth --seed 1000019`, and the example room) with an earlier SliceNet's depth,
//! each candidate's validation score seen beside them; the far views' on the
//! validation set, 30 held-out rooms of `--seed 1000028` and the example, with the depth
//! of two earlier SliceNets (CHANGELOG.md). The figures are in weights/layout_synth_256x512.md.

use glam::Vec3;

use crate::error::{Error, Result};
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::raycast::Scene;
use crate::geometry::{blur, pixel_ray};

/// A column's ceiling height is the median height of its pixels between this latitude
/// and [`CEILING_TO_DEGREES`], degrees.
pub const CEILING_FROM_DEGREES: f32 = 60.0;
/// The upper latitude of the band that gives a column's ceiling height
/// ([`CEILING_FROM_DEGREES`]), degrees.
pub const CEILING_TO_DEGREES: f32 = 85.0;
/// Pixels above the horizon and below this latitude, degrees, whose height lies within
/// [`CEILING_TOLERANCE`] of the column's ceiling height, are the ceiling and the top of
/// the walls.
pub const WALL_TOP_DEGREES: f32 = 80.0;
/// How far a pixel's height may lie from its column's ceiling height, as a fraction of
/// it, to count as the ceiling or the top of a wall: those higher are passed over, the
/// first lower one ends the run ([`WALL_TOP_DEGREES`]).
pub const CEILING_TOLERANCE: f32 = 0.25;
/// Standard deviation of the smoothing of the wall scale along the longitude, degrees.
pub const SMOOTHING_DEGREES: f32 = 11.25;
/// Pixels within this angle of the nadir (zenith) give the floor's (ceiling's) height.
pub const CAP_DEGREES: f32 = 30.0;
/// A column's wall scale more than this many times the median scale of the known
/// columns within FAR_VIEW_DEGREES either side is taken for a far view, not a wall.
pub const FAR_VIEW_FACTOR: f32 = 1.5;
/// Half the width of the window of columns whose median a column's wall scale is
/// compared with, degrees.
pub const FAR_VIEW_DEGREES: f32 = 90.0;

/// `mesh` (the network frame: camera at the origin, Z up) scaled to agree with `metres`,
/// a depth map of the same view (row-major, `width` columns, range along each pixel's
/// ray; 0, negative or infinite = no depth). The camera must be level (Z up). Errors
/// on a NaN depth, or where no column shows both the ceiling's edge and a wall of the
/// mesh.
pub fn fit_to_depth(mesh: &TriangleMesh, metres: &[f32], width: usize) -> Result<TriangleMesh> {
    let problem = |message: String| Error::Input {
        name: "depth to fit the layout to".into(),
        message,
    };
    if width == 0 || metres.is_empty() || metres.len() % width != 0 {
        return Err(problem(format!(
            "{} values do not make rows of {width}",
            metres.len()
        )));
    }
    let height = metres.len() / width;
    if let Some(i) = metres.iter().position(|d| d.is_nan()) {
        return Err(problem(format!(
            "pixel ({}, {}) holds {}: depths are metres, 0 or infinity where there is none",
            i % width,
            i / width,
            metres[i]
        )));
    }
    let valid = |d: f32| d.is_finite() && d > 0.0;
    let scene = Scene::from_mesh(mesh)?;
    let latitude = |y: usize| pixel_ray(0, y, width, height).z.asin();

    // Log of the wall scale per column, with a weight of 1 where it is known.
    let rows: Vec<(usize, f32)> = (0..height).map(|y| (y, latitude(y))).collect();
    let mut log_scale = vec![0.0; width];
    let mut known = vec![0.0; width];
    for x in 0..width {
        // The column's points: (latitude, horizontal distance, height above the camera).
        let points: Vec<(f32, f32, f32)> = rows
            .iter()
            .map(|&(y, lat)| (metres[y * width + x], lat))
            .filter(|&(d, _)| valid(d))
            .map(|(d, lat)| (lat, d * lat.cos(), d * lat.sin()))
            .collect();
        let mut heights: Vec<f32> = points
            .iter()
            .filter(|p| (CEILING_FROM_DEGREES..=CEILING_TO_DEGREES).contains(&p.0.to_degrees()))
            .map(|p| p.2)
            .collect();
        let Some(ceiling) = median(&mut heights).filter(|&c| c > 0.0) else {
            continue;
        };
        // Down from the zenith, the run of points near the ceiling's height: the
        // ceiling and the top of the wall, up to the first point below (a lintel's
        // lower edge, or the wall's). Past it a doorway may see far.
        // Points higher than the ceiling (a skylight, noise) are passed over.
        let wall = points
            .iter()
            .filter(|p| p.0 > 0.0 && p.0.to_degrees() < WALL_TOP_DEGREES)
            .filter(|p| p.2 <= (1.0 + CEILING_TOLERANCE) * ceiling)
            .take_while(|p| p.2 >= (1.0 - CEILING_TOLERANCE) * ceiling)
            .map(|p| p.1)
            .fold(0.0, f32::max);
        let Some(mesh_wall) = horizontal_distance(&scene, pixel_ray(x, 0, width, height)) else {
            continue;
        };
        if wall <= 0.0 || mesh_wall <= 0.0 {
            continue;
        }
        log_scale[x] = (wall / mesh_wall).ln();
        known[x] = 1.0;
    }
    if known.iter().all(|&k| k == 0.0) {
        return Err(problem(format!(
            "no column of the {width}x{height} map shows where its ceiling meets a wall \
             of the mesh"
        )));
    }
    pass_over_far_views(&log_scale, &mut known);
    // A normalised blur: unknown columns take their neighbours' scale, and those far
    // from any known column (3 sigma) the median known scale, blended in smoothly.
    let mut known_scales: Vec<f32> = log_scale
        .iter()
        .zip(&known)
        .filter(|&(_, &k)| k > 0.0)
        .map(|(&s, _)| s)
        .collect();
    // The column of the least scale is known: checked above, and never a far view.
    let median_scale = median(&mut known_scales).expect("a known column");
    let sigma = SMOOTHING_DEGREES / 360.0 * width as f32;
    let weighted: Vec<f32> = log_scale.iter().zip(&known).map(|(s, k)| s * k).collect();
    let (weighted, known) = (
        blur(&weighted, width, 1, sigma),
        blur(&known, width, 1, sigma),
    );
    const MEDIAN_WEIGHT: f32 = 1e-2;
    let wall_scale: Vec<f32> = weighted
        .iter()
        .zip(&known)
        .map(|(s, k)| ((s + MEDIAN_WEIGHT * median_scale) / (k + MEDIAN_WEIGHT)).exp())
        .collect();

    // Floor (below the camera) and ceiling (above) height ratios, from every pixel of
    // a map up to 512 wide and a grid of that many of a larger one.
    let stride = width.div_ceil(512);
    let cap = |upward: bool| {
        let mut ratios: Vec<f32> = (0..height)
            .step_by(stride)
            .filter(|&y| {
                let lat = latitude(y);
                lat.abs() >= (90.0 - CAP_DEGREES).to_radians() && (lat > 0.0) == upward
            })
            .flat_map(|y| (0..width).step_by(stride).map(move |x| (x, y)))
            .filter(|&(x, y)| valid(metres[y * width + x]))
            .filter_map(|(x, y)| {
                let hit = scene.cast(Vec3::ZERO, pixel_ray(x, y, width, height))?;
                Some(metres[y * width + x] / hit)
            })
            .collect();
        median(&mut ratios).unwrap_or(1.0)
    };
    let (floor_scale, ceiling_scale) = (cap(false), cap(true));

    let verts = mesh
        .verts
        .iter()
        .map(|&[x, y, z]| {
            // The vertex's longitude as a continuous column, interpolated with wrap.
            let column = crate::geometry::pixel_at(Vec3::new(x, y, z), width, height)[0];
            let left = column.floor();
            let t = column - left;
            let at = |c: f32| wall_scale[(c as isize).rem_euclid(width as isize) as usize];
            let s = at(left) * (1.0 - t) + at(left + 1.0) * t;
            let vertical = if z < 0.0 { floor_scale } else { ceiling_scale };
            [x * s, y * s, z * vertical]
        })
        .collect();
    Ok(TriangleMesh {
        verts,
        faces: mesh.faces.clone(),
    })
}

/// The median (the upper one of an even count) of `values`, reordering them; `None`
/// for none.
fn median(values: &mut [f32]) -> Option<f32> {
    let mid = values.len() / 2;
    (!values.is_empty()).then(|| *values.select_nth_unstable_by(mid, f32::total_cmp).1)
}

/// Marks unknown the known columns whose log wall scale exceeds the median of the
/// known columns within FAR_VIEW_DEGREES either side (wrapping) by more than
/// ln FAR_VIEW_FACTOR. The column of the least scale stays known.
fn pass_over_far_views(log_scale: &[f32], known: &mut [f32]) {
    let width = known.len() as isize;
    let half = (FAR_VIEW_DEGREES / 360.0 * width as f32).round() as isize;
    let far: Vec<bool> = (0..width)
        .map(|x| {
            if known[x as usize] == 0.0 {
                return false;
            }
            let mut around: Vec<f32> = (x - half..=x + half)
                .map(|c| c.rem_euclid(width) as usize)
                .filter(|&c| known[c] > 0.0)
                .map(|c| log_scale[c])
                .collect();
            median(&mut around).is_some_and(|m| log_scale[x as usize] - m > FAR_VIEW_FACTOR.ln())
        })
        .collect();
    for (k, far) in known.iter_mut().zip(far) {
        if far {
            *k = 0.0;
        }
    }
}

/// Horizontal distance from the camera to `scene` at the longitude of `ray`: the mean
/// of two rays just above and below the horizon, of those that hit. (One along the
/// horizon can slip between two triangles meeting on it, as an icosphere's do.)
fn horizontal_distance(scene: &Scene, ray: Vec3) -> Option<f32> {
    let horizontal = (ray * Vec3::new(1.0, 1.0, 0.0)).normalize();
    let (sin, cos) = 0.01f32.sin_cos();
    let hits: Vec<f32> = [sin, -sin]
        .iter()
        .filter_map(|&z| scene.cast(Vec3::ZERO, horizontal * cos + Vec3::Z * z))
        .map(|t| t * cos)
        .collect();
    (!hits.is_empty()).then(|| hits.iter().sum::<f32>() / hits.len() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The depth map a box room gives from the camera, `width` x `width / 2`.
    fn depth_of(room: &TriangleMesh, width: usize) -> Vec<f32> {
        Scene::from_mesh(room).unwrap().ranges(width, width / 2)
    }

    /// `depth_of(room, width)` with each pixel's range replaced by `edit(ray, range)`.
    fn edited_depth_of(
        room: &TriangleMesh,
        width: usize,
        edit: impl Fn(Vec3, f32) -> f32,
    ) -> Vec<f32> {
        let mut depth = depth_of(room, width);
        for (i, d) in depth.iter_mut().enumerate() {
            *d = edit(pixel_ray(i % width, i / width, width, width / 2), *d);
        }
        depth
    }

    fn extent(mesh: &TriangleMesh, axis: usize) -> [f32; 2] {
        mesh.verts.iter().fold([f32::MAX, f32::MIN], |[lo, hi], v| {
            [lo.min(v[axis]), hi.max(v[axis])]
        })
    }

    /// The fitted mesh spans the room along every axis, to 1 mm.
    fn assert_extents_match(fitted: &TriangleMesh, room: &TriangleMesh) {
        for axis in 0..3 {
            let ([lo, hi], [want_lo, want_hi]) = (extent(fitted, axis), extent(room, axis));
            assert!(
                (lo - want_lo).abs() < 1e-3 && (hi - want_hi).abs() < 1e-3,
                "axis {axis}: fitted {lo}..{hi}, the room {want_lo}..{want_hi}"
            );
        }
    }

    /// A box twice the true size, fitted to the true room's depth, takes its size: the
    /// walls from the columns, the floor and ceiling from the caps.
    #[test]
    fn a_mesh_takes_the_size_of_the_room_its_depth_shows() {
        let room = TriangleMesh::cuboid([-1.5, -2.0, -1.6], [2.5, 1.0, 1.1]);
        let guess = TriangleMesh::cuboid([-3.0, -4.0, -2.0], [5.0, 2.0, 1.5]);
        let fitted = fit_to_depth(&guess, &depth_of(&room, 256), 256).unwrap();
        // Every ratio is exactly 1/2 (walls) or the heights' (caps): f32 rounding.
        assert_extents_match(&fitted, &room);
    }

    /// A sphere fitted to an off-centre room's depth follows the walls at every
    /// longitude: the columns, the seam and the vertices' longitudes line up.
    #[test]
    fn a_sphere_takes_the_walls_of_an_off_centre_room() {
        let room = TriangleMesh::cuboid([-1.0, -3.0, -1.5], [2.5, 1.5, 1.2]);
        let scene = Scene::from_mesh(&room).unwrap();
        let mut sphere = crate::geometry::icosphere::ico_sphere(3);
        sphere
            .verts
            .iter_mut()
            .for_each(|v| *v = v.map(|c| 3.0 * c));
        let fitted = fit_to_depth(&sphere, &depth_of(&room, 512), 512).unwrap();
        let corners = [[-1.0f32, -3.0], [2.5, -3.0], [2.5, 1.5], [-1.0, 1.5]];
        let mut worst = 0.0f32;
        for v in fitted.verts.iter().filter(|v| v[2].abs() < 0.15) {
            let dir = Vec3::new(v[0], v[1], 0.0).normalize();
            // The smoothing rounds the corners; away from them the walls are flat.
            let near_corner = corners.iter().any(|c| {
                Vec3::new(c[0], c[1], 0.0).normalize().dot(dir) > 25f32.to_radians().cos()
            });
            if near_corner {
                continue;
            }
            let wall = scene.cast(Vec3::ZERO, dir).unwrap();
            worst = worst.max((Vec3::new(v[0], v[1], 0.0).length() / wall).ln().abs());
        }
        // The smoothing's own error where a near wall is seen obliquely: ln(sec) bends,
        // by sigma^2 / 2 * sec^2, 4% at 45 degrees (measured worst: 4.5%). A longitude
        // mirrored or shifted would put walls 1 m and 2.5 m away in each other's place.
        assert!(worst < 0.06, "a wall is off by {:.1}%", 100.0 * worst);
    }

    /// Furniture in front of a wall does not pull it in, and a doorway seeing far
    /// beyond another does not push it out: the walls are where the ceiling meets them.
    #[test]
    fn furniture_and_doorways_do_not_move_the_walls() {
        let room = TriangleMesh::cuboid([-2.0, -2.0, -1.6], [2.0, 2.0, 1.0]);
        let width = 256;
        let depth = edited_depth_of(&room, width, |ray, d| {
            let hit = ray * d;
            if hit.y < -1.999 && hit.x.abs() < 0.5 && hit.z < 0.4 {
                // A doorway 1 m wide and 2 m high in the wall ahead, the next room
                // 2.5 times as deep.
                d * 2.5
            } else if hit.x > 1.999 && hit.y.abs() < 1.0 && hit.z < 0.85 {
                // A wardrobe 2.45 m high against the wall on the right, 0.15 m
                // short of the ceiling: its front 40% nearer than the wall.
                d * 0.6
            } else {
                d
            }
        });
        assert_extents_match(&fit_to_depth(&room, &depth, width).unwrap(), &room);
    }

    /// A window in a near wall whose view the depth draws as the ceiling going on
    /// 2.5 times as far (as networks do) does not push that wall out.
    #[test]
    fn a_far_view_drawn_as_ceiling_does_not_push_the_wall_out() {
        let room = TriangleMesh::cuboid([-3.0, -3.0, -1.6], [1.0, 3.0, 1.0]);
        let width = 256;
        let depth = edited_depth_of(&room, width, |ray, d| {
            let hit = ray * d;
            if ray.z > 0.0 && hit.x > 0.999 && hit.y.abs() < 0.3 {
                // The ceiling's plane, out to 2.5 times the wall: a window 0.6 m
                // wide, 1 m away, 33 degrees of columns scaled 2.5 times.
                (1.0 / ray.z).min(2.5 * d)
            } else {
                d
            }
        });
        // Vertices on the wall at the window's longitudes, not only the corners.
        let fine = (0..3).fold(room.clone(), |mesh, _| mesh.subdivide().0);
        assert_extents_match(&fit_to_depth(&fine, &depth, width).unwrap(), &room);
    }

    #[test]
    fn bad_depth_is_an_error_naming_the_problem() {
        let room = TriangleMesh::cuboid([-2.0, -2.0, -1.6], [2.0, 2.0, 1.0]);
        let mut depth = depth_of(&room, 64);
        let empty = vec![0.0; depth.len()];
        let err = fit_to_depth(&room, &empty, 64).unwrap_err().to_string();
        assert!(err.contains("no column"), "{err}");
        depth[70] = f32::NAN;
        let err = fit_to_depth(&room, &depth, 64).unwrap_err().to_string();
        assert!(err.contains("pixel (6, 1)") && err.contains("NaN"), "{err}");
        let err = fit_to_depth(&room, &depth[..100], 64)
            .unwrap_err()
            .to_string();
        assert!(err.contains("rows of 64"), "{err}");
    }
}
