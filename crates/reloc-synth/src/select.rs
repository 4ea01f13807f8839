//! Source images for a synthetic view (supplementary): the `max_sources` training images
//! closest in translation among those within `source_max_rotation_deg` of the target rotation,
//! ordered by translation distance.

use reloc_geometry::{rotation_error_deg, translation_error_m, Pose};

use crate::SynthConfig;

/// Indices into `candidates`, nearest first.
pub fn select_sources(target: &Pose, candidates: &[Pose], cfg: &SynthConfig) -> Vec<usize> {
    let mut eligible: Vec<(f64, usize)> = candidates
        .iter()
        .enumerate()
        .filter(|(_, p)| rotation_error_deg(p, target) <= cfg.source_max_rotation_deg)
        .map(|(i, p)| (translation_error_m(p, target), i))
        .collect();
    eligible.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    eligible
        .into_iter()
        .take(cfg.max_sources)
        .map(|(_, i)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn rotation_filter_then_distance_order() {
        let yaw = |deg: f64, x: f64| {
            Pose::new(
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), deg.to_radians()),
                Vector3::new(x, 0.0, 0.0),
            )
        };
        let cands = vec![
            yaw(0.0, 5.0),
            yaw(40.0, 0.1),
            yaw(10.0, 1.0),
            yaw(-29.0, 3.0),
            yaw(0.0, 2.0),
        ];
        let cfg = SynthConfig {
            max_sources: 3,
            ..SynthConfig::outdoor()
        };
        assert_eq!(select_sources(&yaw(0.0, 0.0), &cands, &cfg), vec![2, 4, 3]);
    }
}
