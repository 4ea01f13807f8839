//! The pose from 2D–3D matches: PnP inside RANSAC (kornia-3d's AP3P kernel with an EPnP refit
//! on the consensus set), then Levenberg–Marquardt on the inliers (kornia-3d's
//! `refine_pose_lm`). The solvers work in `f32`: the world points are first moved to their
//! centroid so that large map coordinates (Cambridge scenes span hundreds of metres) keep their
//! precision, and every reported number (inliers, reprojection error) is recomputed here in
//! `f64`.

use std::time::Instant;

use kornia_3d::pnp::{refine_pose_lm, solve_pnp_ransac, LMRefineParams, PnPMethod, RansacParams};
use kornia_algebra::{Mat3AF32, Vec2F32, Vec3AF32};
use reloc_geometry::{PinholeCamera, Pose, Rotation3, UnitQuaternion, Vector2, Vector3};

/// A 2D–3D correspondence: a query pixel and the world point matched to it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    pub pixel: Vector2<f64>,
    pub world: Vector3<f64>,
}

/// Settings of the robust solve.
#[derive(Clone, Copy, Debug)]
pub struct SolveSettings {
    /// A correspondence is an inlier when it reprojects within this many pixels.
    pub reproj_threshold_px: f64,
    /// RANSAC iterations at most (fewer when the confidence is reached).
    pub ransac_iterations: usize,
    /// RANSAC's stopping confidence.
    pub confidence: f64,
    /// Levenberg–Marquardt iterations at most.
    pub lm_iterations: usize,
    pub seed: u64,
}

/// A solved pose, its support and the time of each step.
#[derive(Clone, Debug)]
pub struct Solution {
    pub pose: Pose,
    /// Indices into the correspondences.
    pub inliers: Vec<usize>,
    /// Root-mean-square reprojection error of the inliers, pixels.
    pub rmse_px: f64,
    pub pnp_secs: f64,
    pub refinement_secs: f64,
}

/// Why no pose came out.
#[derive(Clone, Debug, PartialEq)]
pub enum SolveFailure {
    TooFewCorrespondences { found: usize, needed: usize },
    Solver(String),
    NonFinite,
}

impl std::fmt::Display for SolveFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewCorrespondences { found, needed } => {
                write!(f, "{found} 2D-3D matches, at least {needed} needed")
            }
            Self::Solver(m) => write!(f, "PnP failed: {m}"),
            Self::NonFinite => write!(f, "PnP gave a non-finite pose"),
        }
    }
}

/// Fewest correspondences the solve is tried on.
pub const MIN_CORRESPONDENCES: usize = 6;

/// Squared reprojection error (px²) of `c` under `pose`; infinite behind the camera.
pub fn reprojection_sq_px(camera: &PinholeCamera, pose: &Pose, c: &Correspondence) -> f64 {
    match camera.project(&pose.cam_from_world_point(&c.world)) {
        Some(p) => (p - c.pixel).norm_squared(),
        None => f64::INFINITY,
    }
}

/// Inlier indices and their RMSE (px) under `pose`.
pub fn score(
    camera: &PinholeCamera,
    pose: &Pose,
    corr: &[Correspondence],
    threshold_px: f64,
) -> (Vec<usize>, f64) {
    let t2 = threshold_px * threshold_px;
    let mut inliers = Vec::new();
    let mut sum = 0.0;
    for (i, c) in corr.iter().enumerate() {
        let e = reprojection_sq_px(camera, pose, c);
        if e <= t2 {
            inliers.push(i);
            sum += e;
        }
    }
    let rmse = if inliers.is_empty() {
        f64::INFINITY
    } else {
        (sum / inliers.len() as f64).sqrt()
    };
    (inliers, rmse)
}

/// The camera pose that sees `corr` (query pixels of `camera`), robust to outliers.
pub fn solve(
    camera: &PinholeCamera,
    corr: &[Correspondence],
    settings: &SolveSettings,
) -> Result<Solution, SolveFailure> {
    if corr.len() < MIN_CORRESPONDENCES {
        return Err(SolveFailure::TooFewCorrespondences {
            found: corr.len(),
            needed: MIN_CORRESPONDENCES,
        });
    }
    let t0 = Instant::now();
    // World points relative to their centroid, in f32 for the solvers.
    let origin = corr.iter().map(|c| c.world).sum::<Vector3<f64>>() / corr.len() as f64;
    let world: Vec<Vec3AF32> = corr
        .iter()
        .map(|c| {
            let p = c.world - origin;
            Vec3AF32::new(p.x as f32, p.y as f32, p.z as f32)
        })
        .collect();
    let image: Vec<Vec2F32> = corr
        .iter()
        .map(|c| Vec2F32::new(c.pixel.x as f32, c.pixel.y as f32))
        .collect();
    // Column-major, as glam stores it.
    let k = Mat3AF32::from_cols_array(&[
        camera.fx as f32,
        0.0,
        0.0,
        0.0,
        camera.fy as f32,
        0.0,
        camera.cx as f32,
        camera.cy as f32,
        1.0,
    ]);
    let params = RansacParams {
        max_iterations: settings.ransac_iterations,
        reproj_threshold_px: settings.reproj_threshold_px as f32,
        confidence: settings.confidence as f32,
        random_seed: Some(settings.seed),
        refine: true,
        sprt: None,
    };
    let ransac = solve_pnp_ransac(&world, &image, &k, None, PnPMethod::AP3PDefault, &params)
        .map_err(|e| SolveFailure::Solver(e.to_string()))?;
    let to_pose = |r: &Mat3AF32, t: &Vec3AF32| -> Option<Pose> {
        // x_cam = R (x_world - origin) + t = R x_world + (t - R origin)
        let c = r.to_cols_array();
        let m = reloc_geometry::Matrix3::new(
            c[0] as f64,
            c[3] as f64,
            c[6] as f64,
            c[1] as f64,
            c[4] as f64,
            c[7] as f64,
            c[2] as f64,
            c[5] as f64,
            c[8] as f64,
        );
        // The solvers return rotations; anything else (a degenerate sample's output) is no
        // pose. (nalgebra's unbounded `from_matrix` iteration can spin for minutes on such a
        // matrix: bounded here.)
        let det = m.determinant();
        if m.iter().any(|v| !v.is_finite()) || !det.is_finite() || (det - 1.0).abs() > 1e-2 {
            return None;
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_eps(
            &m,
            1e-12,
            64,
            Rotation3::identity(),
        ));
        let t =
            Vector3::new(t.x as f64, t.y as f64, t.z as f64) - rot.to_rotation_matrix() * origin;
        t.iter()
            .all(|v| v.is_finite())
            .then(|| Pose::from_cam_from_world(rot, t))
    };
    let ransac_pose =
        to_pose(&ransac.pose.rotation, &ransac.pose.translation).ok_or(SolveFailure::NonFinite)?;
    let pnp_secs = t0.elapsed().as_secs_f64();

    // Levenberg–Marquardt on the RANSAC inliers; kept only if it does not lose support.
    let t1 = Instant::now();
    let (ransac_inliers, ransac_rmse) =
        score(camera, &ransac_pose, corr, settings.reproj_threshold_px);
    let mut best = (ransac_pose, ransac_inliers, ransac_rmse);
    if best.1.len() >= MIN_CORRESPONDENCES {
        let w: Vec<Vec3AF32> = best.1.iter().map(|&i| world[i]).collect();
        let im: Vec<Vec2F32> = best.1.iter().map(|&i| image[i]).collect();
        let lm = LMRefineParams {
            max_iterations: settings.lm_iterations,
            ..LMRefineParams::default()
        };
        // The RANSAC pose in the centred frame: R, t + R origin... i.e. the solver's own output.
        if let Ok(refined) = refine_pose_lm(
            &w,
            &im,
            &k,
            &ransac.pose.rotation,
            &ransac.pose.translation,
            None,
            &lm,
        ) {
            if let Some(p) = to_pose(&refined.rotation, &refined.translation) {
                let (inl, rmse) = score(camera, &p, corr, settings.reproj_threshold_px);
                if inl.len() > best.1.len() || (inl.len() == best.1.len() && rmse <= best.2) {
                    best = (p, inl, rmse);
                }
            }
        }
    }
    let refinement_secs = t1.elapsed().as_secs_f64();
    Ok(Solution {
        pose: best.0,
        inliers: best.1,
        rmse_px: best.2,
        pnp_secs,
        refinement_secs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use reloc_geometry::{rotation_error_deg, translation_error_m};

    fn camera() -> PinholeCamera {
        PinholeCamera::new(640, 480, 525.0, 525.0, 319.5, 239.5).unwrap()
    }

    fn settings() -> SolveSettings {
        SolveSettings {
            reproj_threshold_px: 3.0,
            ransac_iterations: 1000,
            confidence: 0.999,
            lm_iterations: 50,
            seed: 7,
        }
    }

    /// `n` world points seen by `truth` at 1–6 m, in a scene far from the origin (`offset`), with
    /// `outlier_share` of them matched to random pixels.
    fn scene(
        truth: &Pose,
        n: usize,
        outlier_share: f64,
        noise_px: f64,
        seed: u64,
    ) -> Vec<Correspondence> {
        let cam = camera();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let u = rng.gen_range(0.0..640.0);
                let v = rng.gen_range(0.0..480.0);
                let d = rng.gen_range(1.0..6.0);
                let world = truth.world_from_cam_point(&cam.unproject(u, v, d));
                let pixel = if (i as f64) < outlier_share * n as f64 {
                    Vector2::new(rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0))
                } else {
                    Vector2::new(
                        u + rng.gen_range(-noise_px..=noise_px),
                        v + rng.gen_range(-noise_px..=noise_px),
                    )
                };
                Correspondence { pixel, world }
            })
            .collect()
    }

    fn truth() -> Pose {
        Pose::new(
            UnitQuaternion::from_euler_angles(0.2, -0.4, 1.1),
            Vector3::new(312.4, -48.2, 17.9),
        )
    }

    /// Exact matches: the pose to 1e-3 m (f32 solvers on centred points; the stated tolerance).
    #[test]
    fn exact_matches_recover_the_pose() {
        let corr = scene(&truth(), 200, 0.0, 0.0, 1);
        let s = solve(&camera(), &corr, &settings()).unwrap();
        let t = translation_error_m(&s.pose, &truth());
        let r = rotation_error_deg(&s.pose, &truth());
        assert!(t < 1e-3 && r < 0.05, "{t} m {r} deg");
        assert_eq!(s.inliers.len(), 200);
        assert!(s.rmse_px < 0.05, "{}", s.rmse_px);
    }

    /// 30% outliers and ±0.5 px noise do not move it: within 1e-2 m and 0.1°, and the inliers
    /// are the true matches.
    #[test]
    fn outliers_do_not_move_the_pose() {
        let corr = scene(&truth(), 300, 0.3, 0.5, 2);
        let s = solve(&camera(), &corr, &settings()).unwrap();
        let t = translation_error_m(&s.pose, &truth());
        let r = rotation_error_deg(&s.pose, &truth());
        assert!(t < 1e-2 && r < 0.1, "{t} m {r} deg");
        let wrong = s.inliers.iter().filter(|&&i| i < 90).count();
        assert!(wrong <= 2, "{wrong} outliers among the inliers");
        assert!(s.inliers.len() >= 205, "{}", s.inliers.len());
        // Exact matches with the same outliers: 1e-3 m.
        let corr = scene(&truth(), 300, 0.3, 0.0, 2);
        let s = solve(&camera(), &corr, &settings()).unwrap();
        assert!(translation_error_m(&s.pose, &truth()) < 1e-3);
    }

    #[test]
    fn too_few_matches_is_a_failure_not_a_panic() {
        let corr = scene(&truth(), 4, 0.0, 0.0, 3);
        assert_eq!(
            solve(&camera(), &corr, &settings()).unwrap_err(),
            SolveFailure::TooFewCorrespondences {
                found: 4,
                needed: 6
            }
        );
        // All outliers: a pose may come out, but with next to no support.
        let corr = scene(&truth(), 50, 1.0, 0.0, 4);
        if let Ok(s) = solve(&camera(), &corr, &settings()) {
            assert!(s.inliers.len() < 15, "{}", s.inliers.len());
        }
    }

    /// Degenerate matches (every world point the same, or all on one line) end quickly with a
    /// failure or a pose of no support, never a hang or a panic.
    #[test]
    fn degenerate_matches_end_quickly() {
        let cam = camera();
        let same: Vec<Correspondence> = (0..40)
            .map(|i| Correspondence {
                pixel: Vector2::new(10.0 * i as f64, 7.0 * i as f64),
                world: Vector3::new(1.0, 2.0, 3.0),
            })
            .collect();
        let line: Vec<Correspondence> = (0..40)
            .map(|i| Correspondence {
                pixel: Vector2::new(300.0 + i as f64, 200.0 + 0.5 * i as f64),
                world: Vector3::new(0.1 * i as f64, 0.0, 5.0),
            })
            .collect();
        for corr in [same, line] {
            if let Ok(s) = solve(&cam, &corr, &settings()) {
                assert!(s.pose.centre_world.iter().all(|v| v.is_finite()));
            }
        }
    }

    #[test]
    fn score_by_hand() {
        let cam = camera();
        let pose = Pose::identity();
        let c = |u: f64, v: f64, pu: f64| Correspondence {
            pixel: Vector2::new(pu, v),
            world: cam.unproject(u, v, 2.0),
        };
        // Errors 0, 2 and 5 px; threshold 3 px -> inliers 0 and 1, RMSE sqrt((0 + 4) / 2).
        let corr = [
            c(100.0, 100.0, 100.0),
            c(200.0, 50.0, 202.0),
            c(10.0, 10.0, 15.0),
        ];
        let (inl, rmse) = score(&cam, &pose, &corr, 3.0);
        assert_eq!(inl, vec![0, 1]);
        assert!((rmse - 2f64.sqrt()).abs() < 1e-9);
    }
}
