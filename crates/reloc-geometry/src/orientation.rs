//! Yaw, pitch and roll of a camera about a world up vector, and their inverse.
//!
//! Definitions (for a unit world up `u` and the ground basis `(e1, e2)` of [`ground_basis`]):
//! * **yaw** = `atan2(f·e2, f·e1)`, the heading of the optical axis `f` projected on the ground
//!   plane, counter-clockwise about `u`, in `(-180°, 180°]`;
//! * **pitch** = `asin(f·u)`, positive when looking up;
//! * **roll** = `atan2(-r·u, c·u)` with `r` the camera right (`+x`) and `c` the camera up (`-y`)
//!   in world coordinates: positive when the camera is rotated by a positive angle about its own
//!   optical axis (`+z`).
//!
//! [`world_from_cam_from_yaw_pitch_roll`] is the exact inverse for `|pitch| < 90°`:
//! `R = R0(yaw) · Rx(pitch) · Rz(roll)` where `R0(yaw)` has optical axis
//! `cos(yaw) e1 + sin(yaw) e2`, camera up `u`, and `Rx`, `Rz` rotate about the camera's own axes.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Yaw, pitch and roll in degrees (definitions in the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct YawPitchRoll {
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

/// A deterministic orthonormal basis `(e1, e2)` of the plane orthogonal to `up`, with
/// `e1 × e2 = up`. `e1` is the projection of the world axis least aligned with `up` (ties: x before
/// y before z), so for `up = +z` the basis is `(+x, +y)` and yaw is the usual heading from `+x`.
pub fn ground_basis(up: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let u = up.normalize();
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut best = axes[0];
    let mut best_dot = f64::INFINITY;
    for a in axes {
        let d = a.dot(&u).abs();
        if d < best_dot - 1e-12 {
            best_dot = d;
            best = a;
        }
    }
    let e1 = (best - u * best.dot(&u)).normalize();
    let e2 = u.cross(&e1);
    (e1, e2)
}

/// Yaw, pitch, roll of a `world_from_cam` rotation about the world `up` vector.
pub fn yaw_pitch_roll(world_from_cam: &UnitQuaternion<f64>, up: &Vector3<f64>) -> YawPitchRoll {
    let u = up.normalize();
    let (e1, e2) = ground_basis(&u);
    let f = world_from_cam * Vector3::z();
    let r = world_from_cam * Vector3::x();
    let c = world_from_cam * -Vector3::y();
    YawPitchRoll {
        yaw_deg: f.dot(&e2).atan2(f.dot(&e1)).to_degrees(),
        pitch_deg: f.dot(&u).clamp(-1.0, 1.0).asin().to_degrees(),
        roll_deg: (-r.dot(&u)).atan2(c.dot(&u)).to_degrees(),
    }
}

/// The `world_from_cam` rotation with the given yaw, pitch and roll about `up`; the inverse of
/// [`yaw_pitch_roll`] for `|pitch| < 90°`.
pub fn world_from_cam_from_yaw_pitch_roll(
    up: &Vector3<f64>,
    ypr: &YawPitchRoll,
) -> UnitQuaternion<f64> {
    let u = up.normalize();
    let (e1, e2) = ground_basis(&u);
    let (sy, cy) = ypr.yaw_deg.to_radians().sin_cos();
    let f0 = e1 * cy + e2 * sy;
    let y_cam = -u;
    let x_cam = y_cam.cross(&f0);
    let r0 = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_cam, y_cam, f0]));
    let r0 = UnitQuaternion::from_rotation_matrix(&r0);
    r0 * local_pitch_roll(ypr.pitch_deg, ypr.roll_deg)
}

fn local_pitch_roll(pitch_deg: f64, roll_deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians())
}

/// Perturb a `world_from_cam` rotation by yaw/pitch/roll increments (supplementary,
/// Out-of-Distribution sampler): yaw about the world `up` through the camera, then pitch about the
/// camera's own right axis (`+x`, positive looks up) and roll about its own optical axis (`+z`):
/// `R' = Rot(u, Δyaw) · R · Rx(Δpitch) · Rz(Δroll)`.
///
/// For a camera with zero roll, the result has exactly `yaw + Δyaw`, `pitch + Δpitch` and roll
/// `Δroll` (see the tests).
pub fn perturb_yaw_pitch_roll(
    world_from_cam: &UnitQuaternion<f64>,
    up: &Vector3<f64>,
    delta: &YawPitchRoll,
) -> UnitQuaternion<f64> {
    let u = Unit::new_normalize(*up);
    UnitQuaternion::from_axis_angle(&u, delta.yaw_deg.to_radians())
        * world_from_cam
        * local_pitch_roll(delta.pitch_deg, delta.roll_deg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn angle_diff_deg(a: f64, b: f64) -> f64 {
        ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs()
    }

    #[test]
    fn z_up_camera_looking_along_x() {
        // Camera looking along world +x with world +z up: x_cam = -y_world, y_cam = -z_world.
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            -Vector3::y(),
            -Vector3::z(),
            Vector3::x(),
        ]));
        let q = UnitQuaternion::from_rotation_matrix(&r);
        let ypr = yaw_pitch_roll(&q, &Vector3::z());
        assert!(
            ypr.yaw_deg.abs() < 1e-9 && ypr.pitch_deg.abs() < 1e-9 && ypr.roll_deg.abs() < 1e-9
        );
        // Looking along +y is yaw +90.
        let q90 =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2) * q;
        assert!((yaw_pitch_roll(&q90, &Vector3::z()).yaw_deg - 90.0).abs() < 1e-9);
    }

    #[test]
    fn ground_basis_is_right_handed() {
        for up in [Vector3::z(), -Vector3::y(), Vector3::new(0.0, 0.92, 0.39)] {
            let (e1, e2) = ground_basis(&up);
            assert!((e1.cross(&e2) - up.normalize()).norm() < 1e-12);
        }
        let (e1, e2) = ground_basis(&Vector3::z());
        assert!((e1 - Vector3::x()).norm() < 1e-12 && (e2 - Vector3::y()).norm() < 1e-12);
    }

    proptest! {
        #[test]
        fn ypr_roundtrip(yaw in -179.0f64..179.0, pitch in -80.0f64..80.0, roll in -170.0f64..170.0,
                         ux in -1.0f64..1.0, uy in -1.0f64..1.0, uz in -1.0f64..1.0) {
            let up = Vector3::new(ux, uy, uz);
            prop_assume!(up.norm() > 0.1);
            let ypr = YawPitchRoll { yaw_deg: yaw, pitch_deg: pitch, roll_deg: roll };
            let q = world_from_cam_from_yaw_pitch_roll(&up, &ypr);
            let back = yaw_pitch_roll(&q, &up);
            prop_assert!(angle_diff_deg(back.yaw_deg, yaw) < 1e-6);
            prop_assert!((back.pitch_deg - pitch).abs() < 1e-6);
            prop_assert!(angle_diff_deg(back.roll_deg, roll) < 1e-6);
        }

        #[test]
        fn perturbation_adds_angles(yaw in -179.0f64..179.0, pitch in -40.0f64..40.0,
                                    dy in -60.0f64..60.0, dp in -30.0f64..30.0, dr in -30.0f64..30.0) {
            let up = Vector3::new(0.1, -0.9, 0.2);
            let q = world_from_cam_from_yaw_pitch_roll(&up, &YawPitchRoll { yaw_deg: yaw, pitch_deg: pitch, roll_deg: 0.0 });
            let d = YawPitchRoll { yaw_deg: dy, pitch_deg: dp, roll_deg: dr };
            let out = yaw_pitch_roll(&perturb_yaw_pitch_roll(&q, &up, &d), &up);
            prop_assert!(angle_diff_deg(out.yaw_deg, yaw + dy) < 1e-6);
            prop_assert!((out.pitch_deg - (pitch + dp)).abs() < 1e-6);
            prop_assert!(angle_diff_deg(out.roll_deg, dr) < 1e-6);
        }
    }
}
