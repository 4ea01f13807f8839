//! Pose geometry for reloc: one convention, stated once, used everywhere.
//!
//! # Conventions
//! * **Camera frame**: OpenCV / COLMAP / VisualSFM: `x` right, `y` down, `z` forward (optical axis).
//! * **Pose**: [`Pose`] stores the rotation `world_from_cam` (maps camera-frame vectors to world
//!   vectors) and the camera centre in world coordinates, `centre_world`, in metres. The
//!   `cam_from_world` form `(R, t)` with `x_cam = R x_world + t` is derived: `R = world_from_cam^T`,
//!   `t = -R centre_world`.
//! * **Quaternions** are written w-first `(w, x, y, z)`. Construction from numbers goes through
//!   [`unit_quaternion_wxyz`], which normalises and *reports* the input norm so callers can count
//!   non-unit input. [`quaternion_to_wxyz`] returns the canonical hemisphere `w >= 0`.
//! * **Pixels**: continuous image coordinates with the centre of pixel `(i, j)` at `(i, j)`
//!   (OpenCV). COLMAP's convention (centre at `(i + 0.5, j + 0.5)`) is converted by its reader.
//! * **Angles** in public APIs carry their unit in the name (`_deg`, `_rad`).

mod camera;
mod depth_map;
mod error;
pub mod json_f64;
mod orientation;
mod pose;
pub mod seed;
pub mod stats;
mod up;

pub use camera::PinholeCamera;
pub use depth_map::DepthMap;
pub use error::GeometryError;
pub use orientation::{
    ground_basis, perturb_yaw_pitch_roll, world_from_cam_from_yaw_pitch_roll, yaw_pitch_roll,
    YawPitchRoll,
};
pub use pose::{
    compose_relative, quaternion_to_wxyz, relative_pose, rotation_error_deg, translation_error_m,
    translation_from_nn_frame, translation_to_nn_frame, unit_quaternion_wxyz, NormalisedQuaternion,
    Pose, RelativePose,
};
pub use up::{estimate_up, UpEstimate};

pub use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};
