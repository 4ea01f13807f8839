//! Geometric refinement of a coarse pose — beyond the paper, which stops at the regressed pose.
//!
//! For a query, its top-K retrieved map images are matched with ORB features (mutual nearest
//! neighbours + ratio test, [`features`]); each matched map keypoint is lifted to a world point
//! with the map image's metric depth and pose ([`lift`]: the dataset's RGB-D depth, the fused
//! depth of `reloc depth`, or a built-in world's exact depth); the query pose comes from PnP +
//! RANSAC and a Levenberg–Marquardt refinement on the inliers ([`pnp`]). The rule of
//! [`decide`] keeps the refined pose only when enough matches agree with it, else the caller's
//! fallback (the regressed pose, or the NN's pose without a model) and says why.
//!
//! Pure: images, depth maps and poses in, poses and reports out.

pub mod features;
pub mod lift;
pub mod pnp;

use std::time::Instant;

use image::GrayImage;
use reloc_geometry::{DepthMap, PinholeCamera, Pose, Vector2, Vector3};
use serde::{Deserialize, Serialize};

pub use features::{extract, match_mutual, Features};
pub use pnp::{solve, Correspondence, Solution, SolveFailure, SolveSettings};

#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    #[error("ORB features: {0}")]
    Features(String),
}

/// Settings of the refinement (`reloc localize --refine pnp`). Pixel thresholds are at the
/// refinement's working size (`short_side`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Map images matched per query: the top K of the retrieval.
    pub top_k: usize,
    /// Short side (px) query and map images are resized to for the features; 0 keeps them as
    /// stored.
    pub short_side: u32,
    /// ORB keypoints per image at most.
    pub max_features: usize,
    /// Lowe's ratio: the nearest descriptor closer than this times the second nearest.
    pub ratio: f32,
    /// Largest Hamming distance (bits of 256) of a match.
    pub max_hamming: u32,
    /// A map keypoint whose 3x3 depth neighbourhood varies by more than this fraction is on a
    /// depth edge and not lifted.
    pub depth_edge_tolerance: f64,
    /// RANSAC inlier threshold, px.
    pub reproj_threshold_px: f64,
    pub ransac_iterations: usize,
    pub confidence: f64,
    pub lm_iterations: usize,
    /// The refined pose is kept with at least this many inliers ...
    pub min_inliers: usize,
    /// ... that are at least this share of the 2D–3D matches ...
    pub min_inlier_ratio: f64,
    /// ... and reproject with at most this RMSE (px).
    pub max_rmse_px: f64,
    pub seed: u64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

impl RefineConfig {
    /// Indoor scenes (7-Scenes: 640x480 RGB-D frames, metres of depth).
    pub fn indoor() -> Self {
        Self {
            top_k: 3,
            short_side: 480,
            max_features: 2000,
            ratio: 0.85,
            max_hamming: 80,
            depth_edge_tolerance: 0.05,
            reproj_threshold_px: 4.0,
            ransac_iterations: 2000,
            confidence: 0.9999,
            lm_iterations: 50,
            min_inliers: 25,
            min_inlier_ratio: 0.1,
            max_rmse_px: 3.0,
            seed: 0,
        }
    }

    /// Outdoor scenes (Cambridge-like: wide 16:9 frames, far structure): more keypoints for the
    /// wider frame, a looser depth-edge test (far depth is noisier in relative terms).
    pub fn outdoor() -> Self {
        Self {
            max_features: 3000,
            depth_edge_tolerance: 0.1,
            ..Self::indoor()
        }
    }

    /// The preset by its name (`indoor`, `outdoor`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "indoor" => Some(Self::indoor()),
            "outdoor" => Some(Self::outdoor()),
            _ => None,
        }
    }

    fn solve_settings(&self, seed: u64) -> SolveSettings {
        SolveSettings {
            reproj_threshold_px: self.reproj_threshold_px,
            ransac_iterations: self.ransac_iterations,
            confidence: self.confidence,
            lm_iterations: self.lm_iterations,
            seed,
        }
    }
}

/// A map image ready for matching: its features, and for each a world point (keypoints without
/// valid depth are dropped).
#[derive(Clone, Debug, Default)]
pub struct MapFeatures {
    pub features: Features,
    /// `[N]`, one per kept keypoint.
    pub world: Vec<Vector3<f64>>,
    /// Keypoints found before dropping those without depth.
    pub detected: usize,
}

impl MapFeatures {
    /// Features of a map image `gray` (taken by `camera`, at `gray`'s size, posed at `pose`)
    /// lifted with `depth` (any size covering the image's field of view).
    pub fn new(
        gray: &GrayImage,
        camera: &PinholeCamera,
        pose: &Pose,
        depth: &DepthMap,
        cfg: &RefineConfig,
    ) -> Result<Self, RefineError> {
        let all = extract(gray, cfg.max_features)?;
        let mut out = MapFeatures {
            detected: all.len(),
            ..Default::default()
        };
        for (xy, d) in all.keypoints_xy.iter().zip(&all.descriptors) {
            let (x, y) = (xy[0] as f64, xy[1] as f64);
            if let Some(z) = lift::depth_at(depth, camera, x, y, cfg.depth_edge_tolerance) {
                out.features.keypoints_xy.push(*xy);
                out.features.descriptors.push(*d);
                out.world.push(lift::world_point(camera, pose, x, y, z));
            }
        }
        Ok(out)
    }
}

/// What the refinement did for one query.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// The answer: the refined pose, or the fallback.
    pub pose: Pose,
    /// Whether `pose` is the refined pose (`false`: the fallback).
    pub refined: bool,
    /// Why the fallback was kept (`None` when refined).
    pub reason: Option<String>,
    /// 2D–3D matches over the top-K map images.
    pub matches: usize,
    pub inliers: usize,
    #[serde(with = "reloc_geometry::json_f64")]
    pub rmse_px: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub matching_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub pnp_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub refinement_secs: f64,
}

/// The 2D–3D matches of a query (features `query`) against map images.
pub fn correspondences(
    query: &Features,
    maps: &[&MapFeatures],
    cfg: &RefineConfig,
) -> Vec<Correspondence> {
    let mut out = Vec::new();
    for m in maps {
        for (qi, mi) in match_mutual(query, &m.features, cfg.ratio, cfg.max_hamming) {
            let xy = query.keypoints_xy[qi];
            out.push(Correspondence {
                pixel: Vector2::new(xy[0] as f64, xy[1] as f64),
                world: m.world[mi],
            });
        }
    }
    out
}

/// The rule between the refined pose and the fallback: refined when the solve succeeded with at
/// least `min_inliers` inliers, at least `min_inlier_ratio` of the matches, an RMSE of at most
/// `max_rmse_px` and a finite pose; otherwise `Err(reason)`.
pub fn decide(
    solution: &Result<Solution, SolveFailure>,
    matches: usize,
    cfg: &RefineConfig,
) -> Result<(), String> {
    let s = solution.as_ref().map_err(|e| e.to_string())?;
    let ratio = s.inliers.len() as f64 / matches.max(1) as f64;
    if s.inliers.len() < cfg.min_inliers {
        return Err(format!(
            "{} inliers of {} matches, at least {} needed",
            s.inliers.len(),
            matches,
            cfg.min_inliers
        ));
    }
    if ratio < cfg.min_inlier_ratio {
        return Err(format!(
            "{} inliers are {:.0}% of {} matches, at least {:.0}% needed",
            s.inliers.len(),
            100.0 * ratio,
            matches,
            100.0 * cfg.min_inlier_ratio
        ));
    }
    if !(s.rmse_px <= cfg.max_rmse_px) {
        return Err(format!(
            "reprojection RMSE {:.2} px above {:.2} px",
            s.rmse_px, cfg.max_rmse_px
        ));
    }
    let c = s.pose.centre_world;
    if !(c.iter().all(|v| v.is_finite()) && s.pose.world_from_cam.coords.iter().all(|v| v.is_finite())) {
        return Err("non-finite pose".into());
    }
    Ok(())
}

/// Refines one query: `query` are its features at the size of `camera`; `maps` its top-K map
/// images; `fallback` the pose kept when the refinement is not trusted; `stream` makes the
/// RANSAC seed of this query (`seed::mix(cfg.seed, stream)`).
pub fn refine_query(
    query: &Features,
    camera: &PinholeCamera,
    maps: &[&MapFeatures],
    fallback: Pose,
    cfg: &RefineConfig,
    stream: u64,
) -> Refinement {
    let t0 = Instant::now();
    let corr = correspondences(query, maps, cfg);
    let matching_secs = t0.elapsed().as_secs_f64();
    let solution = pnp::solve(
        camera,
        &corr,
        &cfg.solve_settings(reloc_geometry::seed::mix(cfg.seed, stream)),
    );
    let (pnp_secs, refinement_secs, inliers, rmse_px) = match &solution {
        Ok(s) => (s.pnp_secs, s.refinement_secs, s.inliers.len(), s.rmse_px),
        Err(_) => (0.0, 0.0, 0, f64::NAN),
    };
    let verdict = decide(&solution, corr.len(), cfg);
    let (pose, refined, reason) = match (&solution, verdict) {
        (Ok(s), Ok(())) => (s.pose, true, None),
        (_, Err(why)) => (fallback, false, Some(why)),
        (Err(e), Ok(())) => (fallback, false, Some(e.to_string())),
    };
    Refinement {
        pose,
        refined,
        reason,
        matches: corr.len(),
        inliers,
        rmse_px,
        matching_secs,
        pnp_secs,
        refinement_secs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_by_name_and_toml_round_trip() {
        assert_eq!(RefineConfig::preset("indoor"), Some(RefineConfig::indoor()));
        assert_eq!(RefineConfig::preset("outdoor"), Some(RefineConfig::outdoor()));
        assert_eq!(RefineConfig::preset("street"), None);
        let json = serde_json::to_string(&RefineConfig::outdoor()).unwrap();
        let back: RefineConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, RefineConfig::outdoor());
        // Missing fields take the defaults; unknown ones are refused.
        let part: RefineConfig = serde_json::from_str(r#"{"top_k": 5}"#).unwrap();
        assert_eq!(part.top_k, 5);
        assert_eq!(part.min_inliers, RefineConfig::default().min_inliers);
        assert!(serde_json::from_str::<RefineConfig>(r#"{"topk": 5}"#).is_err());
    }

    /// No features at all: the fallback, and the reason says how many matches there were.
    #[test]
    fn a_query_without_matches_falls_back_and_says_so() {
        let cam = PinholeCamera::new(640, 480, 500.0, 500.0, 319.5, 239.5).unwrap();
        let fallback = Pose::new(
            reloc_geometry::UnitQuaternion::identity(),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let r = refine_query(
            &Features::default(),
            &cam,
            &[&MapFeatures::default()],
            fallback,
            &RefineConfig::default(),
            0,
        );
        assert!(!r.refined);
        assert_eq!(r.pose, fallback);
        assert_eq!(r.matches, 0);
        let why = r.reason.unwrap();
        assert!(why.contains("0 2D-3D matches"), "{why}");
    }
}
