use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::{GeometryError, Pose};

/// The world up vector estimated from camera poses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpEstimate {
    /// Unit up vector in world coordinates.
    pub up_world: Vector3<f64>,
    /// Fraction of cameras kept as inliers by the robust re-estimation.
    pub inlier_fraction: f64,
    /// Median angle between a camera's up direction and the estimate, degrees.
    pub median_angle_deg: f64,
}

/// Estimate the world up vector as the robust mean of the cameras' up directions (camera `-y` in
/// world coordinates): start from the normalised mean, then three times keep the cameras whose
/// up direction lies within `max(3 × median angle, 10°)` of the estimate and re-average.
/// Hand-held and street-level cameras are held roughly upright, so this needs no assumption about
/// which world axis is vertical (Cambridge scenes differ: +Z, −Y, or tilted).
pub fn estimate_up(poses: &[Pose]) -> Result<UpEstimate, GeometryError> {
    let ups: Vec<Vector3<f64>> = poses.iter().map(Pose::up_world).collect();
    if ups.is_empty() {
        return Err(GeometryError::NotEnoughData {
            reason: "no camera poses to estimate the up vector from".into(),
        });
    }
    let mean_of = |keep: &[bool]| -> Option<Vector3<f64>> {
        let s: Vector3<f64> = ups
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(u, _)| *u)
            .sum();
        (s.norm() > 1e-9).then(|| s.normalize())
    };
    let mut keep = vec![true; ups.len()];
    let mut up = mean_of(&keep).ok_or_else(|| GeometryError::NotEnoughData {
        reason: "camera up directions cancel out".into(),
    })?;
    let mut median = 0.0;
    for _ in 0..3 {
        let angles: Vec<f64> = ups
            .iter()
            .map(|u| u.dot(&up).clamp(-1.0, 1.0).acos().to_degrees())
            .collect();
        median = median_of(&angles);
        let limit = (3.0 * median).max(10.0);
        keep = angles.iter().map(|a| *a <= limit).collect();
        if let Some(u) = mean_of(&keep) {
            up = u;
        }
    }
    let angles: Vec<f64> = ups
        .iter()
        .map(|u| u.dot(&up).clamp(-1.0, 1.0).acos().to_degrees())
        .collect();
    if !angles.is_empty() {
        median = median_of(&angles);
    }
    let inliers = keep.iter().filter(|k| **k).count();
    Ok(UpEstimate {
        up_world: up,
        inlier_fraction: inliers as f64 / ups.len() as f64,
        median_angle_deg: median,
    })
}

/// The median of the finite values ([`crate::stats::median`]).
fn median_of(values: &[f64]) -> f64 {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    crate::stats::median(&v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{world_from_cam_from_yaw_pitch_roll, YawPitchRoll};

    #[test]
    fn recovers_tilted_up_despite_outliers() {
        let truth = Vector3::new(0.0, 0.92, 0.39).normalize();
        let mut poses = Vec::new();
        for i in 0..90 {
            let ypr = YawPitchRoll {
                yaw_deg: i as f64 * 4.0,
                pitch_deg: ((i * 7) % 11) as f64 - 5.0,
                roll_deg: ((i * 3) % 7) as f64 - 3.0,
            };
            poses.push(Pose::new(
                world_from_cam_from_yaw_pitch_roll(&truth, &ypr),
                Vector3::zeros(),
            ));
        }
        // 10 % of cameras upside down (corrupt poses).
        for i in 0..10 {
            let ypr = YawPitchRoll {
                yaw_deg: i as f64 * 30.0,
                pitch_deg: 0.0,
                roll_deg: 180.0,
            };
            poses.push(Pose::new(
                world_from_cam_from_yaw_pitch_roll(&truth, &ypr),
                Vector3::zeros(),
            ));
        }
        let est = estimate_up(&poses).unwrap();
        let err_deg = est
            .up_world
            .dot(&truth)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(err_deg < 1.0, "error {err_deg} deg");
        assert!((est.inlier_fraction - 0.9).abs() < 1e-9);
    }

    #[test]
    fn empty_is_an_error() {
        assert!(estimate_up(&[]).is_err());
    }
}
