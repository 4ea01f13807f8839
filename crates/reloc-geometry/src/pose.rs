use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::GeometryError;

/// A quaternion made unit, with the norm the caller gave, so that non-unit input is reported.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalisedQuaternion {
    pub quaternion: UnitQuaternion<f64>,
    /// Euclidean norm of the input `(w, x, y, z)`.
    pub input_norm: f64,
}

impl NormalisedQuaternion {
    /// Whether the input deviated from unit norm by more than `tolerance` (e.g. `1e-3`).
    pub fn was_non_unit(&self, tolerance: f64) -> bool {
        (self.input_norm - 1.0).abs() > tolerance
    }
}

/// Build a unit quaternion from w-first components, normalising non-unit input and reporting its
/// norm. Fails on non-finite components or a norm below `1e-9`.
pub fn unit_quaternion_wxyz(
    w: f64,
    x: f64,
    y: f64,
    z: f64,
) -> Result<NormalisedQuaternion, GeometryError> {
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !norm.is_finite() || norm < 1e-9 {
        return Err(GeometryError::DegenerateQuaternion { w, x, y, z, norm });
    }
    let quaternion = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
    Ok(NormalisedQuaternion {
        quaternion,
        input_norm: norm,
    })
}

/// w-first components of a unit quaternion in the canonical hemisphere `w >= 0` (for `w == 0`
/// the first non-zero of `x, y, z` is made positive), so that equal rotations give equal numbers.
pub fn quaternion_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.quaternion().coords; // nalgebra stores [x, y, z, w]
    let wxyz = [c[3], c[0], c[1], c[2]];
    let first_nonzero = wxyz
        .iter()
        .copied()
        .find(|v| v.abs() > 1e-15)
        .unwrap_or(1.0);
    if first_nonzero < 0.0 {
        wxyz.map(|v| -v)
    } else {
        wxyz
    }
}

/// A camera pose: rotation `world_from_cam` and camera centre in world coordinates (metres).
///
/// See the crate documentation for the camera-frame convention (x right, y down, z forward).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation mapping camera-frame directions to world-frame directions.
    pub world_from_cam: UnitQuaternion<f64>,
    /// Camera centre (optical centre) in world coordinates, metres.
    pub centre_world: Vector3<f64>,
}

impl Pose {
    /// The identity pose: camera at the world origin, axes aligned.
    pub fn identity() -> Self {
        Self {
            world_from_cam: UnitQuaternion::identity(),
            centre_world: Vector3::zeros(),
        }
    }

    pub fn new(world_from_cam: UnitQuaternion<f64>, centre_world: Vector3<f64>) -> Self {
        Self {
            world_from_cam,
            centre_world,
        }
    }

    /// From the `cam_from_world` form `x_cam = R x_world + t` (COLMAP `images.txt`, hloc results).
    pub fn from_cam_from_world(
        cam_from_world: UnitQuaternion<f64>,
        t_cam_from_world: Vector3<f64>,
    ) -> Self {
        let world_from_cam = cam_from_world.inverse();
        Self {
            world_from_cam,
            centre_world: -(world_from_cam * t_cam_from_world),
        }
    }

    /// `(R, t)` with `x_cam = R x_world + t`.
    pub fn cam_from_world(&self) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let r = self.world_from_cam.inverse();
        (r, -(r * self.centre_world))
    }

    /// 4x4 homogeneous `world_from_cam` matrix `[R_wc | c; 0 0 0 1]`.
    pub fn world_from_cam_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(self.world_from_cam.to_rotation_matrix().matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.centre_world);
        m
    }

    /// 4x4 homogeneous `cam_from_world` matrix.
    pub fn cam_from_world_matrix(&self) -> Matrix4<f64> {
        let (r, t) = self.cam_from_world();
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(r.to_rotation_matrix().matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        m
    }

    /// From a 4x4 `world_from_cam` matrix (7-Scenes `pose.txt`, reloc's own layout).
    ///
    /// Real files store rotations with a few 1e-4 of non-orthogonality; the rotation block is
    /// projected onto SO(3) (nearest rotation in the Frobenius norm) and the deviation
    /// `‖RᵀR − I‖_F` is returned so the caller can report it. Matrices with a deviation above
    /// `0.05`, a non-positive determinant, a last row other than `0 0 0 1`, or non-finite entries are
    /// rejected.
    pub fn from_world_from_cam_matrix(m: &Matrix4<f64>) -> Result<(Self, f64), GeometryError> {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinite {
                what: "4x4 pose matrix",
            });
        }
        let last = m.row(3);
        if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
            return Err(GeometryError::NotRigid {
                reason: format!(
                    "last row is ({}, {}, {}, {}), expected (0, 0, 0, 1)",
                    last[0], last[1], last[2], last[3]
                ),
            });
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let deviation = (r.transpose() * r - Matrix3::identity()).norm();
        let det = r.determinant();
        if det <= 0.0 || deviation > 0.05 {
            return Err(GeometryError::NotRigid {
                reason: format!(
                    "rotation block has determinant {det:.6} and orthogonality error {deviation:.6}"
                ),
            });
        }
        let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
        let pose = Self {
            world_from_cam: UnitQuaternion::from_rotation_matrix(&rot),
            centre_world: m.fixed_view::<3, 1>(0, 3).into_owned(),
        };
        Ok((pose, deviation))
    }

    /// Transform a world point into this camera's frame.
    pub fn cam_from_world_point(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_cam.inverse() * (p_world - self.centre_world)
    }

    /// Transform a camera-frame point into the world frame.
    pub fn world_from_cam_point(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_cam * p_cam + self.centre_world
    }

    /// The optical axis (camera `+z`) in world coordinates.
    pub fn forward_world(&self) -> Vector3<f64> {
        self.world_from_cam * Vector3::z()
    }

    /// The camera's up direction (camera `-y`) in world coordinates.
    pub fn up_world(&self) -> Vector3<f64> {
        self.world_from_cam * -Vector3::y()
    }
}

/// A relative pose as regressed by the network (paper Sec. 3.3).
///
/// `rotation` is `R_rel = R_qᵀ R_NN` with `R = world_from_cam`, i.e. the rotation
/// `query_cam_from_nn_cam`; `translation_world` is `t_q − t_NN`, the difference of camera centres
/// **expressed in the world frame** (the paper's choice, not a camera-frame translation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RelativePose {
    pub rotation: UnitQuaternion<f64>,
    pub translation_world: Vector3<f64>,
}

/// Ground-truth relative pose of a training pair, paper Sec. 3.3 (text of Eq. 3):
/// `R*_rel = R*ᵀ R_NN`, `t*_rel = t* − t_NN`, with `R` the `world_from_cam` rotations and `t` the
/// camera centres in world coordinates.
pub fn relative_pose(query: &Pose, nn: &Pose) -> RelativePose {
    RelativePose {
        rotation: query.world_from_cam.inverse() * nn.world_from_cam,
        translation_world: query.centre_world - nn.centre_world,
    }
}

/// Absolute pose from the nearest neighbour and a relative pose, paper Sec. 3.3:
/// `R = R_NN R_relᵀ`, `t = t_NN + t_rel`. Exact inverse of [`relative_pose`].
pub fn compose_relative(nn: &Pose, rel: &RelativePose) -> Pose {
    Pose {
        world_from_cam: nn.world_from_cam * rel.rotation.inverse(),
        centre_world: nn.centre_world + rel.translation_world,
    }
}

/// Beyond the paper: a world-frame relative translation `t* − t_NN` expressed in the NN
/// camera's frame, `R_NNᵀ (t* − t_NN)` (`R_NN` = `world_from_cam` of the NN).
pub fn translation_to_nn_frame(nn: &Pose, translation_world: &Vector3<f64>) -> Vector3<f64> {
    nn.world_from_cam.inverse() * translation_world
}

/// Inverse of [`translation_to_nn_frame`]: `R_NN t_nn`, the world-frame relative translation.
pub fn translation_from_nn_frame(nn: &Pose, translation_nn: &Vector3<f64>) -> Vector3<f64> {
    nn.world_from_cam * translation_nn
}

/// Translation error in metres: the Euclidean distance between the two camera centres.
pub fn translation_error_m(estimate: &Pose, truth: &Pose) -> f64 {
    (estimate.centre_world - truth.centre_world).norm()
}

/// Rotation error in degrees: the angle of `R_estᵀ R_gt`, computed as
/// `arccos(clip((trace − 1) / 2, −1, 1))`. Lies in `[0, 180]`.
pub fn rotation_error_deg(estimate: &Pose, truth: &Pose) -> f64 {
    let r_est = estimate.world_from_cam.to_rotation_matrix();
    let r_gt = truth.world_from_cam.to_rotation_matrix();
    let d = r_est.transpose() * r_gt;
    let c = ((d.matrix().trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn arb_pose() -> impl Strategy<Value = Pose> {
        (
            -1.0f64..1.0,
            -1.0f64..1.0,
            -1.0f64..1.0,
            -1.0f64..1.0,
            -100.0f64..100.0,
            -100.0f64..100.0,
            -100.0f64..100.0,
        )
            .prop_filter("non-degenerate quaternion", |(w, x, y, z, ..)| {
                w * w + x * x + y * y + z * z > 1e-3
            })
            .prop_map(|(w, x, y, z, cx, cy, cz)| {
                let q = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
                Pose::new(q, Vector3::new(cx, cy, cz))
            })
    }

    #[test]
    fn non_unit_quaternion_is_normalised_and_reported() {
        let n = unit_quaternion_wxyz(2.0, 0.0, 0.0, 0.0).unwrap();
        assert!((n.input_norm - 2.0).abs() < 1e-12);
        assert!(n.was_non_unit(1e-3));
        assert_eq!(quaternion_to_wxyz(&n.quaternion), [1.0, 0.0, 0.0, 0.0]);
        assert!(unit_quaternion_wxyz(0.0, 0.0, 0.0, 0.0).is_err());
        assert!(unit_quaternion_wxyz(f64::NAN, 0.0, 0.0, 1.0).is_err());
    }

    #[test]
    fn hemisphere_is_fixed() {
        let q = UnitQuaternion::new_normalize(Quaternion::new(-0.5, 0.5, -0.5, 0.5));
        let wxyz = quaternion_to_wxyz(&q);
        assert!((wxyz[0] - 0.5).abs() < 1e-12 && (wxyz[2] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn cam_from_world_by_hand() {
        // Camera at (1, 2, 3) rotated 90 deg about world z: camera x -> world y.
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let pose = Pose::new(q, Vector3::new(1.0, 2.0, 3.0));
        // World point one metre along world +y from the centre is one metre along camera +x.
        let p = pose.cam_from_world_point(&Vector3::new(1.0, 3.0, 3.0));
        assert!((p - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let (r, t) = pose.cam_from_world();
        // t = -R c with R = Rz(-90): R (1,2,3) = (2,-1,3)  =>  t = (-2, 1, -3)
        assert!((t - Vector3::new(-2.0, 1.0, -3.0)).norm() < 1e-12);
        let back = Pose::from_cam_from_world(r, t);
        assert!((back.centre_world - pose.centre_world).norm() < 1e-12);
    }

    #[test]
    fn matrix_roundtrip_and_rejections() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let pose = Pose::new(q, Vector3::new(-1.0, 0.5, 2.0));
        let (back, dev) = Pose::from_world_from_cam_matrix(&pose.world_from_cam_matrix()).unwrap();
        assert!(dev < 1e-12);
        assert!(rotation_error_deg(&back, &pose) < 1e-6);
        let mut bad = pose.world_from_cam_matrix();
        bad[(0, 0)] *= -1.0;
        bad[(1, 0)] *= -1.0;
        bad[(2, 0)] *= -1.0; // reflection
        assert!(Pose::from_world_from_cam_matrix(&bad).is_err());
        let mut nan = pose.world_from_cam_matrix();
        nan[(1, 3)] = f64::NAN;
        assert!(Pose::from_world_from_cam_matrix(&nan).is_err());
        let m = pose.world_from_cam_matrix() * pose.cam_from_world_matrix();
        assert!((m - Matrix4::identity()).norm() < 1e-12);
    }

    #[test]
    fn errors_by_hand() {
        let a = Pose::identity();
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
        let b = Pose::new(q, Vector3::new(3.0, 4.0, 0.0));
        assert!((translation_error_m(&a, &b) - 5.0).abs() < 1e-12);
        assert!((rotation_error_deg(&a, &b) - 30.0).abs() < 1e-9);
        let flip = Pose::new(
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            Vector3::zeros(),
        );
        assert!((rotation_error_deg(&a, &flip) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn relative_pose_by_hand() {
        // NN at origin, identity; query 2 m along world x, yawed 90 deg about world z.
        let nn = Pose::identity();
        let qrot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let query = Pose::new(qrot, Vector3::new(2.0, 0.0, 0.0));
        let rel = relative_pose(&query, &nn);
        assert!((rel.translation_world - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        // R_rel = R_q^T R_nn = Rz(-90)
        let expect =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2);
        assert!(rel.rotation.angle_to(&expect) < 1e-12);
    }

    /// NN camera looking along world +x (its camera z = world x, camera x = world -y): a query
    /// 2 m ahead along world x is 2 m along the NN camera's z.
    #[test]
    fn translation_in_nn_frame_by_hand() {
        let r = Rotation3::from_matrix_unchecked(Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        let nn = Pose {
            world_from_cam: UnitQuaternion::from_rotation_matrix(&r),
            centre_world: Vector3::new(5.0, 1.0, 0.0),
        };
        let t_world = Vector3::new(2.0, 0.0, 0.0);
        let t_nn = translation_to_nn_frame(&nn, &t_world);
        assert!(
            (t_nn - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-12,
            "{t_nn}"
        );
        let t_nn = translation_to_nn_frame(&nn, &Vector3::new(0.0, -3.0, 0.0));
        assert!(
            (t_nn - Vector3::new(3.0, 0.0, 0.0)).norm() < 1e-12,
            "{t_nn}"
        );
    }

    proptest! {
        #[test]
        fn nn_frame_translation_roundtrip(nn in arb_pose(), x in -50.0f64..50.0, y in -50.0f64..50.0, z in -50.0f64..50.0) {
            let t = Vector3::new(x, y, z);
            let back = translation_from_nn_frame(&nn, &translation_to_nn_frame(&nn, &t));
            prop_assert!((back - t).norm() < 1e-9);
            prop_assert!((translation_to_nn_frame(&nn, &t).norm() - t.norm()).abs() < 1e-9);
        }

        #[test]
        fn compose_of_relative_is_identity(q in arb_pose(), nn in arb_pose()) {
            let back = compose_relative(&nn, &relative_pose(&q, &nn));
            prop_assert!(translation_error_m(&back, &q) < 1e-9);
            prop_assert!(rotation_error_deg(&back, &q) < 1e-5);
        }

        #[test]
        fn cam_from_world_roundtrip(p in arb_pose(), x in -50.0f64..50.0, y in -50.0f64..50.0, z in -50.0f64..50.0) {
            let (r, t) = p.cam_from_world();
            let back = Pose::from_cam_from_world(r, t);
            prop_assert!(translation_error_m(&back, &p) < 1e-9);
            let pw = Vector3::new(x, y, z);
            let pc = p.cam_from_world_point(&pw);
            prop_assert!((p.world_from_cam_point(&pc) - pw).norm() < 1e-9);
            // Matrix form agrees with the quaternion form.
            let h = p.cam_from_world_matrix() * pw.push(1.0);
            prop_assert!((h.xyz() - pc).norm() < 1e-9);
        }

        #[test]
        fn rotation_error_is_symmetric_and_bounded(a in arb_pose(), b in arb_pose()) {
            let e1 = rotation_error_deg(&a, &b);
            let e2 = rotation_error_deg(&b, &a);
            prop_assert!((e1 - e2).abs() < 1e-6);
            prop_assert!((0.0..=180.0).contains(&e1));
        }

        #[test]
        fn canonical_wxyz_identifies_q_and_minus_q(a in arb_pose()) {
            let q = a.world_from_cam;
            let neg = UnitQuaternion::new_unchecked(-q.into_inner());
            let (x, y) = (quaternion_to_wxyz(&q), quaternion_to_wxyz(&neg));
            for i in 0..4 { prop_assert!((x[i] - y[i]).abs() < 1e-12); }
            prop_assert!(x[0] >= 0.0);
        }
    }
}
