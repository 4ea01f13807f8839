//! Statistics of pose sets used by `reloc analyze` (paper Fig. 1 and Fig. 2): circular
//! histograms and modes of yaw, and how well a training set covers a test set.

use nalgebra::Vector3;

use crate::{yaw_pitch_roll, Pose};

/// Median of `values`: the middle value after sorting (`f64::total_cmp`, so `+inf` sorts last),
/// or for an even count the mean of the two middle values (infinite if either is). NaN for an
/// empty slice. The project's one median: evaluation (`reloc_eval::median`), the validation
/// medians of training, the up-vector fit.
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        let (a, b) = (v[n / 2 - 1], v[n / 2]);
        if a.is_infinite() || b.is_infinite() {
            f64::INFINITY
        } else {
            (a + b) / 2.0
        }
    }
}

/// Wrap an angle difference to `[-180, 180)` degrees.
pub fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

/// Histogram of angles on the circle: `ceil(360 / bin_deg)` bins, bin `k` covering
/// `[-180 + k·bin, -180 + (k+1)·bin)`.
pub fn circular_histogram(angles_deg: &[f64], bin_deg: f64) -> Vec<usize> {
    let n = (360.0 / bin_deg).ceil().max(1.0) as usize;
    let mut h = vec![0usize; n];
    for a in angles_deg.iter().filter(|a| a.is_finite()) {
        let k = ((wrap_deg(*a) + 180.0) / bin_deg).floor() as usize;
        h[k.min(n - 1)] += 1;
    }
    h
}

/// Histogram of values on a line over `[lo, hi)` with `bins` bins (values outside are clamped
/// into the end bins).
pub fn linear_histogram(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut h = vec![0usize; bins.max(1)];
    let w = (hi - lo) / h.len() as f64;
    for v in values.iter().filter(|v| v.is_finite()) {
        let k = ((v - lo) / w).floor().clamp(0.0, (h.len() - 1) as f64) as usize;
        h[k] += 1;
    }
    h
}

/// Modes of a set of angles on the circle: local maxima of a von-Mises-like Gaussian kernel
/// density (bandwidth `bandwidth_deg`, evaluated every 1°) that reach at least `min_rel_height`
/// of the highest peak, with any two modes at least `min_separation_deg` apart (the higher wins).
/// Sorted by density, highest first.
pub fn circular_modes(
    angles_deg: &[f64],
    bandwidth_deg: f64,
    min_rel_height: f64,
    min_separation_deg: f64,
) -> Vec<f64> {
    let density = circular_density(angles_deg, bandwidth_deg);
    let max = density.iter().cloned().fold(0.0, f64::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let n = density.len();
    let mut peaks: Vec<(f64, f64)> = (0..n)
        .filter(|&i| {
            let (l, r) = (density[(i + n - 1) % n], density[(i + 1) % n]);
            density[i] >= l && density[i] > r && density[i] >= min_rel_height * max
        })
        .map(|i| (density[i], wrap_deg(i as f64 - 180.0)))
        .collect();
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut modes: Vec<f64> = Vec::new();
    for (_, a) in peaks {
        if modes
            .iter()
            .all(|m| wrap_deg(a - m).abs() >= min_separation_deg)
        {
            modes.push(a);
        }
    }
    modes
}

/// Kernel density of angles at 360 points `-180, -179, …, 179` degrees (unnormalised).
pub fn circular_density(angles_deg: &[f64], bandwidth_deg: f64) -> Vec<f64> {
    let mut hist = [0.0f64; 360];
    for a in angles_deg.iter().filter(|a| a.is_finite()) {
        let k = (wrap_deg(*a) + 180.0).round() as usize % 360;
        hist[k] += 1.0;
    }
    let reach = (4.0 * bandwidth_deg).ceil() as i64;
    let kernel: Vec<f64> = (-reach..=reach)
        .map(|d| (-0.5 * (d as f64 / bandwidth_deg).powi(2)).exp())
        .collect();
    (0..360)
        .map(|i| {
            (-reach..=reach)
                .map(|d| {
                    hist[(i as i64 + d).rem_euclid(360) as usize] * kernel[(d + reach) as usize]
                })
                .sum()
        })
        .collect()
}

/// Yaw angles (degrees) of poses about `up`.
pub fn yaws_deg(poses: &[Pose], up: &Vector3<f64>) -> Vec<f64> {
    poses
        .iter()
        .map(|p| yaw_pitch_roll(&p.world_from_cam, up).yaw_deg)
        .collect()
}

/// Fraction of `test` angles with no `train` angle within `radius_deg` (on the circle).
pub fn yaw_uncovered_fraction(train_deg: &[f64], test_deg: &[f64], radius_deg: f64) -> f64 {
    if test_deg.is_empty() {
        return 0.0;
    }
    // Sorted train angles; binary search the neighbours of each test angle.
    let mut t: Vec<f64> = train_deg
        .iter()
        .map(|a| wrap_deg(*a))
        .filter(|a| a.is_finite())
        .collect();
    t.sort_by(f64::total_cmp);
    let covered = |a: f64| -> bool {
        if t.is_empty() {
            return false;
        }
        let a = wrap_deg(a);
        let i = t.partition_point(|x| *x < a);
        let cand = [t[i % t.len()], t[(i + t.len() - 1) % t.len()]];
        cand.iter().any(|x| wrap_deg(a - x).abs() <= radius_deg)
    };
    test_deg.iter().filter(|a| !covered(**a)).count() as f64 / test_deg.len() as f64
}

/// Fraction of `test` poses with no `train` pose both within `radius_m` (camera centres) and
/// within `radius_deg` of yaw about `up`.
pub fn pose_uncovered_fraction(
    train: &[Pose],
    test: &[Pose],
    up: &Vector3<f64>,
    radius_deg: f64,
    radius_m: f64,
) -> f64 {
    if test.is_empty() {
        return 0.0;
    }
    let train_yaw = yaws_deg(train, up);
    let uncovered = test
        .iter()
        .filter(|q| {
            let qy = yaw_pitch_roll(&q.world_from_cam, up).yaw_deg;
            !train.iter().zip(&train_yaw).any(|(p, py)| {
                (p.centre_world - q.centre_world).norm() <= radius_m
                    && wrap_deg(qy - py).abs() <= radius_deg
            })
        })
        .count();
    uncovered as f64 / test.len() as f64
}

/// Extent of a set of camera centres: the diagonal of their bounding box in the ground plane of
/// `up`, metres.
pub fn ground_extent_m(poses: &[Pose], up: &Vector3<f64>) -> f64 {
    let (e1, e2) = crate::ground_basis(up);
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in poses {
        let c = [p.centre_world.dot(&e1), p.centre_world.dot(&e2)];
        for k in 0..2 {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k]);
        }
    }
    if poses.is_empty() {
        return 0.0;
    }
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt()
}

/// Robust fusion of several estimates of one camera pose (`reloc localize --top-k`, beyond the
/// paper): the **medoid** in translation (the estimate whose centre has the least summed
/// distance to the others) defines the inliers — every estimate whose centre lies within
/// `max(2 × the median distance to the medoid, 1e-9)` of it; the result is the mean centre of the
/// inliers and the chordal L2 mean of their rotations (the normalised sum of the quaternions,
/// each flipped into the medoid's hemisphere). With one or two estimates the medoid wins ties by
/// order, so `K = 1` returns the estimate itself. `None` for an empty slice.
pub fn fuse_poses(estimates: &[Pose]) -> Option<Pose> {
    let n = estimates.len();
    let medoid = (0..n).min_by(|&a, &b| {
        let cost = |i: usize| -> f64 {
            estimates
                .iter()
                .map(|e| (e.centre_world - estimates[i].centre_world).norm())
                .sum()
        };
        cost(a).total_cmp(&cost(b)).then(a.cmp(&b))
    })?;
    let m = &estimates[medoid];
    let mut d: Vec<f64> = estimates
        .iter()
        .map(|e| (e.centre_world - m.centre_world).norm())
        .collect();
    let dist = d.clone();
    d.sort_by(f64::total_cmp);
    let radius = (2.0 * d[n / 2]).max(1e-9);
    let inliers: Vec<&Pose> = estimates
        .iter()
        .zip(&dist)
        .filter(|(_, &di)| di <= radius)
        .map(|(e, _)| e)
        .collect();
    let centre = inliers
        .iter()
        .fold(Vector3::zeros(), |acc, e| acc + e.centre_world)
        / inliers.len() as f64;
    let q0 = m.world_from_cam.into_inner();
    let sum = inliers
        .iter()
        .fold(nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0), |acc, e| {
            let q = e.world_from_cam.into_inner();
            if q.dot(&q0) < 0.0 {
                acc - q
            } else {
                acc + q
            }
        });
    let rotation = nalgebra::UnitQuaternion::try_new(sum, 1e-12).unwrap_or(m.world_from_cam);
    Some(Pose::new(rotation, centre))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The median rule by hand: odd count → the middle, even → the mean of the two middle
    /// values, infinities sort last (and make an even median infinite), empty → NaN.
    #[test]
    fn median_rules_by_hand() {
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0]), 3.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[f64::INFINITY, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[f64::INFINITY, 1.0]), f64::INFINITY);
    }

    #[test]
    fn histogram_wraps() {
        let h = circular_histogram(&[-180.0, 179.9, 180.0, 0.0, 540.0], 90.0);
        assert_eq!(h, vec![3, 0, 1, 1]);
    }

    #[test]
    fn four_modes_found() {
        let mut a = Vec::new();
        for m in [0.0, 90.0, 180.0, -90.0] {
            for k in -3..=3 {
                a.push(m + k as f64);
            }
        }
        let mut modes = circular_modes(&a, 5.0, 0.2, 20.0);
        modes.sort_by(f64::total_cmp);
        assert_eq!(modes.len(), 4, "{modes:?}");
        for (m, e) in modes.iter().zip([-180.0, -90.0, 0.0, 90.0]) {
            assert!(wrap_deg(m - e).abs() <= 1.0, "{m} vs {e}");
        }
    }

    #[test]
    fn uncovered_by_hand() {
        let train = [0.0, 90.0];
        // 3 deg and 178 deg from the nearest train yaw...: 3 covered, 45 not, -177 (=183) not,
        // 92 covered.
        let f = yaw_uncovered_fraction(&train, &[3.0, 45.0, -177.0, 92.0], 5.0);
        assert!((f - 0.5).abs() < 1e-12);
        assert_eq!(yaw_uncovered_fraction(&[], &[1.0], 5.0), 1.0);
        // Wrap-around: 178 is covered by -179.
        assert_eq!(yaw_uncovered_fraction(&[-179.0], &[178.0], 5.0), 0.0);
    }

    #[test]
    fn linear_histogram_clamps() {
        assert_eq!(
            linear_histogram(&[-5.0, 0.5, 1.5, 9.0], 0.0, 2.0, 2),
            vec![2, 2]
        );
    }
    #[test]
    fn fuse_poses_by_hand() {
        use nalgebra::UnitQuaternion;
        let yaw = |deg: f64, x: f64| {
            Pose::new(
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians()),
                Vector3::new(x, 0.0, 0.0),
            )
        };
        // Three agreeing estimates (x = 0, 1, 2; yaw 10°, 20°, 30°) and one outlier (x = 50).
        // Summed distances: 53, 51, 51, 147 → medoid x = 1 (first of the tie). Distances to it:
        // 1, 0, 1, 49 → median (sorted [0, 1, 1, 49], index 2) = 1, radius 2: inliers x = 0, 1,
        // 2 → centre x = 1, yaw = mean of 10/20/30 = 20° (the chordal mean of three rotations
        // about one axis symmetric around 20° is exactly 20°).
        let f = fuse_poses(&[
            yaw(10.0, 0.0),
            yaw(20.0, 1.0),
            yaw(30.0, 2.0),
            yaw(0.0, 50.0),
        ])
        .unwrap();
        assert!((f.centre_world - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let angle = f.world_from_cam.angle_to(&UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            20f64.to_radians(),
        ));
        assert!(angle < 1e-9, "{angle}");
        // One estimate: itself. None: nothing.
        let one = yaw(45.0, 3.0);
        assert_eq!(fuse_poses(&[one]).unwrap(), one);
        assert!(fuse_poses(&[]).is_none());
        // Antipodal quaternions of the same rotation do not cancel.
        let q = yaw(30.0, 0.0);
        let flipped = Pose::new(
            UnitQuaternion::new_unchecked(-q.world_from_cam.into_inner()),
            q.centre_world,
        );
        let f = fuse_poses(&[q, flipped]).unwrap();
        assert!(f.world_from_cam.angle_to(&q.world_from_cam) < 1e-9);
    }
}
