//! Gravity alignment: the networks expect a level panorama (Z up along gravity). A
//! camera tilted by `roll` and `pitch` (e.g. from an IMU) is levelled before inference
//! by resampling its panorama on the GPU, and the results are turned back into the
//! camera's frame after.

use glam::{Mat3, Vec3};

use crate::error::Result;
use crate::gpu::Gpu;
use crate::graph::{Executable, Graph, RunOptions};
use crate::tensor::HostTensor;

/// The camera's tilt against gravity, degrees: pitch about X (the image's right
/// quarter), roll about Y (the image's back, so the centre's forward axis), applied
/// roll first, as for the LiDAR heads in [`crate::sparse`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tilt {
    pub roll_deg: f32,
    pub pitch_deg: f32,
}

impl Tilt {
    pub fn is_level(&self) -> bool {
        self.roll_deg == 0.0 && self.pitch_deg == 0.0
    }

    /// Camera frame to the gravity-aligned frame.
    pub fn rotation(&self) -> Mat3 {
        Mat3::from_rotation_x(self.pitch_deg.to_radians())
            * Mat3::from_rotation_y(self.roll_deg.to_radians())
    }

    /// A point of the gravity-aligned frame (a levelled mesh or point cloud) in the
    /// camera's frame.
    pub fn to_camera(&self, v: [f32; 3]) -> [f32; 3] {
        (self.rotation().transpose() * Vec3::from(v)).to_array()
    }

    /// `[1, C, H, W]` equirectangular maps of the camera, levelled: each aligned ray
    /// samples the camera's map where it points in the camera's frame. `nearest` for
    /// depth (no blending across edges; sparse samples stay single), else bilinear.
    pub fn level(&self, gpu: &Gpu, map: &HostTensor, nearest: bool) -> Result<HostTensor> {
        rotate(gpu, map, self.rotation().transpose(), nearest)
    }

    /// The inverse of [`Tilt::level`]: an aligned map (a predicted depth) back in the
    /// camera's frame.
    pub fn unlevel(&self, gpu: &Gpu, map: &HostTensor, nearest: bool) -> Result<HostTensor> {
        rotate(gpu, map, self.rotation(), nearest)
    }
}

/// Runs the one-node rotation graph (pipelines are cached on the device).
fn rotate(gpu: &Gpu, map: &HostTensor, m: Mat3, nearest: bool) -> Result<HostTensor> {
    let mut g = Graph::new();
    let x = g.input("map", &map.shape)?;
    let rows = m.transpose().to_cols_array_2d();
    let y = g.rotate_equirect("rotated", x, rows, nearest)?;
    g.output(y);
    let exe = Executable::new(gpu, g)?;
    let mut out = exe.run(&[("map", map)], &RunOptions::default())?;
    Ok(out.outputs.remove("rotated").expect("the graph's output"))
}
