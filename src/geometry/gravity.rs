//! Gravity alignment: the networks expect a level panorama (Z up along gravity). A
//! camera tilted by `roll` and `pitch` (e.g. from an IMU) is levelled before inference
//! by resampling its panorama, and the results are turned back into the camera's frame
//! after: both steps are part of the network's graph (`models::graph`).

use glam::Mat3;

/// The camera's tilt against gravity, degrees: pitch about X (the image's right
/// quarter), roll about Y (the image's back, so the centre's forward axis), applied
/// roll first, as for the LiDAR heads in [`crate::sparse`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tilt {
    /// Rotation about Y, degrees.
    pub roll_deg: f32,
    /// Rotation about X, degrees.
    pub pitch_deg: f32,
}

impl Tilt {
    /// Whether both angles are exactly 0: the graph then levels nothing.
    pub fn is_level(&self) -> bool {
        self.roll_deg == 0.0 && self.pitch_deg == 0.0
    }

    /// Camera frame to the gravity-aligned frame.
    pub fn rotation(&self) -> Mat3 {
        Mat3::from_rotation_x(self.pitch_deg.to_radians())
            * Mat3::from_rotation_y(self.roll_deg.to_radians())
    }

    /// The rotation that levels the camera's equirectangular maps, row-major, as
    /// `Graph::rotate_equirect` takes it: each aligned ray samples the camera's map
    /// where it points in the camera's frame.
    pub fn levelling(&self) -> [[f32; 3]; 3] {
        // The rows of R^T are the columns of R.
        self.rotation().to_cols_array_2d()
    }

    /// The inverse of [`Tilt::levelling`] (R, row-major): an aligned map (a predicted
    /// depth) back in the camera's frame.
    pub fn unlevelling(&self) -> [[f32; 3]; 3] {
        self.rotation().transpose().to_cols_array_2d()
    }
}
