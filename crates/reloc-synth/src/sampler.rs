//! Pose samplers: In-Distribution (Sec. 3.2, Eq. 2) and Out-of-Distribution (supplementary).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use reloc_geometry::{
    ground_basis, perturb_yaw_pitch_roll, quaternion_to_wxyz, stats, yaw_pitch_roll, Pose,
    YawPitchRoll,
};
use serde::{Deserialize, Serialize};

use crate::{InDistConfig, OodConfig};

fn gauss(rng: &mut impl Rng, sigma: f64) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    z * sigma
}

/// Add `N(0, σ)` to each component of the (canonical, w ≥ 0) quaternion and renormalise.
fn perturb_quaternion(
    q: &UnitQuaternion<f64>,
    sigma: f64,
    rng: &mut impl Rng,
) -> UnitQuaternion<f64> {
    let w = quaternion_to_wxyz(q);
    let noisy = Quaternion::new(
        w[0] + gauss(rng, sigma),
        w[1] + gauss(rng, sigma),
        w[2] + gauss(rng, sigma),
        w[3] + gauss(rng, sigma),
    );
    if noisy.norm() < 1e-9 {
        return *q;
    }
    UnitQuaternion::new_normalize(noisy)
}

/// In-Distribution target pose, Eq. 2: `Ĉ = C_NN + N(0, Σ_in)`, `Σ_in = diag(α_q I₄, α_t I₃)`:
/// each quaternion component and each centre coordinate of the NN pose gets Gaussian noise (α as
/// standard deviations, see [`InDistConfig`]), and the quaternion is renormalised.
pub fn sample_in_distribution(nn: &Pose, cfg: &InDistConfig, rng: &mut impl Rng) -> Pose {
    let q = perturb_quaternion(&nn.world_from_cam, cfg.sigma(cfg.alpha_q), rng);
    let s = cfg.sigma(cfg.alpha_t_m);
    let c = nn.centre_world + Vector3::new(gauss(rng, s), gauss(rng, s), gauss(rng, s));
    Pose::new(q, c)
}

/// The query's rotation-only augmentation (supplementary): quaternion noise `α_q`, same centre.
pub fn sample_query_rotation(query: &Pose, cfg: &InDistConfig, rng: &mut impl Rng) -> Pose {
    Pose::new(
        perturb_quaternion(&query.world_from_cam, cfg.sigma(cfg.query_alpha_q), rng),
        query.centre_world,
    )
}

/// One Out-of-Distribution sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OodSample {
    pub pose: Pose,
    /// Index of the training camera the large perturbation snapped to.
    pub snapped_to: usize,
    /// The yaw/pitch/roll increments drawn.
    pub delta: YawPitchRoll,
}

/// The Out-of-Distribution sampler over a set of training camera centres.
pub struct OodSampler {
    pub config: OodConfig,
    up: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    centres: Vec<Vector3<f64>>,
    tree: ImmutableKdTree<f64, 3>,
}

impl OodSampler {
    /// `training` are the training poses (snapping targets); `up` the scene's up vector.
    pub fn new(config: OodConfig, training: &[Pose], up: &Vector3<f64>) -> Self {
        let u = up.normalize();
        let (e1, e2) = ground_basis(&u);
        let centres: Vec<Vector3<f64>> = training.iter().map(|p| p.centre_world).collect();
        let pts: Vec<[f64; 3]> = centres.iter().map(|c| [c.x, c.y, c.z]).collect();
        Self {
            config,
            up: u,
            e1,
            e2,
            tree: ImmutableKdTree::new_from_slice(&pts),
            centres,
        }
    }

    /// Index of the training centre nearest to `p`.
    pub fn nearest_training(&self, p: &Vector3<f64>) -> Option<usize> {
        if self.centres.is_empty() {
            return None;
        }
        Some(
            self.tree
                .nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z])
                .item as usize,
        )
    }

    /// Sample a synthetic pose around `query` (supplementary): rotation `R' = Rot(u, φ_y) R
    /// Rx(φ_p) Rz(φ_r)` with `φ ~ N(0, σ)`; centre: large ground/height perturbation, snap to
    /// the nearest training centre, small ground/height perturbation.
    pub fn sample(&self, query: &Pose, rng: &mut impl Rng) -> OodSample {
        let c = &self.config;
        let delta = YawPitchRoll {
            yaw_deg: gauss(rng, c.sigma_yaw_deg),
            pitch_deg: gauss(rng, c.sigma_pitch_deg),
            roll_deg: gauss(rng, c.sigma_roll_deg),
        };
        let rotation = perturb_yaw_pitch_roll(&query.world_from_cam, &self.up, &delta);
        let offset = |g: f64, h: f64, rng: &mut _| -> Vector3<f64> {
            self.e1 * gauss(rng, g) + self.e2 * gauss(rng, g) + self.up * gauss(rng, h)
        };
        let large = query.centre_world + offset(c.large_ground_m, c.large_height_m, rng);
        let (base, snapped_to) = match (c.snap_to_training, self.nearest_training(&large)) {
            (true, Some(i)) => (self.centres[i], i),
            _ => (large, usize::MAX),
        };
        let centre = base + offset(c.small_ground_m, c.small_height_m, rng);
        OodSample {
            pose: Pose::new(rotation, centre),
            snapped_to,
            delta,
        }
    }
}

/// How [`estimate_ood_config`] arrived at its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OodEstimate {
    pub config: OodConfig,
    /// Widest arc of yaw (degrees) holding no training camera (5° bins, < 0.2% of frames).
    pub widest_yaw_gap_deg: f64,
    pub pitch_std_deg: f64,
    pub roll_std_deg: f64,
    /// Standard deviation of the camera centres along the minor principal axis of the ground
    /// plane, metres.
    pub minor_axis_std_m: f64,
    pub height_std_m: f64,
}

/// `auto` (beyond the paper, which set Σ_out "by inspecting the training data"): estimate the
/// Out-of-Distribution spreads from the training poses. Rule:
/// * yaw σ = half the widest empty arc of the training yaw histogram (5° bins holding < 0.2% of
///   the frames), clamped to [5°, 45°] — Street's gaps between its four modes give ≈ 25–30°;
/// * pitch σ, roll σ = the training pitch and roll standard deviations, clamped to [1°, 20°];
/// * large ground σ = standard deviation of the centres along the minor principal axis of the
///   ground plane (how wide the walked corridor is), clamped to [0.1 m, 20 m]; small ground σ =
///   a quarter of it;
/// * large height σ = the height standard deviation clamped to [0.05 m, large ground σ]; small
///   height σ = half of it.
///
/// The remaining fields (snapping, real-NN probability, swap epoch) are the paper's.
pub fn estimate_ood_config(training: &[Pose], up: &Vector3<f64>) -> OodEstimate {
    let u = up.normalize();
    let ypr: Vec<YawPitchRoll> = training
        .iter()
        .map(|p| yaw_pitch_roll(&p.world_from_cam, &u))
        .collect();
    let yaws: Vec<f64> = ypr.iter().map(|a| a.yaw_deg).collect();
    let hist = stats::circular_histogram(&yaws, 5.0);
    let n = training.len().max(1) as f64;
    let empty: Vec<bool> = hist.iter().map(|c| (*c as f64) < 0.002 * n).collect();
    let mut widest = 0usize;
    if empty.iter().all(|e| *e) {
        widest = empty.len();
    } else {
        for start in 0..empty.len() {
            let mut len = 0;
            while len < empty.len() && empty[(start + len) % empty.len()] {
                len += 1;
            }
            widest = widest.max(len);
        }
    }
    let widest_yaw_gap_deg = widest as f64 * 5.0;
    let std = |v: &[f64]| -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let pitch_std_deg = std(&ypr.iter().map(|a| a.pitch_deg).collect::<Vec<_>>());
    let roll_std_deg = std(&ypr.iter().map(|a| a.roll_deg).collect::<Vec<_>>());
    let (e1, e2) = ground_basis(&u);
    let g: Vec<(f64, f64)> = training
        .iter()
        .map(|p| (p.centre_world.dot(&e1), p.centre_world.dot(&e2)))
        .collect();
    let (ma, mb) = g
        .iter()
        .fold((0.0, 0.0), |s, p| (s.0 + p.0 / n, s.1 + p.1 / n));
    let (mut saa, mut sab, mut sbb) = (0.0, 0.0, 0.0);
    for (a, b) in &g {
        saa += (a - ma).powi(2) / n;
        sab += (a - ma) * (b - mb) / n;
        sbb += (b - mb).powi(2) / n;
    }
    // Smaller eigenvalue of [[saa, sab], [sab, sbb]].
    let tr = saa + sbb;
    let det = saa * sbb - sab * sab;
    let minor = (tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt()).max(0.0);
    let minor_axis_std_m = minor.sqrt();
    let height_std_m = std(&training
        .iter()
        .map(|p| p.centre_world.dot(&u))
        .collect::<Vec<_>>());
    let large_ground = minor_axis_std_m.clamp(0.1, 20.0);
    let large_height = height_std_m.clamp(0.05, large_ground.max(0.05));
    let config = OodConfig {
        sigma_yaw_deg: (widest_yaw_gap_deg / 2.0).clamp(5.0, 45.0),
        sigma_pitch_deg: pitch_std_deg.clamp(1.0, 20.0),
        sigma_roll_deg: roll_std_deg.clamp(1.0, 20.0),
        large_ground_m: large_ground,
        large_height_m: large_height,
        small_ground_m: large_ground / 4.0,
        small_height_m: large_height / 2.0,
        ..OodConfig::outdoor()
    };
    OodEstimate {
        config,
        widest_yaw_gap_deg,
        pitch_std_deg,
        roll_std_deg,
        minor_axis_std_m,
        height_std_m,
    }
}

/// Draw `true` with probability `p`.
pub fn bernoulli(rng: &mut impl Rng, p: f64) -> bool {
    rng.gen::<f64>() < p
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use reloc_geometry::{rotation_error_deg, stats::wrap_deg, world_from_cam_from_yaw_pitch_roll};

    fn std(v: &[f64]) -> f64 {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    }

    fn level_pose(yaw: f64, c: Vector3<f64>) -> Pose {
        let up = Vector3::z();
        Pose::new(
            world_from_cam_from_yaw_pitch_roll(
                &up,
                &YawPitchRoll {
                    yaw_deg: yaw,
                    pitch_deg: 0.0,
                    roll_deg: 0.0,
                },
            ),
            c,
        )
    }

    #[test]
    fn ood_rotation_statistics_match_sigma() {
        // Tolerance: 5% of σ for 20000 samples (std error of a std estimate ≈ σ/√(2n) = 0.5%).
        let train: Vec<Pose> = (0..50)
            .map(|i| level_pose(0.0, Vector3::new(i as f64, 0.0, 1.7)))
            .collect();
        let s = OodSampler::new(OodConfig::outdoor(), &train, &Vector3::z());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let q = level_pose(40.0, Vector3::new(10.0, 0.0, 1.7));
        let (mut dy, mut dp, mut dr, mut dg, mut dh) = (vec![], vec![], vec![], vec![], vec![]);
        for _ in 0..20000 {
            let o = s.sample(&q, &mut rng);
            let a = yaw_pitch_roll(&o.pose.world_from_cam, &Vector3::z());
            dy.push(wrap_deg(a.yaw_deg - 40.0));
            dp.push(a.pitch_deg);
            dr.push(a.roll_deg);
            let c = train[o.snapped_to].centre_world;
            dg.push(o.pose.centre_world.x - c.x);
            dh.push(o.pose.centre_world.z - c.z);
        }
        for (v, sigma) in [(&dy, 30.0), (&dp, 2.5), (&dr, 10.0), (&dg, 0.5), (&dh, 0.1)] {
            let sd = std(v);
            assert!((sd / sigma - 1.0).abs() < 0.05, "std {sd} vs sigma {sigma}");
        }
    }

    #[test]
    fn ood_snaps_to_nearest_training_camera() {
        let train = vec![
            level_pose(0.0, Vector3::new(0.0, 0.0, 1.7)),
            level_pose(0.0, Vector3::new(100.0, 0.0, 1.7)),
        ];
        let mut cfg = OodConfig::outdoor();
        cfg.small_ground_m = 0.0;
        cfg.small_height_m = 0.0;
        let s = OodSampler::new(cfg, &train, &Vector3::z());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let o = s.sample(&level_pose(0.0, Vector3::new(90.0, 0.0, 1.7)), &mut rng);
            // 10 m σ around x = 90: the nearest of {0, 100} is 100 unless the draw is < -40 m.
            assert_eq!(o.snapped_to, 1);
            assert_eq!(o.pose.centre_world, train[1].centre_world);
        }
    }

    #[test]
    fn in_distribution_statistics() {
        let cfg = InDistConfig::outdoor();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let nn = level_pose(20.0, Vector3::new(1.0, 2.0, 3.0));
        let mut dx = vec![];
        let mut rot = vec![];
        for _ in 0..20000 {
            let p = sample_in_distribution(&nn, &cfg, &mut rng);
            dx.push(p.centre_world.x - 1.0);
            rot.push(rotation_error_deg(&p, &nn));
            assert!((p.world_from_cam.norm() - 1.0).abs() < 1e-12);
        }
        assert!((std(&dx) - 1.0).abs() < 0.05);
        // Quaternion noise σ=0.02 per component: the rotation angle is ~2·|noise ⊥ q| ≈
        // 2·0.02·√3·(mean of chi_3 / √3) ≈ 0.0638 rad ≈ 3.66° on average.
        let mean_rot = rot.iter().sum::<f64>() / rot.len() as f64;
        assert!((mean_rot - 3.66).abs() < 0.2, "mean rotation {mean_rot}");
        let q = sample_query_rotation(&nn, &cfg, &mut rng);
        assert_eq!(q.centre_world, nn.centre_world);
    }

    #[test]
    fn auto_estimate_on_four_mode_yaw() {
        let mut train = Vec::new();
        for (k, m) in [0.0, 90.0, 180.0, 270.0].iter().enumerate() {
            for i in 0..200 {
                let j = ((i * 37) % 11) as f64 - 5.0;
                train.push(level_pose(
                    m + j,
                    Vector3::new(i as f64, k as f64 * 2.0, 1.7),
                ));
            }
        }
        let e = estimate_ood_config(&train, &Vector3::z());
        // Modes ±5° wide, 90° apart: widest empty arc 90 - 10 = 80° -> σ_yaw 40°.
        assert!(
            (e.widest_yaw_gap_deg - 80.0).abs() <= 5.0,
            "{}",
            e.widest_yaw_gap_deg
        );
        assert!((e.config.sigma_yaw_deg - 40.0).abs() <= 2.5);
        // Lateral spread of the four lines at y = 0, 2, 4, 6: std √5 ≈ 2.24 m.
        assert!(
            (e.minor_axis_std_m - 5f64.sqrt()).abs() < 0.01,
            "{}",
            e.minor_axis_std_m
        );
    }
}
