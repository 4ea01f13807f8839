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

pub use features::{distance, extract, match_mutual, Descriptors, Detector, Features};
pub use pnp::{solve, Correspondence, Solution, SolveFailure, SolveSettings};

#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    #[error("local features: {0}")]
    Features(String),
}

/// Settings of the refinement (`reloc localize --refine pnp`). Pixel thresholds are at the
/// refinement's working size (`short_side`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Map images matched per query: the top K of the retrieval.
    pub top_k: usize,
    /// The local features: `xfeat-lighterglue`, `xfeat`, `sift` or `orb`.
    pub detector: Detector,
    /// When `detector` is learned and its weights are not found (and none were given): these
    /// features instead, said in a message (`None`: an error). `reloc localize
    /// --refine-features` sets none: features asked for by name are not swapped. Absent from a
    /// file: none (not the default preset's).
    #[serde(default)]
    pub fallback_detector: Option<Detector>,
    /// Rounds: 1 matches the retrieved map images only; 2 then matches the `top_k` map images
    /// nearest the refined pose (their camera centres, within `pose_max_rotation_deg` of its
    /// rotation) and keeps that answer when it passes the rule — the retrieved images often
    /// overlap the query little, the nearest ones much.
    pub rounds: usize,
    /// Round 2: the largest rotation (°) between the refined pose and a map image.
    pub pose_max_rotation_deg: f64,
    /// Round 2 also starts from a round-1 pose that fell short of the rule but has at least this
    /// many inliers (0: only from refined poses); the answer of round 2 must pass the whole rule.
    /// A near miss is often right with too few matches: the map images nearest it, matched
    /// guided by it, give the inliers it lacked, while a wrong one finds few.
    pub retry_min_inliers: usize,
    /// A query that rounds 1 and 2 left at its fallback is matched once more with the `top_k`
    /// map images nearest the row's own pose (a model row's regressed pose, a retrieval row's
    /// NN: [`pose_neighbours`]), unguided, then round 2 from there. A regressed pose nearer the
    /// query than its NN finds map images the retrieval missed; a query already refined is
    /// never touched, so a row is never worse for it.
    pub retry_from_pose: bool,
    /// Round 2 matches guided by the round-1 pose: each lifted map point is projected into the
    /// query and matched to the query keypoints within this radius (px; 0 = unguided
    /// matching as in round 1). Not with a learned matcher, which matches round 2 unguided
    /// (on redkitchen guided nearest neighbours in round 2 took LighterGlue from 91.3% to
    /// 79.7% within 5 cm, 5°).
    pub guided_radius_px: f64,
    /// Short side (px) query and map images are resized to for the features; 0 keeps them as
    /// stored.
    pub short_side: u32,
    /// Keypoints per image at most.
    pub max_features: usize,
    /// A learned matcher (LighterGlue) reads at most this many of each image's keypoints, the
    /// best by score: its attention grows with the square of the count (1,024 with 1,024:
    /// 0.3 s a pair on 2 cores; 2,048: 1.0 s).
    pub matcher_max_keypoints: usize,
    /// Lowe's ratio: the nearest descriptor closer than this times the second nearest.
    pub ratio: f32,
    /// ORB: largest Hamming distance (bits of 256) of a match.
    pub max_hamming: u32,
    /// XFeat: least cosine similarity of a match (the reference's matcher uses 0.82).
    pub min_cosine: f32,
    /// XFeat: an image whose short side is below this (px) is upscaled to it before the network
    /// and its keypoints scaled back (XFeat reads 8x8 cells; the 160x90 demo views would give a
    /// 20x11 grid); 0 never upscales.
    pub xfeat_short_side: u32,
    /// A map keypoint whose 3x3 depth neighbourhood varies by more than this fraction is on a
    /// depth edge and not lifted: for measured depth (RGB-D, a built-in world's exact depth).
    pub depth_edge_tolerance: f64,
    /// The same test for depth fused by `reloc depth` (sparse MVS + an aligned dense prior): it
    /// is smooth across the scene's edges and noisy on flat surfaces, so a tolerance made for
    /// measured depth rejects most of its keypoints (docs/experiments/refinement.md, "Built-in street").
    pub fused_depth_edge_tolerance: f64,
    /// With sparse 3-D (SfM points rendered into the map image, [`MapFeatures::new_sparse`]):
    /// a map keypoint takes the point observed nearest to it within this radius (px).
    pub sparse_radius_px: f64,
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

/// Keypoints an image at most in [`RefineConfig::smoke`].
pub const SMOKE_KEYPOINTS: usize = 256;

impl Default for RefineConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

impl RefineConfig {
    /// Indoor scenes (7-Scenes: 640x480 RGB-D frames, metres of depth): XFeat matched by
    /// LighterGlue (its best 1,024 keypoints) against the top 3, round 2 unguided (LighterGlue
    /// again, on the map images nearest the refined pose); otherwise [`RefineConfig::indoor_orb`],
    /// whose ORB is also the fallback where `xfeat-lighterglue.pt` is not found. On real
    /// redkitchen (map 0–599, test 700–999, the SfM pseudo ground truth) this gave 1.44 cm /
    /// 0.47° and 92.3% within 5 cm, 5°, every query refined, where ORB gave 1.82 / 0.49 and
    /// 76.3%, XFeat with nearest neighbours 2.16 / 0.58 and 74.0% (docs/experiments/refinement.md), at 1.7 s a
    /// query for the matching on 2 cores (ORB: 0.07 s).
    pub fn indoor() -> Self {
        Self {
            detector: Detector::XfeatLighterglue,
            fallback_detector: Some(Detector::Orb),
            ..Self::indoor_orb()
        }
    }

    /// Indoor scenes without learned features: ORB against the top 3 (on real redkitchen ORB
    /// refined more queries than SIFT, as precisely, in half the time; round 2 from near misses
    /// of 10 inliers took it from 6.87 cm / 3.01° to 6.41 cm / 2.85°, 251 to 276 of 300
    /// refined, against the KinectFusion poses: docs/experiments/refinement.md).
    pub fn indoor_orb() -> Self {
        Self {
            top_k: 3,
            detector: Detector::Orb,
            fallback_detector: None,
            rounds: 2,
            pose_max_rotation_deg: 30.0,
            guided_radius_px: 8.0,
            short_side: 480,
            max_features: 2000,
            matcher_max_keypoints: 1024,
            ratio: 0.85,
            max_hamming: 80,
            min_cosine: 0.82,
            xfeat_short_side: 360,
            depth_edge_tolerance: 0.05,
            fused_depth_edge_tolerance: 0.05,
            retry_min_inliers: 10,
            retry_from_pose: true,
            sparse_radius_px: 2.0,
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

    /// Outdoor scenes (Cambridge-like: wide 16:9 frames, far structure, retrieval often metres
    /// off): XFeat against the top 10, the images upscaled to a 360 px short side for it, 1,500
    /// keypoints; SIFT where XFeat's weights are not found. On the built-in street (the default
    /// demo's world, 160x90 views) XFeat gave 0.20 m / 0.50° with exact depth and 0.20 / 0.61
    /// with fused depth where SIFT gave 0.70 / 2.32 and 0.72 / 2.55 (3,000 keypoints: 0.21 /
    /// 0.52 at twice the matching time; SIFT is the same at 1,500 and 3,000: docs/experiments/refinement.md). The
    /// top 10, not 3: the street's retrieved image often shows another stretch of the facades. A
    /// looser depth-edge test (far depth is noisier in relative terms; fused depth far looser:
    /// 0.5 against 0.1 took SIFT's fused rows from 3.12 m / 11.3° to 1.09 m / 3.46°), and round 2
    /// from near misses of 10 inliers.
    pub fn outdoor() -> Self {
        Self {
            top_k: 10,
            detector: Detector::Xfeat,
            fallback_detector: Some(Detector::Sift),
            max_features: 1500,
            depth_edge_tolerance: 0.1,
            fused_depth_edge_tolerance: 0.5,
            sparse_radius_px: 2.0,
            ..Self::indoor_orb()
        }
    }

    /// The settings to run where this config's learned features have no weights: the
    /// `fallback_detector` in their place (`None` without one).
    pub fn fallen_back(&self) -> Option<Self> {
        self.fallback_detector.map(|d| Self {
            detector: d,
            fallback_detector: None,
            ..self.clone()
        })
    }

    /// Smoke-test sizes (`reloc run --quick`, `reloc demo --quick`): at most
    /// [`SMOKE_KEYPOINTS`] keypoints an image and for the learned matcher, everything else
    /// as set. The quick runs' images are tiny (64x48 to 128x96), upscaled for the features:
    /// LighterGlue on its 1,024 best keypoints was most of a quick indoor run.
    pub fn smoke(self) -> Self {
        Self {
            max_features: self.max_features.min(SMOKE_KEYPOINTS),
            matcher_max_keypoints: self.matcher_max_keypoints.min(SMOKE_KEYPOINTS),
            ..self
        }
    }

    /// Whether round 2 matches guided by round 1's pose: with a radius and nearest-neighbour
    /// matching (a learned matcher matches round 2 unguided).
    pub fn guided_second_round(&self) -> bool {
        self.guided_radius_px > 0.0 && !self.detector.learned_matcher()
    }

    /// The preset by its name (`indoor`, `indoor-orb`, `outdoor`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "indoor" => Some(Self::indoor()),
            "indoor-orb" => Some(Self::indoor_orb()),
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
    /// `(width, height)` of the image the keypoints are in (a learned matcher normalises
    /// keypoints by it).
    pub size_px: [u32; 2],
}

/// A learned matcher of two feature sets (LighterGlue), run outside this crate since it needs a
/// network: the `(i, j)` pairs of `query`'s and `map`'s features, each set with the size (px)
/// of the image its keypoints are in, reading at most the first `max_keypoints` of each (the
/// best: keypoints come in score order). `Err` says why a pair could not be matched.
pub trait PairMatcher: Sync {
    fn match_pair(
        &self,
        query: &Features,
        query_size_px: [u32; 2],
        map: &Features,
        map_size_px: [u32; 2],
        max_keypoints: usize,
    ) -> Result<Vec<(usize, usize)>, String>;
}

impl MapFeatures {
    /// Features of a map image `gray` (taken by `camera`, at `gray`'s size, posed at `pose`)
    /// lifted with `depth` (any size covering the image's field of view), keypoints on depth
    /// edges dropped with `edge_tolerance` ([`lift::depth_at`]; `cfg.depth_edge_tolerance` for
    /// measured depth, `cfg.fused_depth_edge_tolerance` for fused depth).
    pub fn new(
        gray: &GrayImage,
        camera: &PinholeCamera,
        pose: &Pose,
        depth: &DepthMap,
        edge_tolerance: f64,
        cfg: &RefineConfig,
    ) -> Result<Self, RefineError> {
        Ok(Self::from_dense(
            extract(gray, cfg.detector, cfg.max_features)?,
            camera,
            pose,
            depth,
            edge_tolerance,
        ))
    }

    /// [`MapFeatures::new`] of features already computed (`all`, at the size of `camera`):
    /// the learned features of another crate (XFeat) enter here.
    pub fn from_dense(
        all: Features,
        camera: &PinholeCamera,
        pose: &Pose,
        depth: &DepthMap,
        edge_tolerance: f64,
    ) -> Self {
        Self::lifted(all, camera, pose, |x, y| {
            lift::depth_at(depth, camera, x, y, edge_tolerance).map(|z| (x, y, z))
        })
    }

    /// Features of a map image lifted with sparse 3-D: `depth` holds the depth of the SfM
    /// points the image observes at their pixels (`reloc_depth::sparse::depth_from_points`),
    /// empty elsewhere. A keypoint takes the point nearest to it within
    /// `cfg.sparse_radius_px` ([`lift::sparse_point_near`]): its world point is that SfM point
    /// (to half a pixel of the map's rendering), not the keypoint's own ray.
    pub fn new_sparse(
        gray: &GrayImage,
        camera: &PinholeCamera,
        pose: &Pose,
        depth: &DepthMap,
        cfg: &RefineConfig,
    ) -> Result<Self, RefineError> {
        Ok(Self::from_sparse(
            extract(gray, cfg.detector, cfg.max_features)?,
            camera,
            pose,
            depth,
            cfg.sparse_radius_px,
        ))
    }

    /// [`MapFeatures::new_sparse`] of features already computed (`all`, at the size of
    /// `camera`), each taking the SfM point observed nearest it within `radius_px`.
    pub fn from_sparse(
        all: Features,
        camera: &PinholeCamera,
        pose: &Pose,
        depth: &DepthMap,
        radius_px: f64,
    ) -> Self {
        Self::lifted(all, camera, pose, |x, y| {
            lift::sparse_point_near(depth, camera, x, y, radius_px)
        })
    }

    /// The features `all`, each kept where `lift_point(x, y)` gives the pixel and depth of its
    /// world point.
    fn lifted(
        all: Features,
        camera: &PinholeCamera,
        pose: &Pose,
        lift_point: impl Fn(f64, f64) -> Option<(f64, f64, f64)>,
    ) -> Self {
        let mut keep = Vec::new();
        let mut world = Vec::new();
        for (i, xy) in all.keypoints_xy.iter().enumerate() {
            if let Some((px, py, z)) = lift_point(xy[0] as f64, xy[1] as f64) {
                keep.push(i);
                world.push(lift::world_point(camera, pose, px, py, z));
            }
        }
        MapFeatures {
            features: all.select(&keep),
            world,
            detected: all.len(),
            size_px: [camera.width, camera.height],
        }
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
    /// The pose PnP found, kept or not (`None` where the solve failed); not saved.
    #[serde(skip)]
    pub solved: Option<Pose>,
    #[serde(with = "reloc_geometry::json_f64")]
    pub matching_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub pnp_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub refinement_secs: f64,
}

/// The `k` map images nearest `estimate`: by camera-centre distance among those whose rotation
/// is within `max_rotation_deg` of it, then (if fewer) the rest by rotation difference.
pub fn pose_neighbours(
    estimate: &Pose,
    map: &[Pose],
    k: usize,
    max_rotation_deg: f64,
) -> Vec<usize> {
    let mut near: Vec<(f64, usize)> = Vec::new();
    let mut far: Vec<(f64, usize)> = Vec::new();
    for (j, p) in map.iter().enumerate() {
        let rot = reloc_geometry::rotation_error_deg(p, estimate);
        if rot <= max_rotation_deg {
            near.push(((p.centre_world - estimate.centre_world).norm(), j));
        } else {
            far.push((rot, j));
        }
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    far.sort_by(|a, b| a.0.total_cmp(&b.0));
    near.into_iter().chain(far).take(k).map(|x| x.1).collect()
}

/// Where round 2 starts for a query, after round 1 gave `first`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondRound {
    /// The pose whose nearest map images round 2 matches.
    pub from: Pose,
    /// Whether round 2's matches are guided by `from`: only for a refined pose. Matches guided
    /// by a pose not yet trusted agree with it whether it is right or not.
    pub guided: bool,
}

/// Round 2's start after round 1 gave `first` (`None`: no round 2): the refined pose; or a near
/// miss, the solved pose of a fallback with at least `cfg.retry_min_inliers` inliers (when that
/// is above 0), matched unguided.
pub fn second_round(first: &Refinement, cfg: &RefineConfig) -> Option<SecondRound> {
    if cfg.rounds < 2 {
        return None;
    }
    if first.refined {
        return Some(SecondRound {
            from: first.pose,
            guided: true,
        });
    }
    let near_miss = cfg.retry_min_inliers > 0 && first.inliers >= cfg.retry_min_inliers;
    first.solved.filter(|_| near_miss).map(|from| SecondRound {
        from,
        guided: false,
    })
}

/// The answer after both rounds, with both rounds' times: round 2's where it ran (`plan`, from
/// [`second_round`]) and refined, else round 1's; a near miss whose round 2 fell short too says
/// so after round 1's reason.
pub fn merge_rounds(
    first: Refinement,
    second: Refinement,
    plan: Option<&SecondRound>,
) -> Refinement {
    let (m, p, l) = (
        first.matching_secs + second.matching_secs,
        first.pnp_secs + second.pnp_secs,
        first.refinement_secs + second.refinement_secs,
    );
    let mut out = match plan {
        Some(_) if second.refined => second,
        Some(SecondRound { guided: false, .. }) => Refinement {
            reason: first.reason.map(|why| {
                format!(
                    "{why}; round 2 from this near miss: {}",
                    second.reason.as_deref().unwrap_or("not refined")
                )
            }),
            ..first
        },
        _ => first,
    };
    (out.matching_secs, out.pnp_secs, out.refinement_secs) = (m, p, l);
    out
}

/// The 2D–3D matches of a query (features `query`, in an image of `query_size_px`) against map
/// images: by `matcher` where given, else by mutual nearest neighbours ([`match_mutual`]).
pub fn correspondences(
    query: &Features,
    query_size_px: [u32; 2],
    maps: &[&MapFeatures],
    matcher: Option<&dyn PairMatcher>,
    cfg: &RefineConfig,
) -> Result<Vec<Correspondence>, String> {
    let mut out = Vec::new();
    for m in maps {
        let pairs = match matcher {
            Some(matcher) => matcher.match_pair(
                query,
                query_size_px,
                &m.features,
                m.size_px,
                cfg.matcher_max_keypoints,
            )?,
            None => match_mutual(
                query,
                &m.features,
                cfg.ratio,
                cfg.max_hamming,
                cfg.min_cosine,
            ),
        };
        for (qi, mi) in pairs {
            // A matcher's indices are checked, not trusted.
            let (Some(xy), Some(world)) = (query.keypoints_xy.get(qi), m.world.get(mi)) else {
                return Err(format!(
                    "the matcher gave the pair ({qi}, {mi}) for {} and {} features",
                    query.keypoints_xy.len(),
                    m.world.len()
                ));
            };
            out.push(Correspondence {
                pixel: Vector2::new(xy[0] as f64, xy[1] as f64),
                world: *world,
            });
        }
    }
    Ok(out)
}

/// 2D–3D matches guided by a pose `estimate` of the query (taken by `camera`): each map point
/// in front of the query and inside it is projected, and matched to the query keypoint of
/// least descriptor distance within `cfg.guided_radius_px`, when that is below `cfg.ratio`
/// times the second least in the radius (or the only one) and, for ORB, at most
/// `cfg.max_hamming` bits; a query keypoint claimed by several map points of one map image
/// keeps the nearest descriptor.
pub fn guided_correspondences(
    query: &Features,
    camera: &PinholeCamera,
    estimate: &Pose,
    maps: &[&MapFeatures],
    cfg: &RefineConfig,
) -> Vec<Correspondence> {
    let r = cfg.guided_radius_px.max(0.5);
    // Query keypoints in a grid of `r`-sized cells.
    let cols = (camera.width as f64 / r).ceil() as usize + 1;
    let rows = (camera.height as f64 / r).ceil() as usize + 1;
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); cols * rows];
    let cell = |x: f64, y: f64| -> Option<(usize, usize)> {
        (x >= 0.0 && y >= 0.0 && x.is_finite() && y.is_finite())
            .then(|| ((x / r) as usize, (y / r) as usize))
            .filter(|(c, w)| *c < cols && *w < rows)
    };
    for (i, xy) in query.keypoints_xy.iter().enumerate() {
        if let Some((c, w)) = cell(xy[0] as f64, xy[1] as f64) {
            grid[w * cols + c].push(i);
        }
    }
    let max_d = match query.descriptors {
        Descriptors::Orb(_) => cfg.max_hamming as f32,
        Descriptors::Sift(_) => f32::INFINITY,
        // Unit vectors at least `min_cosine` similar: at most √(2 − 2·min_cosine) apart.
        Descriptors::Xfeat(_) => (2.0 - 2.0 * cfg.min_cosine).max(0.0).sqrt(),
    };
    let mut out = Vec::new();
    for m in maps {
        // query keypoint -> (distance, map point)
        let mut best: std::collections::HashMap<usize, (f32, usize)> = Default::default();
        for (j, w) in m.world.iter().enumerate() {
            let Some(p) = camera.project(&estimate.cam_from_world_point(w)) else {
                continue;
            };
            let Some((c0, r0)) = cell(p.x, p.y) else {
                continue;
            };
            let (mut d1, mut d2, mut i1) = (f32::INFINITY, f32::INFINITY, usize::MAX);
            for wr in r0.saturating_sub(1)..=(r0 + 1).min(rows - 1) {
                for wc in c0.saturating_sub(1)..=(c0 + 1).min(cols - 1) {
                    for &i in &grid[wr * cols + wc] {
                        let q = query.keypoints_xy[i];
                        let (dx, dy) = (q[0] as f64 - p.x, q[1] as f64 - p.y);
                        if dx * dx + dy * dy > r * r {
                            continue;
                        }
                        let Some(d) = distance(query, i, &m.features, j) else {
                            continue;
                        };
                        if d < d1 {
                            d2 = d1;
                            d1 = d;
                            i1 = i;
                        } else if d < d2 {
                            d2 = d;
                        }
                    }
                }
            }
            if i1 == usize::MAX || d1 > max_d || (d2.is_finite() && d1 >= cfg.ratio * d2) {
                continue;
            }
            let e = best.entry(i1).or_insert((f32::INFINITY, usize::MAX));
            if d1 < e.0 {
                *e = (d1, j);
            }
        }
        let mut pairs: Vec<(usize, usize)> = best.into_iter().map(|(i, (_, j))| (i, j)).collect();
        pairs.sort_unstable();
        for (i, j) in pairs {
            let xy = query.keypoints_xy[i];
            out.push(Correspondence {
                pixel: Vector2::new(xy[0] as f64, xy[1] as f64),
                world: m.world[j],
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
    if s.rmse_px.is_nan() || s.rmse_px > cfg.max_rmse_px {
        return Err(format!(
            "reprojection RMSE {:.2} px above {:.2} px",
            s.rmse_px, cfg.max_rmse_px
        ));
    }
    let c = s.pose.centre_world;
    if !(c.iter().all(|v| v.is_finite())
        && s.pose.world_from_cam.coords.iter().all(|v| v.is_finite()))
    {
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
    refine_query_guided(query, camera, maps, fallback, None, None, cfg, stream)
}

/// [`refine_query`] with the matches guided by `guide` (a pose estimate of the query, see
/// [`guided_correspondences`]) when given and [`RefineConfig::guided_second_round`], else made
/// by `matcher` where given ([`correspondences`]).
#[allow(clippy::too_many_arguments)]
pub fn refine_query_guided(
    query: &Features,
    camera: &PinholeCamera,
    maps: &[&MapFeatures],
    fallback: Pose,
    guide: Option<&Pose>,
    matcher: Option<&dyn PairMatcher>,
    cfg: &RefineConfig,
    stream: u64,
) -> Refinement {
    let t0 = Instant::now();
    let corr = match guide {
        Some(g) if cfg.guided_second_round() => {
            Ok(guided_correspondences(query, camera, g, maps, cfg))
        }
        _ => correspondences(query, [camera.width, camera.height], maps, matcher, cfg),
    };
    let matching_secs = t0.elapsed().as_secs_f64();
    let corr = match corr {
        Ok(c) => c,
        Err(why) => {
            return Refinement {
                pose: fallback,
                refined: false,
                reason: Some(format!("matching: {why}")),
                matches: 0,
                inliers: 0,
                rmse_px: f64::NAN,
                solved: None,
                matching_secs,
                pnp_secs: 0.0,
                refinement_secs: 0.0,
            }
        }
    };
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
        solved: solution.as_ref().ok().map(|s| s.pose),
        matching_secs,
        pnp_secs,
        refinement_secs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Map poses by hand: two within 30° (nearest first by centre), one beyond (last).
    #[test]
    fn pose_neighbours_by_hand() {
        use reloc_geometry::UnitQuaternion;
        let at = |x: f64, yaw_deg: f64| {
            Pose::new(
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians()),
                Vector3::new(x, 0.0, 0.0),
            )
        };
        let map = [at(0.5, 0.0), at(5.0, 40.0), at(2.0, 10.0), at(0.1, 90.0)];
        let q = at(0.0, 0.0);
        assert_eq!(pose_neighbours(&q, &map, 2, 30.0), vec![0, 2]);
        // Fewer within the limit than asked: then by rotation (40° before 90°).
        assert_eq!(pose_neighbours(&q, &map, 4, 30.0), vec![0, 2, 1, 3]);
        assert!(pose_neighbours(&q, &[], 3, 30.0).is_empty());
    }

    #[test]
    fn smoke_caps_only_the_keypoints() {
        let indoor = RefineConfig::indoor();
        let smoke = indoor.clone().smoke();
        assert_eq!(
            (smoke.max_features, smoke.matcher_max_keypoints),
            (256, 256)
        );
        assert_eq!(
            RefineConfig {
                max_features: 2000,
                matcher_max_keypoints: 1024,
                ..smoke.clone()
            },
            indoor
        );
        // Below the cap: kept.
        let small = RefineConfig {
            max_features: 100,
            ..RefineConfig::outdoor()
        };
        assert_eq!(small.clone().smoke().max_features, 100);
    }

    #[test]
    fn presets_by_name_and_toml_round_trip() {
        assert_eq!(RefineConfig::preset("indoor"), Some(RefineConfig::indoor()));
        assert_eq!(
            RefineConfig::preset("outdoor"),
            Some(RefineConfig::outdoor())
        );
        assert_eq!(RefineConfig::preset("street"), None);
        let json = serde_json::to_string(&RefineConfig::outdoor()).unwrap();
        let back: RefineConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, RefineConfig::outdoor());
        // Missing fields take the defaults; unknown ones are refused.
        let part: RefineConfig = serde_json::from_str(r#"{"top_k": 5}"#).unwrap();
        assert_eq!(part.top_k, 5);
        assert_eq!(part.min_inliers, RefineConfig::default().min_inliers);
        assert!(serde_json::from_str::<RefineConfig>(r#"{"topk": 5}"#).is_err());
        // The fallback: the ORB preset, the other settings kept.
        let mut indoor = RefineConfig::indoor();
        indoor.top_k = 7;
        assert_eq!(
            indoor.fallen_back().unwrap(),
            RefineConfig {
                top_k: 7,
                ..RefineConfig::indoor_orb()
            }
        );
        assert_eq!(
            RefineConfig::outdoor().fallen_back().unwrap().detector,
            Detector::Sift
        );
        assert_eq!(RefineConfig::indoor_orb().fallen_back(), None);
        // Round 2 is guided for nearest neighbours only.
        assert!(RefineConfig::indoor_orb().guided_second_round());
        assert!(!RefineConfig::indoor().guided_second_round());
        for c in [RefineConfig::indoor(), RefineConfig::indoor_orb()] {
            let text = toml::to_string(&c).unwrap();
            assert_eq!(toml::from_str::<RefineConfig>(&text).unwrap(), c, "{text}");
        }
    }

    fn refinement(refined: bool, inliers: usize, solved: Option<Pose>) -> Refinement {
        Refinement {
            pose: Pose::new(
                reloc_geometry::UnitQuaternion::identity(),
                Vector3::new(1.0, 0.0, 0.0),
            ),
            refined,
            reason: (!refined).then(|| "few inliers".into()),
            matches: 40,
            inliers,
            rmse_px: 1.0,
            solved,
            matching_secs: 0.0,
            pnp_secs: 0.0,
            refinement_secs: 0.0,
        }
    }

    /// Round 2's start by hand: a refined pose, guided; a near miss from its solved pose,
    /// unguided, only with `retry_min_inliers` above 0 and reached; nothing with one round.
    #[test]
    fn second_round_by_hand() {
        let solved = Pose::new(
            reloc_geometry::UnitQuaternion::identity(),
            Vector3::new(0.0, 2.0, 0.0),
        );
        let cfg = RefineConfig {
            retry_min_inliers: 10,
            ..RefineConfig::outdoor()
        };
        let refined = refinement(true, 30, Some(solved));
        assert_eq!(
            second_round(&refined, &cfg),
            Some(SecondRound {
                from: refined.pose,
                guided: true
            })
        );
        assert_eq!(
            second_round(&refinement(false, 10, Some(solved)), &cfg),
            Some(SecondRound {
                from: solved,
                guided: false
            })
        );
        assert_eq!(
            second_round(&refinement(false, 9, Some(solved)), &cfg),
            None
        );
        assert_eq!(second_round(&refinement(false, 20, None), &cfg), None);
        let no_retry = RefineConfig {
            retry_min_inliers: 0,
            ..cfg.clone()
        };
        assert_eq!(
            second_round(&refinement(false, 20, Some(solved)), &no_retry),
            None
        );
        let one_round = RefineConfig { rounds: 1, ..cfg };
        assert_eq!(second_round(&refined, &one_round), None);
    }

    /// Merging the rounds by hand: round 2 refined replaces round 1; a near miss whose round 2
    /// fell short keeps round 1's pose and says so; without round 2, round 1 stays; the times
    /// of both rounds add up in every case.
    #[test]
    fn merge_rounds_by_hand() {
        let timed = |refined, inliers, secs| Refinement {
            matching_secs: secs,
            pnp_secs: secs,
            refinement_secs: secs,
            ..refinement(refined, inliers, None)
        };
        let near_miss = SecondRound {
            from: refinement(false, 0, None).pose,
            guided: false,
        };
        let refined_plan = SecondRound {
            guided: true,
            ..near_miss
        };
        let mut second = timed(true, 40, 2.0);
        second.pose.centre_world.x = 9.0;
        let won = merge_rounds(timed(false, 12, 1.0), second.clone(), Some(&near_miss));
        assert!(won.refined && won.inliers == 40 && won.pose.centre_world.x == 9.0);
        assert_eq!(
            (won.matching_secs, won.pnp_secs, won.refinement_secs),
            (3.0, 3.0, 3.0)
        );
        let lost = merge_rounds(
            timed(false, 12, 1.0),
            timed(false, 15, 2.0),
            Some(&near_miss),
        );
        assert!(!lost.refined && lost.inliers == 12 && lost.matching_secs == 3.0);
        assert_eq!(
            lost.reason.as_deref(),
            Some("few inliers; round 2 from this near miss: few inliers")
        );
        // A refined round 1 whose round 2 fell short: round 1, its reason untouched (none).
        let kept = merge_rounds(
            timed(true, 30, 1.0),
            timed(false, 5, 2.0),
            Some(&refined_plan),
        );
        assert!(kept.refined && kept.reason.is_none() && kept.inliers == 30);
        let alone = merge_rounds(timed(false, 3, 1.0), timed(false, 0, 0.0), None);
        assert_eq!(alone.reason.as_deref(), Some("few inliers"));
    }

    /// A near miss: 20 exact matches (distinct ORB descriptors, the query's keypoints the
    /// projections of the map's points) against a rule that asks for 25 inliers. The answer is
    /// the fallback, and the solved pose (kept for round 2) is the true one to 1e-3 m.
    #[test]
    fn a_near_miss_falls_back_and_keeps_its_solved_pose() {
        let cam = PinholeCamera::new(640, 480, 500.0, 500.0, 319.5, 239.5).unwrap();
        let truth = Pose::new(
            reloc_geometry::UnitQuaternion::from_euler_angles(0.1, -0.3, 0.2),
            Vector3::new(4.0, -1.0, 2.0),
        );
        let (mut query, mut map) = (Features::default(), MapFeatures::default());
        let (mut dq, mut dm) = (Vec::new(), Vec::new());
        for i in 0..20u8 {
            // A 5x4 grid of pixels at depths 3-6 m.
            let (u, v) = (80.0 + 110.0 * (i % 5) as f64, 60.0 + 110.0 * (i / 5) as f64);
            let depth = 3.0 + (i % 4) as f64;
            map.world
                .push(truth.world_from_cam_point(&cam.unproject(u, v, depth)));
            query.keypoints_xy.push([u as f32, v as f32]);
            map.features.keypoints_xy.push([0.0, 0.0]);
            // Descriptor i: byte i set to 0xff, the rest 0 (8 bits from every other one).
            let mut d = [0u8; 32];
            d[i as usize] = 0xff;
            dq.push(d);
            dm.push(d);
        }
        query.descriptors = Descriptors::Orb(dq);
        map.features.descriptors = Descriptors::Orb(dm);
        let fallback = Pose::new(reloc_geometry::UnitQuaternion::identity(), Vector3::zeros());
        let r = refine_query(
            &query,
            &cam,
            &[&map],
            fallback,
            &RefineConfig::indoor_orb(),
            0,
        );
        assert!(!r.refined);
        assert_eq!(r.pose, fallback);
        assert_eq!((r.matches, r.inliers), (20, 20));
        let solved = r.solved.expect("a solved pose");
        let t = reloc_geometry::translation_error_m(&solved, &truth);
        assert!(t < 1e-3, "{t} m");
        assert!(r.reason.unwrap().contains("at least 25 needed"));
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
