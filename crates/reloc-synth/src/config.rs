//! Configuration of the samplers and the synthesis, with the paper's values as presets.

use serde::{Deserialize, Serialize};

/// Which of the paper's two sets of values a scene gets: the supplementary's outdoor
/// (Cambridge) or indoor (7-Scenes) samplers, synthesis limits and loss weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScenePreset {
    Outdoor,
    Indoor,
}

impl ScenePreset {
    /// The one detection rule: a scene whose training cameras spread over more than this
    /// (ground extent, [`reloc_geometry::stats::ground_extent_m`]) is outdoor.
    pub const OUTDOOR_MIN_EXTENT_M: f64 = 20.0;

    /// `outdoor` or `indoor`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "outdoor" => Some(Self::Outdoor),
            "indoor" => Some(Self::Indoor),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Outdoor => "outdoor",
            Self::Indoor => "indoor",
        }
    }

    /// The preset of a scene whose training cameras span `ground_extent_m` metres.
    pub fn from_extent_m(ground_extent_m: f64) -> Self {
        if ground_extent_m > Self::OUTDOOR_MIN_EXTENT_M {
            Self::Outdoor
        } else {
            Self::Indoor
        }
    }

    /// The preset of the training poses `poses` (`up`: the world's up vector).
    pub fn detect(poses: &[reloc_geometry::Pose], up: &nalgebra::Vector3<f64>) -> Self {
        Self::from_extent_m(reloc_geometry::stats::ground_extent_m(poses, up))
    }

    /// The preset's sampler and synthesis values.
    pub fn configs(self) -> (InDistConfig, OodConfig, SynthConfig) {
        match self {
            Self::Outdoor => (
                InDistConfig::outdoor(),
                OodConfig::outdoor(),
                SynthConfig::outdoor(),
            ),
            Self::Indoor => (
                InDistConfig::indoor(),
                OodConfig::indoor(),
                SynthConfig::indoor(),
            ),
        }
    }

    /// The loss weights `(β, γ)` of Eq. 3: (3, 0) outdoor, (0, 0) indoor (supplementary).
    pub fn loss_weights(self) -> (f64, f64) {
        match self {
            Self::Outdoor => (3.0, 0.0),
            Self::Indoor => (0.0, 0.0),
        }
    }
}

/// In-Distribution sampling (paper Sec. 3.2, Eq. 2: `Ĉ = C_NN + N(0, Σ_in)`,
/// `Σ_in = diag(α_q I₄, α_t I₃)`; supplementary "In-Distribution").
///
/// **Choice**: the paper writes α as the entries of a covariance matrix but calls them "scalar
/// multipliers … that add small scale perturbations" and gives α_t in metres; a variance would
/// be in m². We therefore read α as **standard deviations** (α_t = 1 m outdoor perturbs the
/// centre by ~1 m per axis). `alpha_is_variance = true` reads them as variances instead (σ = √α).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InDistConfig {
    /// Perturbation of each quaternion component of the NN pose (then renormalised). Paper: 0.02.
    pub alpha_q: f64,
    /// Perturbation of each camera-centre coordinate of the NN pose, metres. Paper: 1 m outdoor,
    /// 0.1 m indoor.
    pub alpha_t_m: f64,
    /// Probability that the NN is replaced by its perturbed synthetic view. Paper: 50%.
    pub nn_probability: f64,
    /// Rotation-only perturbation of the query's quaternion components. Paper: 0.02.
    pub query_alpha_q: f64,
    /// Probability that the query gets the rotation-only perturbation. Paper: 50%.
    pub query_probability: f64,
    /// Read the α values as variances rather than standard deviations.
    pub alpha_is_variance: bool,
}

impl InDistConfig {
    pub fn outdoor() -> Self {
        Self {
            alpha_q: 0.02,
            alpha_t_m: 1.0,
            nn_probability: 0.5,
            query_alpha_q: 0.02,
            query_probability: 0.5,
            alpha_is_variance: false,
        }
    }

    pub fn indoor() -> Self {
        Self {
            alpha_t_m: 0.1,
            ..Self::outdoor()
        }
    }

    /// Standard deviation used for a configured α.
    pub fn sigma(&self, alpha: f64) -> f64 {
        if self.alpha_is_variance {
            alpha.max(0.0).sqrt()
        } else {
            alpha
        }
    }
}

impl Default for InDistConfig {
    fn default() -> Self {
        Self::outdoor()
    }
}

/// Out-of-Distribution sampling (supplementary "Out-of-Distribution"): rotation = query rotation
/// composed with yaw/roll/pitch drawn from `N(0, σ)` about the scene's up vector; translation in
/// two stages: a large perturbation, snap to the nearest training camera centre, then a small
/// perturbation. All σ are standard deviations (the supplementary says so).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OodConfig {
    pub sigma_yaw_deg: f64,
    pub sigma_pitch_deg: f64,
    pub sigma_roll_deg: f64,
    /// Large perturbation in the ground plane (each of the two ground axes), metres.
    pub large_ground_m: f64,
    /// Large perturbation along the up vector, metres.
    pub large_height_m: f64,
    /// Small perturbation after snapping, ground plane, metres.
    pub small_ground_m: f64,
    /// Small perturbation after snapping, along up, metres.
    pub small_height_m: f64,
    /// Snap the large perturbation to the nearest training camera centre (paper: yes). Without
    /// it the small perturbation is added to the largely perturbed centre.
    pub snap_to_training: bool,
    /// Probability that a training pair uses the real NN instead of a synthetic one. Paper: 25%.
    pub real_nn_probability: f64,
    /// Until this epoch the synthetic view is the NN or the query with 50% each; after it,
    /// always the NN. Paper: 700.
    pub swap_until_epoch: usize,
}

impl OodConfig {
    /// Outdoor values: σ yaw/roll/pitch = 30°/10°/2.5°, large 10 m ground / 0.1 m height, small
    /// 0.5 m / 0.1 m.
    pub fn outdoor() -> Self {
        Self {
            sigma_yaw_deg: 30.0,
            sigma_pitch_deg: 2.5,
            sigma_roll_deg: 10.0,
            large_ground_m: 10.0,
            large_height_m: 0.1,
            small_ground_m: 0.5,
            small_height_m: 0.1,
            snap_to_training: true,
            real_nn_probability: 0.25,
            swap_until_epoch: 700,
        }
    }

    /// Indoor values: 15° on every axis, large 0.5 m and small 0.25 m in all directions (the
    /// supplementary writes "α_t,large = 0.25 m" twice; the second is the small one).
    pub fn indoor() -> Self {
        Self {
            sigma_yaw_deg: 15.0,
            sigma_pitch_deg: 15.0,
            sigma_roll_deg: 15.0,
            large_ground_m: 0.5,
            large_height_m: 0.5,
            small_ground_m: 0.25,
            small_height_m: 0.25,
            ..Self::outdoor()
        }
    }
}

impl Default for OodConfig {
    fn default() -> Self {
        Self::outdoor()
    }
}

/// View synthesis (Eq. 1 and supplementary): source choice, filling and acceptance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// At most this many source images per view. Paper: 10.
    pub max_sources: usize,
    /// Stop adding sources once this fraction of the target pixels is filled. Paper: 80%.
    pub fill_target: f64,
    /// Views filled less than this are unusable (no loss). Paper: 30%.
    pub min_fill: f64,
    /// Sources must be within this rotation of the target. Paper: 30° outdoor, 15° indoor.
    pub source_max_rotation_deg: f64,
    /// Half-size of the square splat of each warped point, pixels. `0` is the paper's single
    /// pixel (`⌊x̂/ẑ⌋`); `1` splats 3x3 to close the cracks of magnified surfaces.
    pub splat_radius_px: u32,
}

impl SynthConfig {
    pub fn outdoor() -> Self {
        Self {
            max_sources: 10,
            fill_target: 0.8,
            min_fill: 0.3,
            source_max_rotation_deg: 30.0,
            splat_radius_px: 0,
        }
    }

    pub fn indoor() -> Self {
        Self {
            source_max_rotation_deg: 15.0,
            ..Self::outdoor()
        }
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self::outdoor()
    }
}

#[cfg(test)]
mod scene_preset_tests {
    use super::*;

    #[test]
    fn preset_rule_names_and_values() {
        assert_eq!(ScenePreset::from_extent_m(283.5), ScenePreset::Outdoor);
        assert_eq!(ScenePreset::from_extent_m(20.0), ScenePreset::Indoor);
        assert_eq!(ScenePreset::from_extent_m(3.1), ScenePreset::Indoor);
        for p in [ScenePreset::Outdoor, ScenePreset::Indoor] {
            assert_eq!(ScenePreset::parse(p.name()), Some(p));
        }
        assert_eq!(ScenePreset::parse("street"), None);
        assert_eq!(ScenePreset::Indoor.configs().1, OodConfig::indoor());
        assert_eq!(ScenePreset::Outdoor.loss_weights(), (3.0, 0.0));
        assert_eq!(ScenePreset::Indoor.loss_weights(), (0.0, 0.0));
    }
}
