//! Localisation of query images (paper Sec. 3.3): top-1 retrieval neighbour among the map
//! images, relative pose from the model, absolute pose `R = R_NN R_relᵀ, t = t_NN + t_rel`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::RgbImage;
use reloc_geometry::Pose;
use reloc_retrieval::WeightFree;
use reloc_train::{predict_relative, predict_relative_pooled, Predictor, Take};
use serde::{Deserialize, Serialize};

use crate::error::{bail, ensure, fs, Result};
use crate::options::Retrieval;

pub use crate::answer::{pose_entries, predictions_json, Localized};

/// Throughput split as in the supplementary's speed analysis.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Throughput {
    pub queries: usize,
    #[serde(with = "reloc_geometry::json_f64")]
    pub retrieval_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub regression_secs: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub retrieval_images_per_sec: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub regression_images_per_sec: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub total_images_per_sec: f64,
    /// The geometric refinement's share (`None`: not refined). Not in the totals above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<crate::refine::RefineTiming>,
}

impl Throughput {
    /// Adds another batch's times and counts (the rates recomputed over both).
    pub fn merge(&mut self, other: &Throughput) {
        self.queries += other.queries;
        self.retrieval_secs += other.retrieval_secs;
        self.regression_secs += other.regression_secs;
        let n = self.queries as f64;
        self.retrieval_images_per_sec = n / self.retrieval_secs.max(1e-9);
        self.regression_images_per_sec = if self.regression_secs > 0.0 {
            n / self.regression_secs
        } else {
            f64::NAN
        };
        self.total_images_per_sec = n / (self.retrieval_secs + self.regression_secs).max(1e-9);
        self.refine = match (self.refine.take(), &other.refine) {
            (Some(mut a), Some(b)) => {
                a.merge(b);
                Some(a)
            }
            (a, b) => a.or_else(|| b.clone()),
        };
    }

    /// Adds retrieval time spent elsewhere (NN lists computed once for several rows).
    pub fn add_retrieval_secs(&mut self, secs: f64) {
        self.retrieval_secs += secs;
        let n = self.queries as f64;
        self.retrieval_images_per_sec = n / self.retrieval_secs.max(1e-9);
        self.total_images_per_sec = n / (self.retrieval_secs + self.regression_secs).max(1e-9);
    }
}

/// A map (database) image: name, image at the working resolution, pose, and — where a model
/// reads it (the correspondence head) — its metric depth and camera at that resolution.
pub struct MapImage {
    pub name: String,
    pub rgb: RgbImage,
    pub pose: Pose,
    pub depth: Option<(reloc_geometry::DepthMap, reloc_geometry::PinholeCamera)>,
}

/// How the NN of each query is chosen.
#[derive(Clone, Copy)]
pub enum NnChoice<'a> {
    /// Top-1 retrieval by a weight-free descriptor (colour histogram or thumbnail).
    WeightFree(WeightFree),
    /// A random map image (supplementary Table 5), seeded.
    Random(u64),
    /// Top-1 by GeM descriptors of the predictor's trained backbone (the default when a model
    /// is given and no other retrieval weights are).
    Gem,
    /// Top-1 by GeM descriptors of an off-the-shelf network (the paper's retrieval: GeM on a
    /// ResNet-50 from user weights).
    Network(&'a reloc_train::GemNetwork),
    /// Diagnostic, not a method: the map image a perfect retrieval would return, chosen from the
    /// queries' ground-truth poses by the rule that picks synthesis sources (the nearest camera
    /// centre among map images within `max_rotation_deg` of the query's rotation; the map image
    /// of least rotation error when none is). It separates retrieval errors from regression
    /// errors.
    Oracle {
        query_poses: &'a [Pose],
        max_rotation_deg: f64,
    },
    /// NN lists computed before (one list of map indices per query, best first), e.g. by
    /// [`neighbours`] once for several models.
    Given(&'a [Vec<usize>]),
}

/// The oracle NN of one query (see [`NnChoice::Oracle`]): the first synthesis source of the
/// query's pose ([`reloc_synth::select_sources`] with `max_rotation_deg`), else the map image of
/// least rotation error.
pub fn oracle_nn(query: &Pose, map: &[Pose], max_rotation_deg: f64) -> usize {
    use reloc_geometry::rotation_error_deg;
    let rule = reloc_synth::SynthConfig {
        source_max_rotation_deg: max_rotation_deg,
        max_sources: 1,
        ..reloc_synth::SynthConfig::default()
    };
    let within = reloc_synth::select_sources(query, map, &rule)
        .first()
        .copied();
    within
        .or_else(|| {
            map.iter()
                .enumerate()
                .min_by(|a, b| {
                    rotation_error_deg(a.1, query).total_cmp(&rotation_error_deg(b.1, query))
                })
                .map(|x| x.0)
        })
        .unwrap_or(0)
}

/// Frozen-backbone features of queries and map images, kept across the models that share the
/// backbone ([`Predictor::frozen_key`]): the demo localises the same queries with several heads
/// on one ImageNet backbone, and each image's features are computed once. Valid for one
/// `(map, queries)` pair (indices are the key; the sizes are checked).
#[derive(Default)]
pub struct FeatureMemo {
    key: Option<String>,
    dims: [usize; 3],
    queries: std::collections::HashMap<usize, Vec<f32>>,
    map: std::collections::HashMap<usize, Vec<f32>>,
}

impl FeatureMemo {
    /// Makes sure the features of `q_idx` queries and `m_idx` map images are here (computed by
    /// `p`'s model, which has the frozen key `key`).
    fn fill(
        &mut self,
        p: &Predictor,
        key: &str,
        queries: &[(String, RgbImage)],
        q_idx: &[usize],
        views: &[MapImage],
        m_idx: &[usize],
    ) -> Result<()> {
        // Rows with the NN's cell geometry are another memo than rows without it.
        let key = format!(
            "{key}|{}|{}|geometry {}",
            queries.len(),
            views.len(),
            p.model.needs_nn_geometry()
        );
        if self.key.as_deref() != Some(key.as_str()) {
            *self = Self {
                key: Some(key),
                ..Self::default()
            };
        }
        let geometry = p.model.needs_nn_geometry();
        // The correspondence head reads an NN's depth from its row; a query's is never read.
        let query_geometry = |_: usize, _: [usize; 2]| -> Result<Option<Vec<f32>>> { Ok(None) };
        let map_geometry = |j: usize, grid: [usize; 2]| -> Result<Option<Vec<f32>>> {
            let v = &views[j];
            let (depth, camera) = v
                .depth
                .as_ref()
                .ok_or_else(|| crate::PipelineError::invalid(no_map_depth(&v.name)))?;
            Ok(Some(reloc_train::cells::cell_geometry(depth, camera, grid)))
        };
        memo_missing(
            p,
            q_idx,
            |i| &queries[i].1,
            geometry.then_some(&query_geometry as &GeometryOf),
            &mut self.queries,
            &mut self.dims,
        )?;
        memo_missing(
            p,
            m_idx,
            |j| &views[j].rgb,
            geometry.then_some(&map_geometry as &GeometryOf),
            &mut self.map,
            &mut self.dims,
        )
    }
}

/// The error of a map image without the depth a correspondence head reads.
fn no_map_depth(name: &str) -> String {
    format!("map image {name} has no depth, which the model's correspondence head reads: give the map's depth (`--depth`, the output of `reloc depth`) or a dataset with depth")
}

/// The cell geometry of image `i` on a grid (`None`: zeros), or why it cannot be had.
type GeometryOf<'a> = dyn Fn(usize, [usize; 2]) -> Result<Option<Vec<f32>>> + 'a;

/// Computes the features of the images in `idx` that `memo` lacks (with their cell geometry
/// appended when `geometry` is given).
fn memo_missing<'a>(
    p: &Predictor,
    idx: &[usize],
    image: impl Fn(usize) -> &'a RgbImage,
    geometry: Option<&GeometryOf>,
    memo: &mut std::collections::HashMap<usize, Vec<f32>>,
    dims: &mut [usize; 3],
) -> Result<()> {
    let mut missing: Vec<usize> = idx
        .iter()
        .copied()
        .filter(|i| !memo.contains_key(i))
        .collect();
    missing.sort_unstable();
    missing.dedup();
    if missing.is_empty() {
        return Ok(());
    }
    let images: Vec<&RgbImage> = missing.iter().map(|&i| image(i)).collect();
    let mut store =
        reloc_train::cached::pooled_features(&p.model, &images, p.width, p.height, &p.device);
    if let Some(geometry) = geometry {
        let [_, gh, gw] = store.dims;
        let rows: Vec<Option<Vec<f32>>> = missing
            .iter()
            .map(|&i| geometry(i, [gh, gw]))
            .collect::<Result<_>>()?;
        store = store.with_geometry(|k, _| rows[k].clone());
    }
    *dims = store.dims;
    for (k, &i) in missing.iter().enumerate() {
        memo.insert(i, store.row(k).to_vec());
    }
    Ok(())
}

/// Localise `queries` (images at the map's working resolution) against the map `views`.
/// Without a predictor the answer is the NN's pose (the retrieval-only baseline).
///
/// `top_k` (beyond the paper; 1 = the paper): the relative pose is predicted against each of the
/// query's `top_k` retrieved map images and the `top_k` absolute estimates are fused by
/// [`reloc_geometry::stats::fuse_poses`] (translation medoid → inliers within twice the median
/// distance → their mean centre and chordal-mean rotation). Random and oracle NNs give one
/// neighbour.
pub fn localize(
    views: &[MapImage],
    queries: &[(String, RgbImage)],
    predictor: Option<&Predictor>,
    choice: NnChoice,
    top_k: usize,
    take: Take,
) -> Result<(Vec<Localized>, Throughput)> {
    localize_with(
        views,
        queries,
        predictor,
        choice,
        top_k,
        take,
        &mut FeatureMemo::default(),
    )
}

/// [`localize`] keeping frozen-backbone features in `memo` for the next model with the same
/// backbone (pass the same memo, map and queries).
pub fn localize_with(
    views: &[MapImage],
    queries: &[(String, RgbImage)],
    predictor: Option<&Predictor>,
    choice: NnChoice,
    top_k: usize,
    take: Take,
    memo: &mut FeatureMemo,
) -> Result<(Vec<Localized>, Throughput)> {
    let k = top_k.max(1);
    let t0 = Instant::now();
    let Some(nn) = neighbours(views, queries, predictor, choice, k)? else {
        bail!(
            "GeM retrieval on the trained backbone needs a model; without one use a weight-free, oracle or network retrieval"
        );
    };
    let retrieval_secs = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    // Every (query, neighbour) pair, flattened: the regression runs in batches over all of them.
    let pairs: Vec<(usize, usize)> = nn
        .iter()
        .enumerate()
        .flat_map(|(qi, list)| list.iter().map(move |&j| (qi, j)))
        .collect();
    let estimates: Vec<Pose> = match predictor {
        Some(p) => {
            // The correspondence head reads the NN's depth from the cached rows: always that
            // path (a model without a shared key gets a key of its own).
            let own_key = format!("unshared model at {:p}", p);
            let key = p
                .frozen_key
                .as_deref()
                .or(p.model.needs_nn_geometry().then_some(own_key.as_str()));
            let rel = match key {
                Some(key) => {
                    let q_idx: Vec<usize> = pairs.iter().map(|(qi, _)| *qi).collect();
                    let m_idx: Vec<usize> = pairs.iter().map(|(_, j)| *j).collect();
                    memo.fill(p, key, queries, &q_idx, views, &m_idx)?;
                    let qs: Vec<&[f32]> =
                        q_idx.iter().map(|i| memo.queries[i].as_slice()).collect();
                    let ns: Vec<&[f32]> = m_idx.iter().map(|j| memo.map[j].as_slice()).collect();
                    predict_relative_pooled(p, &qs, &ns, memo.dims, 16)
                }
                None => {
                    let qs: Vec<&RgbImage> = pairs.iter().map(|(qi, _)| &queries[*qi].1).collect();
                    let ns: Vec<&RgbImage> = pairs.iter().map(|(_, j)| &views[*j].rgb).collect();
                    predict_relative(p, &qs, &ns, 16)
                }
            };
            pairs
                .iter()
                .zip(&rel)
                .map(|((_, j), r)| p.compose(&views[*j].pose, r, take))
                .collect()
        }
        None => pairs.iter().map(|(_, j)| views[*j].pose).collect(),
    };
    let mut out = Vec::with_capacity(queries.len());
    let mut at = 0;
    for ((name, _), list) in queries.iter().zip(&nn) {
        let own = &estimates[at..at + list.len()];
        at += list.len();
        let pose = if predictor.is_some() {
            reloc_geometry::stats::fuse_poses(own).unwrap_or(own[0])
        } else {
            // Retrieval only: the top-1 neighbour's pose (fusing NN poses is another method).
            own[0]
        };
        out.push(Localized {
            name: name.clone(),
            nn: views[list[0]].name.clone(),
            pose,
            refine: None,
        });
    }
    let regression_secs = if predictor.is_some() {
        t1.elapsed().as_secs_f64()
    } else {
        0.0
    };
    let n = queries.len() as f64;
    let total = retrieval_secs + regression_secs;
    Ok((
        out,
        Throughput {
            queries: queries.len(),
            retrieval_secs,
            regression_secs,
            retrieval_images_per_sec: n / retrieval_secs.max(1e-9),
            regression_images_per_sec: if regression_secs > 0.0 {
                n / regression_secs
            } else {
                f64::NAN
            },
            total_images_per_sec: n / total.max(1e-9),
            refine: None,
        },
    ))
}

/// The NN lists (up to `k` map indices per query, best first) that `choice` gives; `None` for
/// [`NnChoice::Gem`] without a predictor; an error when a network's descriptors do not fit one
/// index.
pub fn neighbours(
    views: &[MapImage],
    queries: &[(String, RgbImage)],
    predictor: Option<&Predictor>,
    choice: NnChoice,
    k: usize,
) -> Result<Option<Vec<Vec<usize>>>> {
    use crate::localizer::Describer;
    use rayon::prelude::*;
    let map_imgs: Vec<&RgbImage> = views.iter().map(|v| &v.rgb).collect();
    let q_imgs: Vec<&RgbImage> = queries.iter().map(|(_, i)| i).collect();
    let by = |d: Describer| -> Result<Vec<Vec<usize>>> {
        let index = d.index(predictor, &map_imgs)?;
        d.lists(predictor, &index, &q_imgs, k)
    };
    Ok(Some(match choice {
        NnChoice::WeightFree(desc) => by(Describer::WeightFree(desc))?,
        NnChoice::Gem => match predictor {
            Some(_) => by(Describer::Trained)?,
            None => return Ok(None),
        },
        NnChoice::Network(net) => by(Describer::Network(net))?,
        NnChoice::Random(seed) => {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            queries
                .iter()
                .map(|_| vec![rng.gen_range(0..views.len().max(1))])
                .collect()
        }
        NnChoice::Oracle {
            query_poses,
            max_rotation_deg,
        } => {
            let map: Vec<Pose> = views.iter().map(|v| v.pose).collect();
            query_poses
                .par_iter()
                .map(|q| vec![oracle_nn(q, &map, max_rotation_deg)])
                .collect()
        }
        NnChoice::Given(lists) => lists
            .iter()
            .map(|l| l.iter().take(k).copied().collect())
            .collect(),
    }))
}

/// Options of `reloc localize` (the map is the dataset's training split, the queries its test
/// split).
#[derive(Clone, Debug)]
pub struct LocalizeOptions {
    /// A training output folder; without it the answer is the retrieved map image's pose (the
    /// retrieval-only baseline).
    pub model: Option<PathBuf>,
    /// Without a model: images are resized to this short side for retrieval.
    pub short_side: u32,
    /// A random map image as NN instead of retrieval (supplementary Table 5).
    pub random_nn: bool,
    pub retrieval: Retrieval,
    pub take: Take,
    /// For ImageNet / user-weights GeM: the network's input is the working size times this.
    pub gem_scale: f64,
    /// For [`Retrieval::Imagenet`]: the MobileNetV2 weights (default: searched).
    pub imagenet_weights: Option<PathBuf>,
    /// Off-the-shelf GeM retrieval (the paper's): torchvision ResNet weights of `gem_depth`.
    pub gem_weights: Option<PathBuf>,
    pub gem_depth: u32,
    /// Fuse the relative-pose estimates against the top K retrieved map images.
    pub top_k: usize,
    /// For [`Retrieval::Oracle`]: the largest rotation (°) between query and oracle NN.
    pub oracle_max_rotation_deg: f64,
    /// hloc retrieval pairs (`query db` per line, best first; NetVLAD's, AP-GeM's, a user's):
    /// each query's NN list, in place of `retrieval` ([`reloc_data::pairs`]).
    pub pairs: Option<PathBuf>,
    pub seed: u64,
    /// Geometric refinement of every answer (beyond the paper): PnP against the top-K
    /// retrieved map images with their metric depth.
    pub refine: Option<crate::refine::RefineOptions>,
    /// The map's depth for a model whose head reads the NN's (the correspondence head): a
    /// `reloc depth` output folder (its fused depth, what such a model was trained with);
    /// `None`: the dataset's own depth.
    pub map_depth: Option<PathBuf>,
}

impl Default for LocalizeOptions {
    fn default() -> Self {
        Self {
            model: None,
            short_side: 90,
            random_nn: false,
            retrieval: Retrieval::Gem,
            take: Take::Both,
            gem_scale: 2.0,
            imagenet_weights: None,
            gem_weights: None,
            gem_depth: 50,
            top_k: 1,
            oracle_max_rotation_deg: 30.0,
            pairs: None,
            seed: 0,
            refine: None,
            map_depth: None,
        }
    }
}

/// The retrieval when none is named: GeM on the trained backbone with a model; without one
/// GeM on the ImageNet MobileNetV2 when its weights are given or found where `reloc weights`
/// looks, else the colour histogram. With it, the sentence that says why (for a caller to print).
pub fn default_retrieval(
    has_model: bool,
    has_pairs: bool,
    imagenet_weights: Option<&Path>,
) -> (Retrieval, Option<String>) {
    if has_model {
        return (Retrieval::Gem, None);
    }
    if has_pairs {
        // The pairs give the NNs; no retrieval runs.
        return (Retrieval::Histogram, None);
    }
    if imagenet_weights.is_some() {
        return (Retrieval::Imagenet, None);
    }
    match reloc_model::weights::find("mobilenet_v2", None, &reloc_model::weights::process_env) {
        Ok(p) => (
            Retrieval::Imagenet,
            Some(format!(
                "retrieval: imagenet (no model; ImageNet MobileNetV2 found at {})",
                p.display()
            )),
        ),
        Err(_) => (
            Retrieval::Histogram,
            Some("retrieval: histogram (no model; no ImageNet MobileNetV2 found: `reloc weights fetch mobilenet_v2` for GeM on it)".into()),
        ),
    }
}

/// GeM retrieval on torchvision's ImageNet MobileNetV2 (`explicit` weights, else found as
/// `reloc_model::weights::find` says), fed at `width x height`.
pub fn imagenet_gem(
    explicit: Option<&Path>,
    width: u32,
    height: u32,
    device: &burn::tensor::Device,
) -> Result<reloc_train::GemNetwork> {
    let path =
        reloc_model::weights::find("mobilenet_v2", explicit, &reloc_model::weights::process_env)?;
    Ok(reloc_train::GemNetwork::load_on(
        &reloc_model::BackboneConfig::mobilenet_v2(),
        &path,
        3.0,
        width,
        height,
        device,
    )?)
}

/// Load the split of a dataset at a short side.
pub fn load_split(
    scene: &reloc_data::Scene,
    split: reloc_data::Split,
    short_side: u32,
) -> Result<Vec<MapImage>> {
    use rayon::prelude::*;
    let frames: Vec<_> = scene.split(split).collect();
    frames
        .par_iter()
        .map(|f| {
            let (rgb, _) = reloc_data::load_rgb_resized(&f.image_path, &f.camera, short_side)?;
            Ok(MapImage {
                name: f.name.clone(),
                rgb,
                pose: f.pose,
                depth: None,
            })
        })
        .collect()
}

/// Each map image's metric depth, resized to the image (nearest), with its camera: what a
/// model that reads the NN's depth needs ([`MapImage::depth`]). From `depth_dir` (a `reloc
/// depth` output) when given, else the dataset's own; an error names a frame without depth.
pub fn attach_depth(
    scene: &reloc_data::Scene,
    split: reloc_data::Split,
    map: &mut [MapImage],
    depth_dir: Option<&Path>,
) -> Result<()> {
    use rayon::prelude::*;
    let frames: Vec<_> = scene.split(split).collect();
    ensure!(frames.len() == map.len(), "the map and its frames differ");
    let set = depth_dir.map(reloc_data::depth_set::read).transpose()?;
    let by_name = set.as_ref().map(|s| s.by_name());
    map.par_iter_mut()
        .zip(frames.par_iter())
        .try_for_each(|(m, f)| -> Result<()> {
            let (w, h) = m.rgb.dimensions();
            let depth = match (depth_dir, &set, &by_name) {
                (Some(dir), Some(set), Some(by_name)) => {
                    let Some(d) = by_name.get(f.name.as_str()) else {
                        bail!(
                            "map image {} has no depth map in {} (`--depth`), which the model's correspondence head reads: pass the `reloc depth` output of this map",
                            f.name,
                            dir.display()
                        );
                    };
                    reloc_data::depth_set::load_map(dir, set, d)?
                }
                _ => {
                    ensure!(f.depth.is_some(), "{}", no_map_depth(&f.name));
                    reloc_data::load_frame_depth(f)?
                }
            };
            m.depth = Some((depth.resized_nearest(w, h), f.camera.resized(w, h)));
            Ok(())
        })
}

/// Localises the test split of `scene` against its training split (a [`crate::localizer::Localizer`]
/// of the map, the test images read in chunks) and writes the predictions into `out`:
/// `predictions.json` (reloc format), `predictions_hloc.txt`, `predictions_cambridge.txt`,
/// `predictions_kapture_trajectories.txt` and `throughput.json`.
pub fn run(
    scene: &reloc_data::Scene,
    args: &LocalizeOptions,
    out: &Path,
    device: &burn::tensor::Device,
    progress: &dyn crate::Progress,
) -> Result<(Vec<Localized>, Throughput)> {
    use rayon::prelude::*;
    let test: Vec<&reloc_data::Frame> = scene.split(reloc_data::Split::Test).collect();
    ensure!(
        scene.split(reloc_data::Split::Train).next().is_some() && !test.is_empty(),
        "the dataset needs training (map) and test (query) frames"
    );
    let localizer =
        crate::localizer::Localizer::new(scene.clone(), args.clone(), device, progress)?;
    let given = external_lists(scene, args, &test, &localizer.map_names())?;
    let mut loc = Vec::with_capacity(test.len());
    let mut speed = Throughput::default();
    progress.start("localising", test.len() as u64);
    for (c, chunk) in test.chunks(QUERY_CHUNK).enumerate() {
        let queries: Vec<crate::localizer::Query> = chunk
            .par_iter()
            .map(|f| {
                Ok(crate::localizer::Query {
                    name: f.name.clone(),
                    rgb: reloc_data::load_rgb(&f.image_path)?,
                    camera: f.camera,
                })
            })
            .collect::<Result<_>>()?;
        let lists = given
            .as_ref()
            .map(|g| &g[c * QUERY_CHUNK..c * QUERY_CHUNK + chunk.len()]);
        let (answers, s) = localizer.localize_many(&queries, lists, &crate::Silent)?;
        speed.merge(&s);
        loc.extend(answers.into_iter().map(|a| a.localized));
        progress.set(loc.len() as u64);
    }
    progress.finish();
    write_predictions(out, &loc, &speed)?;
    write_kapture_trajectory(out, scene, &loc)?;
    Ok((loc, speed))
}

/// Queries read and localised at a time by [`run`] (full-size images of a chunk in memory).
const QUERY_CHUNK: usize = 32;

/// The NN lists that do not come from a retrieval index: a pairs file's, the oracle's (from the
/// test frames' ground truth), random map images (seeded); `None` for an index.
fn external_lists(
    scene: &reloc_data::Scene,
    args: &LocalizeOptions,
    test: &[&reloc_data::Frame],
    map_names: &[&str],
) -> Result<Option<Vec<Vec<usize>>>> {
    if let Some(path) = &args.pairs {
        let pairs = reloc_data::pairs::read_pairs(path)?;
        let q: Vec<&str> = test.iter().map(|f| f.name.as_str()).collect();
        return Ok(Some(reloc_data::pairs::nn_lists(
            &pairs,
            &q,
            map_names,
            &path.display().to_string(),
        )?));
    }
    if args.random_nn {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
        return Ok(Some(
            test.iter()
                .map(|_| vec![rng.gen_range(0..map_names.len().max(1))])
                .collect(),
        ));
    }
    if args.gem_weights.is_none() && args.retrieval == Retrieval::Oracle {
        let map: Vec<Pose> = scene
            .split(reloc_data::Split::Train)
            .map(|f| f.pose)
            .collect();
        return Ok(Some(
            test.iter()
                .map(|f| vec![oracle_nn(&f.pose, &map, args.oracle_max_rotation_deg)])
                .collect(),
        ));
    }
    Ok(None)
}

/// Writes localised queries into `out` as `predictions.json` (reloc format),
/// `predictions_hloc.txt`, `predictions_cambridge.txt`, and the throughput as `throughput.json`.
pub fn write_predictions(out: &Path, loc: &[Localized], speed: &Throughput) -> Result<()> {
    fs::create_dir_all(out)?;
    let entries = pose_entries(loc);
    fs::write(
        &out.join("predictions.json"),
        reloc_eval::formats::format_reloc_json(&entries),
    )?;
    fs::write(
        &out.join("predictions_hloc.txt"),
        reloc_eval::formats::format_hloc(&entries),
    )?;
    fs::write(
        &out.join("predictions_cambridge.txt"),
        reloc_eval::formats::format_cambridge(&entries),
    )?;
    fs::write_json(&out.join("throughput.json"), speed)
}

/// `out/predictions_kapture_trajectories.txt`: the answers as a kapture `trajectories.txt`.
/// For a kapture dataset each query keeps its record's timestamp and camera (so kapture's tools
/// read it against the dataset's `sensors.txt`); otherwise the timestamp is the query's index
/// and the device `camera`.
pub fn write_kapture_trajectory(
    out: &Path,
    scene: &reloc_data::Scene,
    loc: &[Localized],
) -> Result<()> {
    let ids = reloc_data::kapture::query_records(&scene.root)?;
    let rows: Vec<(String, String, Pose)> = loc
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let (ts, device) = ids
                .get(&l.name)
                .cloned()
                .unwrap_or_else(|| (i.to_string(), "camera".to_string()));
            (ts, device, l.pose)
        })
        .collect();
    fs::write(
        &out.join("predictions_kapture_trajectories.txt"),
        reloc_data::kapture::format_trajectories(&rows),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A model whose head reads the NN's depth, given a map image without depth: one error
    /// naming the frame and `--depth`, not an answer.
    #[test]
    fn a_map_without_depth_for_the_correspondence_head_is_an_error_naming_the_frame() {
        let device = burn::tensor::Device::flex();
        let img = |v: u8| RgbImage::from_pixel(64, 32, image::Rgb([v, 255 - v, v / 2]));
        let map: Vec<MapImage> = (0..2u8)
            .map(|i| MapImage {
                name: format!("seq1/frame{i}"),
                rgb: img(i * 100),
                pose: Pose::identity(),
                depth: None,
            })
            .collect();
        let mut cfg = reloc_model::ModelConfig::cpu_xfeat();
        if let reloc_model::HeadConfig::Correspondence(c) = &mut cfg.head {
            c.grid = [2, 4];
        }
        let p = Predictor {
            model: cfg.init(&device).unwrap(),
            width: 64,
            height: 32,
            device,
            translation_frame: reloc_train::TranslationFrame::NnCamera,
            input_scale: 1.0,
            frozen_key: None,
        };
        let queries = vec![("q".to_string(), img(200))];
        let err = localize(
            &map,
            &queries,
            Some(&p),
            NnChoice::WeightFree(WeightFree::default()),
            1,
            Take::Both,
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(
            err.contains("seq1/frame") && err.contains("has no depth") && err.contains("--depth"),
            "{err}"
        );
    }

    /// GeM on the trained backbone without a model is an error, not a silent switch to the
    /// colour histogram; the histogram itself answers with the NN's pose.
    #[test]
    fn gem_without_a_model_is_an_error() {
        let img = |v: u8| RgbImage::from_pixel(16, 12, image::Rgb([v, 255 - v, v / 2]));
        let map: Vec<MapImage> = (0..3u8)
            .map(|i| MapImage {
                name: format!("m{i}"),
                rgb: img(i * 100),
                pose: Pose::identity(),
                depth: None,
            })
            .collect();
        let queries = vec![("q".to_string(), img(200))];
        let err = localize(&map, &queries, None, NnChoice::Gem, 1, Take::Both).unwrap_err();
        assert!(err.to_string().contains("needs a model"), "{err}");
        let (loc, _) = localize(
            &map,
            &queries,
            None,
            NnChoice::WeightFree(WeightFree::default()),
            1,
            Take::Both,
        )
        .unwrap();
        assert_eq!(loc[0].nn, "m2");
    }
}
