//! Geometric refinement of localised queries (beyond the paper; `reloc localize --refine pnp`):
//! the files around [`reloc_refine`] — the query and map images at the refinement's size, the
//! map depth (the dataset's own or a `reloc depth` folder), and the per-query reports.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::RgbImage;
use reloc_data::{Frame, Scene, Split};
use reloc_geometry::{DepthMap, PinholeCamera};
use reloc_refine::{Descriptors, Detector, Features, MapFeatures, RefineConfig};
use serde::{Deserialize, Serialize};

use crate::answer::Localized;
use crate::error::{bail, Context, Result};
use crate::progress::Progress;

/// Where the map images' metric depth comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum MapDepth {
    /// Each training frame's own depth (7-Scenes RGB-D, a built-in world's exact depth, COLMAP
    /// dense maps).
    Dataset,
    /// The fused depth maps of `reloc depth` in this folder.
    Fused(PathBuf),
    /// The SfM points each map image observes in this model (`nvm:FILE` or `colmap:DIR`, as
    /// `reloc depth --sparse` reads them): a map keypoint takes the observed point nearest to
    /// it (`RefineConfig::sparse_radius_px`), no dense depth needed.
    Points(crate::options::SparseSource),
}

impl MapDepth {
    /// A short description for tables and messages.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Dataset => "dataset depth",
            Self::Fused(_) => "fused depth",
            Self::Points(_) => "SfM points",
        }
    }
}

/// Options of the refinement stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineOptions {
    pub config: RefineConfig,
    pub depth: MapDepth,
    /// The weights of learned features (`xfeat.pt` for `config.detector = xfeat`); `None`:
    /// searched as `reloc weights` finds them (`$RELOC_WEIGHTS`, reloc's cache).
    #[serde(default)]
    pub weights: Option<PathBuf>,
}

impl RefineOptions {
    /// The options with `config` and `depth`, learned-feature weights searched.
    pub fn new(config: RefineConfig, depth: MapDepth) -> Self {
        Self {
            config,
            depth,
            weights: None,
        }
    }
}

/// What computes the local features of an image at the refinement's size: kornia-imgproc's
/// ORB or SIFT on the grey image, or the XFeat network (burn, the CPU backend) on the RGB image
/// as its reference reads it.
pub enum Extractor {
    Kornia(Detector),
    Xfeat {
        net: Box<reloc_model::xfeat::XFeatModel>,
        device: burn::tensor::Device,
        /// Images with a shorter short side are upscaled to it first (`RefineConfig::xfeat_short_side`).
        min_short_side: u32,
        /// LighterGlue, for `xfeat-lighterglue` (its file holds both networks).
        matcher: Option<Box<LighterGlueMatcher>>,
    },
}

/// LighterGlue ([`reloc_model::xfeat::lighterglue`]) as the refinement's
/// [`reloc_refine::PairMatcher`].
pub struct LighterGlueMatcher {
    pub net: reloc_model::xfeat::lighterglue::LighterGlue,
    pub config: reloc_model::xfeat::lighterglue::MatchConfig,
    pub device: burn::tensor::Device,
}

impl reloc_refine::PairMatcher for LighterGlueMatcher {
    fn match_pair(
        &self,
        query: &Features,
        query_size_px: [u32; 2],
        map: &Features,
        map_size_px: [u32; 2],
        max_keypoints: usize,
    ) -> std::result::Result<Vec<(usize, usize)>, String> {
        use reloc_model::xfeat::lighterglue::{Side, INPUT_DIM};
        // The first `max` keypoints (XFeat's come best first).
        fn side(
            f: &Features,
            size_px: [u32; 2],
            max: usize,
        ) -> std::result::Result<Side<'_>, String> {
            match &f.descriptors {
                Descriptors::Xfeat(d) => {
                    let n = f.keypoints_xy.len().min(d.len() / INPUT_DIM).min(max);
                    Ok(Side {
                        keypoints_xy: &f.keypoints_xy[..n],
                        descriptors: &d[..n * INPUT_DIM],
                        size_px,
                    })
                }
                _ => Err("LighterGlue matches XFeat descriptors only".to_string()),
            }
        }
        let (a, b) = (
            side(query, query_size_px, max_keypoints)?,
            side(map, map_size_px, max_keypoints)?,
        );
        self.net
            .match_pair(a, b, &self.config, &self.device)
            .map(|m| m.pairs)
            .map_err(|e| e.to_string())
    }
}

impl Extractor {
    /// The extractor of `detector`: for XFeat its network from `weights` or, without it, the
    /// `xfeat.pt` found in the weights search path; BatchNorm folded.
    pub fn new(detector: Detector, weights: Option<&Path>, min_short_side: u32) -> Result<Self> {
        if !detector.is_learned() {
            return Ok(Self::Kornia(detector));
        }
        let invalid = |e: reloc_model::ModelError| crate::PipelineError::invalid(e.to_string());
        // `xfeat-lighterglue.pt` holds the XFeat network too.
        let path = reloc_model::weights::find(
            detector.name(),
            weights,
            &reloc_model::weights::process_env,
        )
        .map_err(|e| crate::PipelineError::invalid(e.to_string()))?;
        let device = burn::tensor::Device::flex();
        let net = reloc_model::xfeat::load(&path, &device)
            .map_err(invalid)?
            .fold_batchnorm();
        let matcher = if detector.learned_matcher() {
            Some(Box::new(LighterGlueMatcher {
                net: reloc_model::xfeat::lighterglue::load(&path, &device).map_err(invalid)?,
                config: Default::default(),
                device: device.clone(),
            }))
        } else {
            None
        };
        Ok(Self::Xfeat {
            net: Box::new(net),
            device,
            min_short_side,
            matcher,
        })
    }

    /// The learned matcher of these features, if they have one.
    pub fn matcher(&self) -> Option<&dyn reloc_refine::PairMatcher> {
        match self {
            Self::Xfeat {
                matcher: Some(m), ..
            } => Some(m.as_ref()),
            _ => None,
        }
    }

    /// Whether [`Extractor::extract`] may run on several images at once (the network runs one
    /// image at a time and uses every core itself).
    fn parallel(&self) -> bool {
        matches!(self, Self::Kornia(_))
    }

    /// Up to `max_features` features of `rgb` (pixel coordinates of `rgb`).
    pub fn extract(&self, rgb: &RgbImage, max_features: usize) -> Result<Features> {
        match self {
            Self::Kornia(d) => {
                let gray = image::DynamicImage::ImageRgb8(rgb.clone()).into_luma8();
                reloc_refine::extract(&gray, *d, max_features)
                    .map_err(|e| crate::PipelineError::invalid(e.to_string()))
            }
            Self::Xfeat {
                net,
                device,
                min_short_side,
                ..
            } => {
                // XFeat reads 8x8 cells: a small image (the 160x90 demo views: a 20x11 grid)
                // gives few, coarse keypoints, so it is upscaled first and the keypoints scaled
                // back (sub-pixel in the stored image).
                let (w0, h0) = rgb.dimensions();
                let short = w0.min(h0).max(1);
                let up;
                let rgb = if *min_short_side > short {
                    let s = f64::from(*min_short_side) / f64::from(short);
                    let (nw, nh) = (
                        (f64::from(w0) * s).round() as u32,
                        (f64::from(h0) * s).round() as u32,
                    );
                    up = image::imageops::resize(
                        rgb,
                        nw,
                        nh,
                        image::imageops::FilterType::CatmullRom,
                    );
                    &up
                } else {
                    rgb
                };
                let (w, h) = rgb.dimensions();
                let (sx, sy) = (f64::from(w0) / f64::from(w), f64::from(h0) / f64::from(h));
                let grey = reloc_model::xfeat::detect::grey_from_rgb(rgb.as_raw());
                let cfg = reloc_model::xfeat::DetectConfig {
                    top_k: max_features,
                    ..Default::default()
                };
                let k =
                    reloc_model::xfeat::detect(net, &grey, w as usize, h as usize, &cfg, device)
                        .map_err(|e| crate::PipelineError::invalid(e.to_string()))?;
                // Pixel centres map as (x + 0.5) * s - 0.5 between the two sizes.
                let keypoints_xy = if (sx, sy) == (1.0, 1.0) {
                    k.xy
                } else {
                    k.xy.iter()
                        .map(|&[x, y]| {
                            [
                                ((f64::from(x) + 0.5) * sx - 0.5) as f32,
                                ((f64::from(y) + 0.5) * sy - 0.5) as f32,
                            ]
                        })
                        .collect()
                };
                Ok(Features {
                    keypoints_xy,
                    descriptors: Descriptors::Xfeat(k.descriptors),
                })
            }
        }
    }

    /// The features of `frames` at the refinement size (`short_side`), with the camera at that
    /// size, in order: images loaded and described in parallel for kornia's detectors; for a
    /// network, two halves at once, each loaded in parallel in chunks and described one after
    /// another.
    fn features_of(
        &self,
        frames: &[&Frame],
        short_side: u32,
        max_features: usize,
        progress: &dyn Progress,
    ) -> Result<Vec<(Features, PinholeCamera)>> {
        use rayon::prelude::*;
        let one = |f: &Frame, rgb: &RgbImage| {
            self.extract(rgb, max_features)
                .map_err(|e| crate::PipelineError::invalid(format!("{}: {e}", f.name)))
        };
        if self.parallel() {
            return frames
                .par_iter()
                .map(|f| {
                    let (rgb, camera) = load_rgb(f, short_side)?;
                    let feats = one(f, &rgb)?;
                    progress.inc();
                    Ok((feats, camera))
                })
                .collect();
        }
        // A network: two halves at once (one image at a time leaves a core of two mostly
        // idle), each loaded in parallel in chunks and described one after another.
        reloc_train::parallel::try_in_halves(frames, 16, |part| {
            let mut out = Vec::with_capacity(part.len());
            for chunk in part.chunks(16) {
                let loaded: Vec<(RgbImage, PinholeCamera)> = chunk
                    .par_iter()
                    .map(|f| load_rgb(f, short_side))
                    .collect::<Result<_>>()?;
                for (f, (rgb, camera)) in chunk.iter().zip(loaded) {
                    out.push((one(f, &rgb)?, camera));
                    progress.inc();
                }
            }
            Ok(out)
        })
    }
}

/// Times and counts of one refinement pass (the refinement part of the throughput report).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RefineTiming {
    /// The local features used (`XFeat`, `SIFT`, `ORB`): the configured ones, or their
    /// fallback where a learned detector's weights were not found.
    #[serde(default)]
    pub features: String,
    pub queries: usize,
    pub refined: usize,
    pub fallback: usize,
    /// The map images whose features were computed (the union of the queries' top-K lists).
    pub map_images: usize,
    /// Loading, ORB and lifting of those map images (a per-map cost, like building an index).
    #[serde(with = "reloc_geometry::json_f64")]
    pub map_features_secs: f64,
    /// Per query, summed over queries: loading the query and its ORB features, ...
    #[serde(with = "reloc_geometry::json_f64")]
    pub query_features_secs: f64,
    /// ... matching against the top-K map images, ...
    #[serde(with = "reloc_geometry::json_f64")]
    pub matching_secs: f64,
    /// ... PnP + RANSAC, ...
    #[serde(with = "reloc_geometry::json_f64")]
    pub pnp_secs: f64,
    /// ... and the Levenberg–Marquardt refinement.
    #[serde(with = "reloc_geometry::json_f64")]
    pub refinement_secs: f64,
    /// Wall time of the pass (both cores), map features included.
    #[serde(with = "reloc_geometry::json_f64")]
    pub wall_secs: f64,
    /// Queries that rounds 1 and 2 left at their fallback, tried again from the row's own pose
    /// ([`Refiner::retry_from_poses`])...
    #[serde(default)]
    pub retried: usize,
    /// ... and those of them refined there (counted in `refined`).
    #[serde(default)]
    pub retry_refined: usize,
}

/// Where [`Refiner::retry_from_poses`] starts each open query (`open`: indices into `loc`):
/// `(position in open, pose)` from its own pose, and from its NN's (a map frame) where that
/// differs (a model row), so that a model row refines every query its NN's row refines.
fn retry_starts(
    map_frames: &[&Frame],
    loc: &[Localized],
    open: &[usize],
) -> Vec<(usize, reloc_geometry::Pose)> {
    let nn_pose: std::collections::HashMap<&str, reloc_geometry::Pose> = map_frames
        .iter()
        .map(|f| (f.name.as_str(), f.pose))
        .collect();
    let mut starts = Vec::new();
    for (o, &i) in open.iter().enumerate() {
        starts.push((o, loc[i].pose));
        if let Some(&p) = nn_pose.get(loc[i].nn.as_str()) {
            if p != loc[i].pose {
                starts.push((o, p));
            }
        }
    }
    starts
}

/// Matching, PnP and refinement seconds.
type SpentSecs = (f64, f64, f64);

/// Per open query (`n_open` of them), the best of its retries' records (`again`, one per entry
/// of `starts`): refined before not refined, then the most inliers (ties: the first start, the
/// row's own pose); and the matching, PnP and refinement seconds its retries spent.
fn best_retries(
    starts: &[(usize, reloc_geometry::Pose)],
    again: Vec<Localized>,
    n_open: usize,
) -> Result<(Vec<Option<reloc_refine::Refinement>>, Vec<SpentSecs>)> {
    let mut best: Vec<Option<reloc_refine::Refinement>> = vec![None; n_open];
    let mut spent: Vec<SpentSecs> = vec![(0.0, 0.0, 0.0); n_open];
    for ((o, _), a) in starts.iter().zip(again) {
        let Some(r) = a.refine else {
            bail!("refinement: query {} lost its refinement record", a.name);
        };
        let s = &mut spent[*o];
        (s.0, s.1, s.2) = (
            s.0 + r.matching_secs,
            s.1 + r.pnp_secs,
            s.2 + r.refinement_secs,
        );
        let better = match &best[*o] {
            None => true,
            Some(b) => r.refined && (!b.refined || r.inliers > b.inliers),
        };
        if better {
            best[*o] = Some(r);
        }
    }
    Ok((best, spent))
}

impl RefineTiming {
    /// Adds another pass's counts and times.
    pub fn merge(&mut self, other: &RefineTiming) {
        if self.features.is_empty() {
            self.features.clone_from(&other.features);
        }
        self.queries += other.queries;
        self.refined += other.refined;
        self.fallback += other.fallback;
        self.map_images += other.map_images;
        self.map_features_secs += other.map_features_secs;
        self.query_features_secs += other.query_features_secs;
        self.matching_secs += other.matching_secs;
        self.pnp_secs += other.pnp_secs;
        self.refinement_secs += other.refinement_secs;
        self.wall_secs += other.wall_secs;
        self.retried += other.retried;
        self.retry_refined += other.retry_refined;
    }

    /// Per-query time split (ms): query features, matching, PnP, refinement.
    pub fn per_query_ms(&self) -> [f64; 4] {
        let n = self.queries.max(1) as f64 / 1000.0;
        [
            self.query_features_secs / n,
            self.matching_secs / n,
            self.pnp_secs / n,
            self.refinement_secs / n,
        ]
    }
}

/// A frame's image at the refinement size (never enlarged) and the camera at that size.
fn load_rgb(frame: &Frame, short_side: u32) -> Result<(RgbImage, PinholeCamera)> {
    let stored = frame.camera.width.min(frame.camera.height);
    let short = if short_side == 0 {
        stored
    } else {
        short_side.min(stored)
    };
    Ok(reloc_data::load_rgb_resized(
        &frame.image_path,
        &frame.camera,
        short,
    )?)
}

/// An image in memory at the refinement size (never enlarged) and `camera` (its intrinsics at
/// the image's size) at that size: what [`load_rgb`] gives for the image's file.
fn resize_for_refinement(
    rgb: &RgbImage,
    camera: &PinholeCamera,
    short_side: u32,
) -> (RgbImage, PinholeCamera) {
    let stored = rgb.width().min(rgb.height());
    let short = if short_side == 0 {
        stored
    } else {
        short_side.min(stored)
    };
    reloc_data::resize_rgb(rgb, camera, short)
}

/// The RANSAC stream of a query in refinement round `round`: a hash of its features (FNV-1a of
/// the keypoints' bits), so that a query gets the same answer alone, in a batch, from the CLI,
/// from Python or from the server, wherever it stands in a list.
fn query_stream(features: &Features, round: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for xy in &features.keypoints_xy {
        for v in xy {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    reloc_geometry::seed::mix(h, round + 1)
}

/// What [`MapDepth`] names, read: the fused depth set, or the SfM points each map image
/// observes by its name's stem.
enum MapSource {
    Dataset,
    Fused(PathBuf, FusedSet),
    Points(std::collections::HashMap<String, Vec<nalgebra::Vector3<f64>>>),
}

impl MapSource {
    /// Reads what `depth` names (the depth set's manifest, the SfM model).
    fn read(depth: &MapDepth) -> Result<Self> {
        Ok(match depth {
            MapDepth::Dataset => Self::Dataset,
            MapDepth::Fused(dir) => Self::Fused(
                dir.clone(),
                FusedSet::new(reloc_data::depth_set::read(dir).with_context(|| {
                    format!(
                        "reading the fused depth for the refinement in {}",
                        dir.display()
                    )
                })?),
            ),
            MapDepth::Points(spec) => match crate::depth::sparse_source(spec)? {
                crate::depth::Sparse::Points(map) => Self::Points(map),
                _ => bail!("--refine-points takes nvm:FILE or colmap:DIR, not `{spec}`"),
            },
        })
    }

    /// Map frame `frame`'s features `all` (at the working size of `camera`), lifted to 3-D
    /// with its metric depth, or with the SfM points it observes (rendered at the working size).
    fn lift(
        &self,
        frame: &Frame,
        all: Features,
        camera: &PinholeCamera,
        cfg: &RefineConfig,
    ) -> Result<MapFeatures> {
        Ok(match self {
            Self::Points(points) => {
                let observed = points
                    .get(&crate::depth::stem(&frame.name))
                    .map(Vec::as_slice)
                    .unwrap_or_default();
                let depth = reloc_depth::sparse::depth_from_points(observed, camera, &frame.pose);
                MapFeatures::from_sparse(all, camera, &frame.pose, &depth, cfg.sparse_radius_px)
            }
            Self::Dataset => MapFeatures::from_dense(
                all,
                camera,
                &frame.pose,
                &self.depth(frame)?,
                cfg.depth_edge_tolerance,
            ),
            Self::Fused(..) => MapFeatures::from_dense(
                all,
                camera,
                &frame.pose,
                &self.depth(frame)?,
                cfg.fused_depth_edge_tolerance,
            ),
        })
    }

    /// The metric depth of map frame `frame` (not for [`MapSource::Points`]).
    fn depth(&self, frame: &Frame) -> Result<DepthMap> {
        match self {
            Self::Dataset => match &frame.depth {
                Some(_) => Ok(reloc_data::load_frame_depth(frame)?),
                None => bail!(
                    "map frame {} has no depth of its own: refine with the fused depth of `reloc depth` (--refine-depth DIR)",
                    frame.name
                ),
            },
            Self::Fused(dir, set) => match set.by_name.get(&frame.name).map(|&i| &set.set.frames[i]) {
                Some(rec) => Ok(reloc_data::depth_set::load_map(dir, &set.set, rec)?),
                None => bail!(
                    "{}: no depth map for map frame {} (was `reloc depth` run on this dataset's training split?)",
                    dir.join(reloc_data::depth_set::MANIFEST).display(),
                    frame.name
                ),
            },
            Self::Points(_) => bail!("map frame {}: SfM points are not a depth map", frame.name),
        }
    }
}

struct FusedSet {
    set: reloc_data::depth_set::DepthSet,
    /// Frame name → index into `set.frames`.
    by_name: std::collections::HashMap<String, usize>,
}

impl FusedSet {
    fn new(set: reloc_data::depth_set::DepthSet) -> Self {
        let by_name = set
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| (f.name.clone(), i))
            .collect();
        Self { set, by_name }
    }
}

/// `options` with its config's fallback taken (said through `progress`) where the config's
/// learned features have no weights: none given and none found where `reloc weights` looks.
/// Called before the config is saved beside an artefact, so that the saved config is the one
/// that runs ([`Refiner::new`] calls it too).
///
/// With the map's 3-D from SfM points (`MapDepth::Points`), a preset's learned matcher gives way
/// to its fallback too: only keypoints within a few pixels of an SfM point can be lifted, few of
/// XFeat's are, and on the real 4-image COLMAP model LighterGlue gave 80 matches and 16 inliers
/// where ORB gave 201 and 177 (features named with `--refine-features` are kept).
pub fn resolve_features(mut options: RefineOptions, progress: &dyn Progress) -> RefineOptions {
    let cfg = &options.config;
    let Some(f) = cfg.fallen_back() else {
        return options;
    };
    if cfg.detector.learned_matcher() && matches!(options.depth, MapDepth::Points(_)) {
        progress.message(&format!(
            "refinement: the map's 3-D is SfM points: {} instead of {} (`--refine-features` to choose)",
            f.detector.label(),
            cfg.detector.label()
        ));
        options.config = f;
        return options;
    }
    if !cfg.detector.is_learned() || options.weights.is_some() {
        return options;
    }
    if let Err(e) = reloc_model::weights::find(
        cfg.detector.name(),
        None,
        &reloc_model::weights::process_env,
    ) {
        progress.message(&format!(
            "refinement: {e}; using {} instead (`reloc weights fetch {}` for {})",
            f.detector.label(),
            cfg.detector.name(),
            cfg.detector.label()
        ));
        options.config = f;
    }
    options
}

/// A query as the refinement sees it: its features at the refinement size and the camera at
/// that size.
#[derive(Clone, Debug)]
pub struct QueryFeatures {
    pub name: String,
    pub features: Features,
    pub camera: PinholeCamera,
}

/// Refinement of queries against a scene's map: the map images' features computed on demand
/// and kept (per depth source) for the next pass. The queries are the scene's test frames
/// ([`Refiner::new`], [`Refiner::refine`]) or images given in memory ([`Refiner::for_map`],
/// [`Refiner::query_features`], [`Refiner::refine_queries`]: the [`crate::localizer`]'s way).
pub struct Refiner {
    pub options: RefineOptions,
    /// Test frames in the scene's order, with features and camera at the refinement size
    /// (empty for [`Refiner::for_map`]).
    queries: Vec<QueryFeatures>,
    query_features_secs: f64,
    /// The map images' features, by index into the training split: computed on demand, shared
    /// by the threads that refine at once (the lock is held only to look up and insert).
    map: std::sync::Mutex<Vec<Option<std::sync::Arc<MapFeatures>>>>,
    /// `options.depth`, read.
    source: MapSource,
    extractor: Extractor,
    /// With [`Refiner::keep_map_features`]: each map image's features before lifting, kept
    /// across [`Refiner::set_depth`] (the extraction does not depend on the depth).
    raw: Option<std::sync::Mutex<RawMapFeatures>>,
}

/// Map images' features before lifting, by index into the training split.
type RawMapFeatures = Vec<Option<std::sync::Arc<(Features, PinholeCamera)>>>;

impl Refiner {
    /// Loads the scene's test frames and computes their features.
    pub fn new(scene: &Scene, options: RefineOptions, progress: &dyn Progress) -> Result<Self> {
        let test: Vec<&Frame> = scene.split(Split::Test).collect();
        let mut r = Self::for_map(options, progress)?;
        let cfg = &r.options.config;
        progress.start(
            &format!("refinement: query features ({})", cfg.detector.label()),
            test.len() as u64,
        );
        let t0 = Instant::now();
        let feats = r
            .extractor
            .features_of(&test, cfg.short_side, cfg.max_features, progress)?;
        progress.finish();
        r.queries = test
            .iter()
            .zip(feats)
            .map(|(f, (features, camera))| QueryFeatures {
                name: f.name.clone(),
                features,
                camera,
            })
            .collect();
        r.query_features_secs = t0.elapsed().as_secs_f64();
        Ok(r)
    }

    /// A refiner of the map alone (the learned features' fallback resolved, the map depth
    /// read); queries come to [`Refiner::refine_queries`].
    pub fn for_map(options: RefineOptions, progress: &dyn Progress) -> Result<Self> {
        let options = resolve_features(options, progress);
        let extractor = {
            let cfg = &options.config;
            Extractor::new(
                cfg.detector,
                options.weights.as_deref(),
                cfg.xfeat_short_side,
            )?
        };
        let mut r = Self {
            options: options.clone(),
            queries: Vec::new(),
            query_features_secs: 0.0,
            map: std::sync::Mutex::new(Vec::new()),
            source: MapSource::Dataset,
            extractor,
            raw: None,
        };
        r.set_depth(options.depth)?;
        Ok(r)
    }

    /// The map features' table, locked (a poisoned lock's table is still whole: entries are
    /// only ever inserted complete).
    fn map_features(&self) -> std::sync::MutexGuard<'_, Vec<Option<std::sync::Arc<MapFeatures>>>> {
        self.map
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Whether [`Refiner::query_features`] may run on several queries at once (kornia's
    /// detectors; a network uses every core itself).
    pub fn parallel_queries(&self) -> bool {
        self.extractor.parallel()
    }

    /// The features of a query image (any size; `camera` its intrinsics at that size) at the
    /// refinement size, as [`Refiner::new`] computes them for a test frame read from its file.
    pub fn query_features(
        &self,
        name: &str,
        rgb: &RgbImage,
        camera: &PinholeCamera,
    ) -> Result<QueryFeatures> {
        let cfg = &self.options.config;
        let (small, camera) = resize_for_refinement(rgb, camera, cfg.short_side);
        let features = self
            .extractor
            .extract(&small, cfg.max_features)
            .map_err(|e| crate::PipelineError::invalid(format!("{name}: {e}")))?;
        Ok(QueryFeatures {
            name: name.to_string(),
            features,
            camera,
        })
    }

    /// Keep each map image's features before lifting, so that another depth
    /// ([`Refiner::set_depth`]) lifts them again instead of extracting them again (the demo's
    /// refinement rows with the dataset's and the fused depth). About 0.4 MB an image with
    /// XFeat's 1,500 keypoints.
    pub fn keep_map_features(&mut self) {
        if self.raw.is_none() {
            self.raw = Some(std::sync::Mutex::new(Vec::new()));
        }
    }

    /// Another depth source for the map (the map features are lifted again on demand; extracted
    /// again unless [`Refiner::keep_map_features`]).
    pub fn set_depth(&mut self, depth: MapDepth) -> Result<()> {
        self.source = MapSource::read(&depth)?;
        self.options.depth = depth;
        self.map_features().clear();
        Ok(())
    }

    /// Refines `loc` (one per test frame, in the scene's order; their poses are the fallbacks)
    /// with each query's retrieved map images `lists` (indices into the training split, best
    /// first; the first `top_k` are used). Each query's [`Localized::refine`] says what happened.
    pub fn refine(
        &self,
        scene: &Scene,
        lists: &[Vec<usize>],
        loc: &mut [Localized],
        progress: &dyn Progress,
    ) -> Result<RefineTiming> {
        let mut timing = self.solve(scene, lists, loc, progress)?;
        self.retry(scene, loc, &mut timing, progress)?;
        Ok(timing)
    }

    /// Rounds 1 and 2 of [`Refiner::refine`] alone (no retry from the rows' poses): a solve
    /// that rows with the same NN lists share, each then retried from its own poses with
    /// [`Refiner::retry`] (the rounds never read the fallback pose; the retry does).
    pub fn solve(
        &self,
        scene: &Scene,
        lists: &[Vec<usize>],
        loc: &mut [Localized],
        progress: &dyn Progress,
    ) -> Result<RefineTiming> {
        let mut timing = self.solve_queries(scene, &self.queries, lists, loc, progress)?;
        timing.query_features_secs += self.query_features_secs;
        Ok(timing)
    }

    /// The retry of [`Refiner::refine`] on answers that [`Refiner::solve`] gave (one per test
    /// frame, in the scene's order): see [`Refiner::retry_from_poses`].
    pub fn retry(
        &self,
        scene: &Scene,
        loc: &mut [Localized],
        timing: &mut RefineTiming,
        progress: &dyn Progress,
    ) -> Result<()> {
        self.retry_from_poses(scene, &self.queries, loc, timing, progress)
    }

    /// Refines `loc` (one per query of `queries`, in order; their poses are the fallbacks)
    /// with each query's retrieved map images `lists` (indices into the training split of
    /// `scene`, the map this refiner's depth belongs to): rounds 1 and 2, then the retry from
    /// each answer still at its fallback's own pose ([`Refiner::retry_from_poses`]). The query
    /// features' time is the caller's (not in the timing returned).
    pub fn refine_queries(
        &self,
        scene: &Scene,
        queries: &[QueryFeatures],
        lists: &[Vec<usize>],
        loc: &mut [Localized],
        progress: &dyn Progress,
    ) -> Result<RefineTiming> {
        let mut timing = self.solve_queries(scene, queries, lists, loc, progress)?;
        self.retry_from_poses(scene, queries, loc, &mut timing, progress)?;
        Ok(timing)
    }

    /// Round 3 (beyond the paper; issue 35), where `config.retry_from_pose`: each answer of
    /// `loc` (one per query of `queries`) that rounds 1 and 2 left at its fallback is matched
    /// again with the `top_k` map images nearest its own pose
    /// ([`reloc_refine::pose_neighbours`]: a model row's regressed pose, a retrieval row's NN),
    /// unguided (the pose is not trusted), and round 2 follows from there; where its NN's pose
    /// (`Localized::nn`, a map frame) differs, from that too, and the refined answer with more
    /// inliers is kept. So a model row refines every query its NN's row refines. Refined, that
    /// answer replaces the fallback; otherwise the fallback stays and its reason says what the
    /// retry found. Answers already refined are never touched. Counts and times go into
    /// `timing`.
    pub fn retry_from_poses(
        &self,
        scene: &Scene,
        queries: &[QueryFeatures],
        loc: &mut [Localized],
        timing: &mut RefineTiming,
        progress: &dyn Progress,
    ) -> Result<()> {
        let cfg = &self.options.config;
        if !cfg.retry_from_pose {
            return Ok(());
        }
        if loc.len() != queries.len() {
            bail!(
                "refinement: {} localised queries for {} queries",
                loc.len(),
                queries.len()
            );
        }
        let t_wall = Instant::now();
        let open: Vec<usize> = loc
            .iter()
            .enumerate()
            .filter(|(_, l)| l.refine.as_ref().is_some_and(|r| !r.refined))
            .map(|(i, _)| i)
            .collect();
        if open.is_empty() {
            return Ok(());
        }
        let map_frames: Vec<&Frame> = scene.split(Split::Train).collect();
        let map_poses: Vec<reloc_geometry::Pose> = map_frames.iter().map(|f| f.pose).collect();
        let candidates = retry_starts(&map_frames, loc, &open);
        let k = cfg.top_k.max(1);
        let lists: Vec<Vec<usize>> = candidates
            .iter()
            .map(|(_, from)| {
                reloc_refine::pose_neighbours(from, &map_poses, k, cfg.pose_max_rotation_deg)
            })
            .collect();
        let retry_queries: Vec<QueryFeatures> = candidates
            .iter()
            .map(|&(o, _)| queries[open[o]].clone())
            .collect();
        let mut again: Vec<Localized> = candidates
            .iter()
            .map(|&(o, _)| loc[open[o]].clone())
            .collect();
        let t = self.solve_queries(scene, &retry_queries, &lists, &mut again, progress)?;
        timing.map_images += t.map_images;
        timing.map_features_secs += t.map_features_secs;
        timing.matching_secs += t.matching_secs;
        timing.pnp_secs += t.pnp_secs;
        timing.refinement_secs += t.refinement_secs;
        timing.retried += open.len();
        let (best, spent) = best_retries(&candidates, again, open.len())?;
        for ((&i, retry), spent) in open.iter().zip(best).zip(spent) {
            let (Some(before), Some(retry)) = (loc[i].refine.take(), retry) else {
                bail!(
                    "refinement: query {} lost its refinement record",
                    loc[i].name
                );
            };
            let (m, p, l) = (
                before.matching_secs + spent.0,
                before.pnp_secs + spent.1,
                before.refinement_secs + spent.2,
            );
            let mut kept = if retry.refined {
                timing.refined += 1;
                timing.fallback = timing.fallback.saturating_sub(1);
                timing.retry_refined += 1;
                loc[i].pose = retry.pose;
                retry
            } else {
                reloc_refine::Refinement {
                    reason: before.reason.map(|why| {
                        format!(
                            "{why}; from the row's own pose (and its NN's): {}",
                            retry.reason.as_deref().unwrap_or("not refined")
                        )
                    }),
                    ..before
                }
            };
            (kept.matching_secs, kept.pnp_secs, kept.refinement_secs) = (m, p, l);
            loc[i].refine = Some(kept);
        }
        timing.wall_secs += t_wall.elapsed().as_secs_f64();
        Ok(())
    }

    /// Rounds 1 and 2 of [`Refiner::refine_queries`] (no retry from the answers' poses).
    fn solve_queries(
        &self,
        scene: &Scene,
        queries: &[QueryFeatures],
        lists: &[Vec<usize>],
        loc: &mut [Localized],
        progress: &dyn Progress,
    ) -> Result<RefineTiming> {
        let t_wall = Instant::now();
        let cfg = self.options.config.clone();
        let k = cfg.top_k.max(1);
        if loc.len() != queries.len() || lists.len() != queries.len() {
            bail!(
                "refinement: {} localised queries and {} NN lists for {} queries",
                loc.len(),
                lists.len(),
                queries.len()
            );
        }
        let map_frames: Vec<&Frame> = scene.split(Split::Train).collect();
        let mut timing = RefineTiming {
            features: self.options.config.detector.label().to_string(),
            queries: loc.len(),
            ..Default::default()
        };
        // Round 1: the retrieved map images.
        let first: Vec<Vec<usize>> = lists
            .iter()
            .map(|l| l.iter().take(k).copied().collect())
            .collect();
        let fallbacks: Vec<reloc_geometry::Pose> = loc.iter().map(|l| l.pose).collect();
        let mut results = self.round(
            &map_frames,
            queries,
            &first,
            &fallbacks,
            &vec![None; fallbacks.len()],
            0,
            &mut timing,
            progress,
        )?;
        // Round 2: the map images nearest each refined pose, and nearest each near miss
        // ([`reloc_refine::second_round`]).
        if cfg.rounds >= 2 {
            let map_poses: Vec<reloc_geometry::Pose> = map_frames.iter().map(|f| f.pose).collect();
            let plan: Vec<Option<reloc_refine::SecondRound>> = results
                .iter()
                .map(|r| reloc_refine::second_round(r, &cfg))
                .collect();
            let second: Vec<Vec<usize>> = plan
                .iter()
                .map(|p| match p {
                    Some(p) => reloc_refine::pose_neighbours(
                        &p.from,
                        &map_poses,
                        k,
                        cfg.pose_max_rotation_deg,
                    ),
                    None => Vec::new(),
                })
                .collect();
            let guides: Vec<Option<reloc_geometry::Pose>> = plan
                .iter()
                .map(|p| p.filter(|p| p.guided).map(|p| p.from))
                .collect();
            // Round 2's own fallbacks are never kept (round 1's answer stays unless round 2
            // refines).
            let starts: Vec<reloc_geometry::Pose> = results.iter().map(|r| r.pose).collect();
            let again = self.round(
                &map_frames,
                queries,
                &second,
                &starts,
                &guides,
                1,
                &mut timing,
                progress,
            )?;
            results = results
                .into_iter()
                .zip(again)
                .zip(&plan)
                .map(|((r, a), p)| reloc_refine::merge_rounds(r, a, p.as_ref()))
                .collect();
        }
        for ((l, r), q) in loc.iter_mut().zip(results).zip(queries) {
            if l.name != q.name {
                bail!(
                    "refinement: localised query {} where query {} was expected",
                    l.name,
                    q.name
                );
            }
            timing.matching_secs += r.matching_secs;
            timing.pnp_secs += r.pnp_secs;
            timing.refinement_secs += r.refinement_secs;
            if r.refined {
                timing.refined += 1;
            } else {
                timing.fallback += 1;
            }
            l.pose = r.pose;
            l.refine = Some(r);
        }
        timing.wall_secs = t_wall.elapsed().as_secs_f64();
        Ok(timing)
    }
}

impl Refiner {
    /// The map images' features of `wanted` (indices into the training split `map_frames`)
    /// computed where not ready yet (their time into `timing`), and the table after.
    fn ensure_map_features(
        &self,
        map_frames: &[&Frame],
        wanted: impl Iterator<Item = usize>,
        timing: &mut RefineTiming,
        progress: &dyn Progress,
    ) -> Result<Vec<Option<std::sync::Arc<MapFeatures>>>> {
        use rayon::prelude::*;
        let cfg = &self.options.config;
        let mut needed: Vec<usize> = {
            let mut map = self.map_features();
            if map.len() != map_frames.len() {
                *map = vec![None; map_frames.len()];
            }
            wanted
                .filter(|&j| j < map_frames.len() && map.get(j).is_some_and(Option::is_none))
                .collect()
        };
        needed.sort_unstable();
        needed.dedup();
        let t0 = Instant::now();
        progress.start(
            &format!(
                "refinement: map features ({})",
                self.options.depth.describe()
            ),
            needed.len() as u64,
        );
        let source = &self.source;
        // Features kept from another depth's pass: lifted, not extracted again.
        let kept: Vec<Option<std::sync::Arc<(Features, PinholeCamera)>>> = match &self.raw {
            Some(raw) => {
                let raw = raw
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                needed
                    .iter()
                    .map(|&j| raw.get(j).cloned().flatten())
                    .collect()
            }
            None => vec![None; needed.len()],
        };
        let to_extract: Vec<&Frame> = needed
            .iter()
            .zip(&kept)
            .filter(|(_, k)| k.is_none())
            .map(|(&j, _)| map_frames[j])
            .collect();
        let mut extracted = self
            .extractor
            .features_of(&to_extract, cfg.short_side, cfg.max_features, progress)?
            .into_iter();
        let mut feats: Vec<(Features, PinholeCamera)> = Vec::with_capacity(needed.len());
        for k in &kept {
            match k {
                Some(k) => {
                    feats.push((**k).clone());
                    progress.inc();
                }
                None => {
                    let Some(f) = extracted.next() else {
                        bail!("refinement: fewer map features than map images");
                    };
                    feats.push(f);
                }
            }
        }
        if let Some(raw) = &self.raw {
            let mut raw = raw
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if raw.len() != map_frames.len() {
                *raw = vec![None; map_frames.len()];
            }
            for (&j, f) in needed.iter().zip(&feats) {
                if let Some(slot @ None) = raw.get_mut(j) {
                    *slot = Some(std::sync::Arc::new(f.clone()));
                }
            }
        }
        let frames: Vec<&Frame> = needed.iter().map(|&j| map_frames[j]).collect();
        let made: Vec<(usize, MapFeatures)> = needed
            .par_iter()
            .zip(frames.par_iter())
            .zip(feats.into_par_iter())
            .map(|((&j, f), (all, camera))| Ok((j, source.lift(f, all, &camera, cfg)?)))
            .collect::<Result<_>>()?;
        progress.finish();
        timing.map_images += made.len();
        // A thread refining at once may have made some of them too: the first kept.
        let map = {
            let mut map = self.map_features();
            for (j, m) in made {
                if let Some(slot @ None) = map.get_mut(j) {
                    *slot = Some(std::sync::Arc::new(m));
                }
            }
            map.clone()
        };
        timing.map_features_secs += t0.elapsed().as_secs_f64();
        Ok(map)
    }

    /// Computes the features of every map image of `scene` (the training split) now, so that
    /// no query waits for them (a server's warm-up); what it took.
    pub fn prepare_map(&self, scene: &Scene, progress: &dyn Progress) -> Result<RefineTiming> {
        let map_frames: Vec<&Frame> = scene.split(Split::Train).collect();
        let mut timing = RefineTiming {
            features: self.options.config.detector.label().to_string(),
            ..Default::default()
        };
        self.ensure_map_features(&map_frames, 0..map_frames.len(), &mut timing, progress)?;
        Ok(timing)
    }

    /// One round: every query against its map images `lists` (an empty list gives a fallback
    /// without a solve), with `fallbacks` as the poses kept, matches guided by `guides` where
    /// given (one per query); map features computed for the
    /// images not ready yet (their time into `timing`).
    #[allow(clippy::too_many_arguments)]
    fn round(
        &self,
        map_frames: &[&Frame],
        queries: &[QueryFeatures],
        lists: &[Vec<usize>],
        fallbacks: &[reloc_geometry::Pose],
        guides: &[Option<reloc_geometry::Pose>],
        round: u64,
        timing: &mut RefineTiming,
        progress: &dyn Progress,
    ) -> Result<Vec<reloc_refine::Refinement>> {
        use rayon::prelude::*;
        let cfg = self.options.config.clone();
        let map = self.ensure_map_features(
            map_frames,
            lists.iter().flatten().copied(),
            timing,
            progress,
        )?;
        progress.start(
            &format!("refinement: PnP, round {}", round + 1),
            lists.len() as u64,
        );
        let matcher = self.extractor.matcher();
        let results: Vec<reloc_refine::Refinement> = queries
            .par_iter()
            .zip(lists.par_iter())
            .zip(fallbacks.par_iter())
            .enumerate()
            .map(|(qi, ((q, list), fallback))| {
                let maps: Vec<&MapFeatures> = list
                    .iter()
                    .filter_map(|&j| map.get(j).and_then(|m| m.as_deref()))
                    .collect();
                let r = reloc_refine::refine_query_guided(
                    &q.features,
                    &q.camera,
                    &maps,
                    *fallback,
                    guides.get(qi).and_then(Option::as_ref),
                    matcher,
                    &cfg,
                    query_stream(&q.features, round),
                );
                progress.inc();
                r
            })
            .collect();
        progress.finish();
        Ok(results)
    }
}

/// Where `reloc localize --refine pnp` finds the map depth without `--refine-depth`: the
/// dataset's own when every training frame has it, else a `depth/` folder written by `reloc
/// depth` beside the dataset, else an error that says what to pass.
pub fn default_map_depth(scene: &Scene, dataset: &Path) -> Result<MapDepth> {
    if scene.train_frames_have_depth() {
        return Ok(MapDepth::Dataset);
    }
    for dir in [dataset.join("depth"), dataset.join("../depth")] {
        if dir.join(reloc_data::depth_set::MANIFEST).is_file() {
            return Ok(MapDepth::Fused(dir));
        }
    }
    bail!(
        "the map frames of {} have no depth of their own: pass the fused depth of `reloc depth` with --refine-depth DIR",
        dataset.display()
    )
}

/// What a caller asks of the refinement (`reloc localize --refine pnp`'s flags, the Python
/// `Localizer`'s arguments), turned into [`RefineOptions`] for a map by [`RefineRequest::options`].
#[derive(Clone, Debug, Default)]
pub struct RefineRequest {
    /// `indoor` or `outdoor` (default: detected from the training poses).
    pub preset: Option<reloc_synth::ScenePreset>,
    /// A `RefineConfig` file laid over the preset ([`read_config`]).
    pub config_file: Option<PathBuf>,
    /// Local features by name (`sift`, `orb`, `xfeat`, `xfeat-lighterglue`): used or an error,
    /// never a fallback.
    pub features: Option<String>,
    /// Map images matched per query (default: the preset's).
    pub top_k: Option<usize>,
    pub seed: u64,
    /// A fused depth folder of `reloc depth` (default: [`default_map_depth`]).
    pub depth: Option<PathBuf>,
    /// An SfM model's points instead of depth.
    pub points: Option<crate::options::SparseSource>,
    /// The weights of learned features.
    pub weights: Option<PathBuf>,
}

impl RefineRequest {
    /// The options for the map `scene` (read from `dataset`): the preset (given or detected), a
    /// config file on top, the features, `top_k`, and where the map depth is.
    pub fn options(&self, scene: &Scene, dataset: &Path) -> Result<RefineOptions> {
        let mut config = config_for(scene, self.preset)?;
        if let Some(path) = &self.config_file {
            config = read_config(path, &config)?;
        }
        if let Some(name) = &self.features {
            let Some(d) = Detector::parse(name) else {
                bail!(
                    "unknown refinement features `{name}` (one of {})",
                    Detector::NAMES.join(", ")
                );
            };
            // Features asked for by name are used or the command fails: no fallback.
            config.detector = d;
            config.fallback_detector = None;
        }
        if let Some(k) = self.top_k {
            crate::error::ensure!(k >= 1, "the refinement's top-k must be at least 1, not {k}");
            config.top_k = k;
        }
        config.seed = self.seed;
        let depth = match (&self.depth, &self.points) {
            (_, Some(spec)) => MapDepth::Points(spec.clone()),
            (Some(dir), None) => MapDepth::Fused(dir.clone()),
            (None, None) => default_map_depth(scene, dataset)?,
        };
        Ok(RefineOptions {
            config,
            depth,
            weights: self.weights.clone(),
        })
    }
}

/// The refinement preset of a scene: `preset` where given, else the one synthesis detects from
/// the training poses (the indoor/outdoor rule of [`reloc_synth::ScenePreset::detect`]).
pub fn config_for(scene: &Scene, preset: Option<reloc_synth::ScenePreset>) -> Result<RefineConfig> {
    let preset = match preset {
        Some(p) => p,
        None => {
            let poses: Vec<reloc_geometry::Pose> =
                scene.split(Split::Train).map(|f| f.pose).collect();
            let up = reloc_geometry::estimate_up(&poses)?.up_world;
            reloc_synth::ScenePreset::detect(&poses, &up)
        }
    };
    Ok(match preset {
        reloc_synth::ScenePreset::Indoor => RefineConfig::indoor(),
        reloc_synth::ScenePreset::Outdoor => RefineConfig::outdoor(),
    })
}

/// A [`RefineConfig`] from a TOML or JSON file (by extension; `.json` is JSON), laid over
/// `base`: the fields the file gives replace `base`'s, the others are kept; an unknown field is
/// an error naming the file.
pub fn read_config(path: &Path, base: &RefineConfig) -> Result<RefineConfig> {
    let text = crate::error::fs::read_to_string(path)?;
    let format_error = |message: String| crate::PipelineError::Format {
        path: path.to_path_buf(),
        message,
    };
    let given: serde_json::Value = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(|e| format_error(e.to_string()))?
    } else {
        let t: toml::Value = toml::from_str(&text).map_err(|e| format_error(e.to_string()))?;
        serde_json::to_value(t).map_err(|e| format_error(e.to_string()))?
    };
    let serde_json::Value::Object(given) = given else {
        return Err(format_error(
            "expected a table of refinement settings".into(),
        ));
    };
    let mut merged = serde_json::to_value(base).map_err(|e| format_error(e.to_string()))?;
    if let serde_json::Value::Object(m) = &mut merged {
        m.extend(given);
    }
    serde_json::from_value(merged).map_err(|e| format_error(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_file_is_laid_over_the_preset() {
        let dir = tempfile::tempdir().unwrap();
        let toml_path = dir.path().join("r.toml");
        std::fs::write(&toml_path, "top_k = 5\nmin_inliers = 40\n").unwrap();
        let c = read_config(&toml_path, &RefineConfig::outdoor()).unwrap();
        assert_eq!(c.top_k, 5);
        assert_eq!(c.min_inliers, 40);
        // Not given: the outdoor preset's, not the default's.
        assert_eq!(c.max_features, RefineConfig::outdoor().max_features);
        let json_path = dir.path().join("r.json");
        std::fs::write(&json_path, r#"{"ratio": 0.7}"#).unwrap();
        assert_eq!(
            read_config(&json_path, &RefineConfig::indoor())
                .unwrap()
                .ratio,
            0.7
        );
        std::fs::write(&json_path, r#"{"ration": 0.7}"#).unwrap();
        let err = read_config(&json_path, &RefineConfig::indoor())
            .unwrap_err()
            .to_string();
        assert!(err.contains("r.json") && err.contains("ration"), "{err}");
    }
}
