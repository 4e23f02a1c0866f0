//! Test-time yaw averaging: a panorama turned about the vertical axis is a circular
//! shift of its columns, and seen in a mirror a flip of them, so a network can be run
//! on several such views of one image and its results turned back and averaged. The
//! networks are not equivariant to either (SliceNet's LSTM starts its sweep at the
//! first column; strided convolutions see other pixel phases), which is where the
//! gain comes from.

use glam::Vec3;

use crate::error::{Error, Result};
use crate::geometry::mesh::TriangleMesh;
use crate::geometry::raycast::Scene;
use crate::geometry::{pixel_at, ray_at};
use crate::tensor::HostTensor;

/// One view of a panorama: its columns shifted left by `shift`, then, if `mirror`,
/// flipped left to right.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct YawView {
    /// Columns the panorama is turned by (a circular shift to the left).
    pub shift: usize,
    /// Whether the turned panorama is then mirrored.
    pub mirror: bool,
}

impl YawView {
    /// The `turns` evenly spaced turns of a panorama `width` columns wide, each also
    /// mirrored: `2 * turns` views, the image itself first. `turns` 0 is refused.
    pub fn views(turns: usize, width: usize) -> Result<Vec<YawView>> {
        if turns == 0 || turns > width {
            return Err(Error::Input {
                name: "tta".into(),
                message: format!(
                    "takes 1 to {width} turns of a {width}-column panorama, not {turns}"
                ),
            });
        }
        Ok((0..turns)
            .flat_map(|k| {
                let shift = (k * width + turns / 2) / turns;
                [false, true].map(|mirror| YawView { shift, mirror })
            })
            .collect())
    }

    /// The column of the original that column `x` of this view shows.
    fn source_column(&self, x: usize, width: usize) -> usize {
        let x = if self.mirror { width - 1 - x } else { x };
        (x + self.shift) % width
    }

    /// This view of `t` (`[..., H, W]`: an image, a depth map or sparse samples).
    pub fn apply(&self, t: &HostTensor) -> HostTensor {
        let width = *t.shape.last().expect("a tensor has axes");
        let mut out = t.data.clone();
        for (row_out, row_in) in out.chunks_mut(width).zip(t.data.chunks(width)) {
            for (x, v) in row_out.iter_mut().enumerate() {
                *v = row_in[self.source_column(x, width)];
            }
        }
        HostTensor::new(&t.shape, out)
    }

    /// A point of the scene as seen in this view (network axes, the camera at the
    /// origin), back in the original's frame: the turn and the mirror keep its range
    /// and elevation and move its azimuth as they move the columns.
    pub fn undo_point(&self, p: Vec3, width: usize) -> Vec3 {
        let range = p.length();
        if range == 0.0 {
            return p;
        }
        // Any height serves: the elevation's row maps back to itself.
        let height = width / 2;
        let [x, y] = pixel_at(p, width, height);
        let x = if self.mirror {
            width as f32 - 1.0 - x
        } else {
            x
        };
        ray_at([x + self.shift as f32, y], width, height) * range
    }

    /// `t` (`[..., H, W]`, seen in this view) back in the original's columns.
    pub fn undo(&self, t: &HostTensor) -> HostTensor {
        let width = *t.shape.last().expect("a tensor has axes");
        let mut out = t.data.clone();
        for (row_out, row_in) in out.chunks_mut(width).zip(t.data.chunks(width)) {
            for (x, &v) in row_in.iter().enumerate() {
                row_out[self.source_column(x, width)] = v;
            }
        }
        HostTensor::new(&t.shape, out)
    }
}

/// The geometric mean over `views` of `predict` on each view of `inputs`, turned back
/// (depth averaged in log space, so that a view twice as far counts as much as one
/// half as far), per pixel over the views that give it a positive depth; 0 (no depth)
/// where none does. `predict` maps the views of the inputs (all `[..., H, W]` of one
/// width) to a depth map `[..., H, W]` of that width.
pub fn yaw_averaged_depth(
    views: &[YawView],
    inputs: &[&HostTensor],
    mut predict: impl FnMut(&[HostTensor]) -> Result<HostTensor>,
) -> Result<HostTensor> {
    // Per pixel: the sum of the logs of the positive depths, and how many there were.
    let mut logs: Vec<(f64, u32)> = Vec::new();
    let mut shape: Option<Vec<usize>> = None;
    for view in views {
        let seen: Vec<HostTensor> = inputs.iter().map(|t| view.apply(t)).collect();
        let depth = view.undo(&predict(&seen)?);
        let first = shape.get_or_insert_with(|| depth.shape.clone());
        if *first != depth.shape {
            return Err(Error::shape(
                "tta",
                format!(
                    "the views' depth maps differ in shape: {first:?} and {:?}",
                    depth.shape
                ),
            ));
        }
        logs.resize(depth.len(), (0.0, 0));
        for ((log_sum, n), &d) in logs.iter_mut().zip(&depth.data) {
            if d > 0.0 {
                *log_sum += f64::from(d).ln();
                *n += 1;
            }
        }
    }
    let shape = shape.ok_or_else(|| Error::Input {
        name: "tta".into(),
        message: "no views to average".into(),
    })?;
    let mean = |&(log_sum, n): &(f64, u32)| {
        if n == 0 {
            0.0
        } else {
            (log_sum / f64::from(n)).exp() as f32
        }
    };
    Ok(HostTensor::new(&shape, logs.iter().map(mean).collect()))
}

/// The room meshes `predict` gives for each of `views` of `rgb` (`[1, 3, H, W]`),
/// turned back and averaged along the first view's vertex directions: each vertex of
/// the first mesh moves to the geometric mean of its range there and the ranges at
/// which the ray from the camera through it meets the other meshes (the networks'
/// vertices are not the same points of the room in another view, so they are not
/// averaged one by one). The faces are the first mesh's.
pub fn yaw_averaged_mesh(
    views: &[YawView],
    rgb: &HostTensor,
    mut predict: impl FnMut(&HostTensor) -> Result<TriangleMesh>,
) -> Result<TriangleMesh> {
    let width = *rgb.shape.last().expect("a tensor has axes");
    let mut meshes = Vec::with_capacity(views.len());
    for view in views {
        let mut mesh = predict(&view.apply(rgb))?;
        for v in &mut mesh.verts {
            *v = view.undo_point(Vec3::from(*v), width).to_array();
        }
        meshes.push(mesh);
    }
    let Some((first, others)) = meshes.split_first() else {
        return Err(Error::Input {
            name: "tta".into(),
            message: "no views to average".into(),
        });
    };
    let scenes = others
        .iter()
        .map(Scene::from_mesh)
        .collect::<Result<Vec<_>>>()?;
    let verts = first
        .verts
        .iter()
        .map(|&v| {
            let p = Vec3::from(v);
            let range = p.length();
            if range == 0.0 {
                return v;
            }
            let dir = p / range;
            let (log_sum, n) = scenes
                .iter()
                .filter_map(|s| s.cast(Vec3::ZERO, dir))
                .fold((f64::from(range).ln(), 1.0), |(l, n), t| {
                    (l + f64::from(t).ln(), n + 1.0)
                });
            (dir * (log_sum / n).exp() as f32).to_array()
        })
        .collect();
    Ok(TriangleMesh {
        verts,
        faces: first.faces.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(h: usize, w: usize) -> HostTensor {
        HostTensor::new(&[1, h, w], (0..h * w).map(|i| 1.0 + i as f32).collect())
    }

    #[test]
    fn every_view_turns_back_to_the_original() {
        let t = ramp(3, 10);
        for view in YawView::views(4, 10).unwrap() {
            assert_eq!(view.undo(&view.apply(&t)), t, "{view:?}");
        }
        let shifted = YawView {
            shift: 3,
            mirror: false,
        }
        .apply(&t);
        assert_eq!(&shifted.data[..3], &[4.0, 5.0, 6.0]);
        let mirrored = YawView {
            shift: 0,
            mirror: true,
        }
        .apply(&t);
        assert_eq!(&mirrored.data[..2], &[10.0, 9.0]);
    }

    #[test]
    fn views_are_evenly_spaced_turns_and_their_mirrors() {
        let shifts: Vec<(usize, bool)> = YawView::views(3, 512)
            .unwrap()
            .iter()
            .map(|v| (v.shift, v.mirror))
            .collect();
        assert_eq!(
            shifts,
            [
                (0, false),
                (0, true),
                (171, false),
                (171, true),
                (341, false),
                (341, true)
            ]
        );
        assert!(YawView::views(0, 512).is_err());
        assert!(YawView::views(513, 512).is_err());
    }

    /// A network that sees a fixed room in every view, turned and mirrored with it:
    /// turned back, every view's mesh is the room again, and so is their average.
    #[test]
    fn meshes_turn_back_into_the_room_they_show() {
        let width = 64;
        // Subdivided twice, so that most vertices lie inside the faces, off the edges.
        let room = TriangleMesh::cuboid([-2.0, -1.4, -1.6], [2.3, 1.6, 1.0])
            .subdivide()
            .0
            .subdivide()
            .0;
        let views = YawView::views(3, width).unwrap();
        let rgb = HostTensor::zeros(&[1, 3, 32, width]);
        let mut k = 0;
        let averaged = yaw_averaged_mesh(&views, &rgb, |_| {
            // The room as this view shows it: the inverse of undo_point.
            let view = views[k];
            k += 1;
            let seen = |p: Vec3| {
                let [x, y] = pixel_at(p, width, width / 2);
                let x = x - view.shift as f32;
                let x = if view.mirror {
                    width as f32 - 1.0 - x
                } else {
                    x
                };
                ray_at([x, y], width, width / 2) * p.length()
            };
            Ok(TriangleMesh {
                verts: room
                    .verts
                    .iter()
                    .map(|&v| seen(Vec3::from(v)).to_array())
                    .collect(),
                faces: room.faces.clone(),
            })
        })
        .unwrap();
        for (a, b) in averaged.verts.iter().zip(&room.verts) {
            assert!(
                Vec3::from(*a).distance(Vec3::from(*b)) < 1e-4,
                "{a:?} {b:?}"
            );
        }
    }

    /// A network that sees the turn: the average of its turned-back maps is their
    /// geometric mean, and an equivariant one comes back unchanged.
    #[test]
    fn depth_is_averaged_in_log_space() {
        let t = ramp(2, 8);
        let views = YawView::views(2, 8).unwrap();
        let same = yaw_averaged_depth(&views, &[&t], |v| Ok(v[0].clone())).unwrap();
        for (a, b) in same.data.iter().zip(&t.data) {
            assert!((a - b).abs() < 1e-4 * b, "{a} {b}");
        }
        let mut k = 0;
        let scaled = yaw_averaged_depth(&views, &[&t], |v| {
            k += 1;
            let s = if k % 2 == 0 { 4.0 } else { 1.0 };
            Ok(HostTensor::new(
                &v[0].shape,
                v[0].data.iter().map(|x| x * s).collect(),
            ))
        })
        .unwrap();
        for (a, b) in scaled.data.iter().zip(&t.data) {
            assert!((a - 2.0 * b).abs() < 1e-4 * b, "{a} {b}");
        }
        // A pixel no view sees at a positive depth has none; one that some views do
        // averages those.
        let mut k = 0;
        let partial = yaw_averaged_depth(&views, &[&t], |v| {
            k += 1;
            let s = if k == 1 { 1.0 } else { -1.0 };
            Ok(HostTensor::new(
                &v[0].shape,
                v[0].data.iter().map(|x| x * s).collect(),
            ))
        })
        .unwrap();
        assert_eq!(partial.data, t.data);
        let none =
            yaw_averaged_depth(&views, &[&t], |v| Ok(HostTensor::zeros(&v[0].shape))).unwrap();
        assert!(none.data.iter().all(|&d| d == 0.0));
    }
}
