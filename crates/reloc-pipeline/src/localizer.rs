//! A map loaded once and queries localised against it in memory: the map images at the working
//! size, the retrieval descriptors of the map (indexed once), the trained model if any and the
//! refinement's map features (computed on demand and kept). `reloc localize` runs the test
//! split through it; the Python package and the server call it with images they were given.
//!
//! The answer of a query does not depend on the queries beside it: retrieval and regression are
//! per query, and the refinement's RANSAC is seeded from the query's own features.

use std::time::Instant;

use image::RgbImage;
use reloc_data::{Scene, Split};
use reloc_geometry::PinholeCamera;
use reloc_retrieval::{Index, WeightFree};
use reloc_train::{GemNetwork, Predictor};
use serde::{Deserialize, Serialize};

use crate::answer::Localized;
use crate::error::{bail, ensure, Context, Result};
use crate::localize::{LocalizeOptions, MapImage, NnChoice, Throughput};
use crate::options::Retrieval;
use crate::refine::{QueryFeatures, Refiner};
use crate::Progress;

/// A query image of any size; `camera` is its intrinsics at that size.
#[derive(Clone, Debug)]
pub struct Query {
    pub name: String,
    pub rgb: RgbImage,
    pub camera: PinholeCamera,
}

/// Where one query's time went (seconds; in a batch, the batch's time shared evenly).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct QueryTiming {
    /// Resizing and describing the query, and the index look-up.
    #[serde(with = "reloc_geometry::json_f64")]
    pub retrieval_secs: f64,
    /// The relative pose regression (0 without a model).
    #[serde(with = "reloc_geometry::json_f64")]
    pub regression_secs: f64,
    /// The geometric refinement: the query's features, matching, PnP and Levenberg–Marquardt
    /// (0 without refinement).
    #[serde(with = "reloc_geometry::json_f64")]
    pub refine_secs: f64,
}

/// One localised query and what led to it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Answer {
    pub localized: Localized,
    /// The retrieved map images, best first: the regression used the first `top_k`, the
    /// refinement the first `refine.config.top_k`.
    pub neighbours: Vec<String>,
    pub timing: QueryTiming,
}

/// What a query's answer is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AnswerStatus {
    /// PnP on the refinement's matches.
    Refined,
    /// The model's relative pose composed with the NN's pose (paper Sec. 3.3).
    Regressed,
    /// The NN's pose (no model).
    Retrieval,
}

impl AnswerStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Refined => "refined",
            Self::Regressed => "regressed",
            Self::Retrieval => "retrieval",
        }
    }
}

impl Answer {
    /// What the answer is, for a localizer with a model or without one.
    pub fn status(&self, has_model: bool) -> AnswerStatus {
        match &self.localized.refine {
            Some(r) if r.refined => AnswerStatus::Refined,
            _ if has_model => AnswerStatus::Regressed,
            _ => AnswerStatus::Retrieval,
        }
    }

    /// Why the refinement fell back (`None`: refined, or no refinement asked for).
    pub fn fallback_reason(&self) -> Option<&str> {
        self.localized
            .refine
            .as_ref()
            .filter(|r| !r.refined)
            .and_then(|r| r.reason.as_deref())
    }
}

/// What describes images for the map's retrieval index.
pub enum Retriever {
    /// A weight-free descriptor (colour histogram, thumbnail).
    WeightFree(WeightFree),
    /// GeM on an off-the-shelf network (ImageNet MobileNetV2, or a user's ResNet).
    Network(Box<GemNetwork>),
    /// GeM on the trained model's backbone.
    Trained,
}

impl Retriever {
    /// What describes the images (borrowing the network).
    pub fn describer(&self) -> Describer<'_> {
        match self {
            Self::WeightFree(d) => Describer::WeightFree(*d),
            Self::Network(net) => Describer::Network(net),
            Self::Trained => Describer::Trained,
        }
    }
}

/// A [`Retriever`] borrowed: what [`crate::localize::neighbours`] describes the map and the
/// queries with for an index-based [`crate::localize::NnChoice`], and the localizer for its
/// index (the one place descriptors become NN lists).
#[derive(Clone, Copy)]
pub enum Describer<'a> {
    WeightFree(WeightFree),
    Network(&'a GemNetwork),
    Trained,
}

impl Describer<'_> {
    /// Descriptors of `images`, one row each.
    pub fn describe(
        &self,
        predictor: Option<&Predictor>,
        images: &[&RgbImage],
    ) -> Result<Vec<Vec<f32>>> {
        use rayon::prelude::*;
        Ok(match self {
            Self::WeightFree(d) => images.par_iter().map(|i| d.describe(i)).collect(),
            Self::Network(net) => net.descriptors(images, 16),
            Self::Trained => match predictor {
                Some(p) => reloc_train::descriptors(p, images, 32),
                None => bail!(
                    "GeM retrieval on the trained backbone needs a model; without one use a weight-free, oracle or network retrieval"
                ),
            },
        })
    }

    /// The name of the descriptor (for the index's error messages).
    pub fn name(&self) -> String {
        match self {
            Self::WeightFree(d) => d.name(),
            Self::Network(_) => "GeM (network weights)".into(),
            Self::Trained => "GeM (trained backbone)".into(),
        }
    }

    /// The index of the descriptors of `map`'s images.
    pub fn index(&self, predictor: Option<&Predictor>, map: &[&RgbImage]) -> Result<Index> {
        let rows = self.describe(predictor, map)?;
        Ok(Index::from_rows(&rows, self.name())?)
    }

    /// The `k` best map images of each query in `index` (best first; the first map image when
    /// the index finds none).
    pub fn lists(
        &self,
        predictor: Option<&Predictor>,
        index: &Index,
        queries: &[&RgbImage],
        k: usize,
    ) -> Result<Vec<Vec<usize>>> {
        let rows = self.describe(predictor, queries)?;
        Ok(rows
            .iter()
            .map(|d| {
                let top: Vec<usize> = index.top_k(d, k).into_iter().map(|x| x.0).collect();
                if top.is_empty() {
                    vec![0]
                } else {
                    top
                }
            })
            .collect())
    }
}

/// The retriever `options` ask for, given the map's working size (`None`: the NN lists come
/// from elsewhere — a pairs file, the oracle, a random map image).
pub fn retriever_for(
    options: &LocalizeOptions,
    predictor: Option<&Predictor>,
    map_size: (u32, u32),
    device: &burn::tensor::Device,
) -> Result<Option<Retriever>> {
    if options.pairs.is_some() || options.random_nn {
        return Ok(None);
    }
    let (gw, gh) = reloc_train::config::scale_size(map_size, options.gem_scale);
    if let Some(w) = &options.gem_weights {
        return Ok(Some(Retriever::Network(Box::new(GemNetwork::load_on(
            &reloc_model::BackboneConfig::resnet(options.gem_depth),
            w,
            3.0,
            gw,
            gh,
            device,
        )?))));
    }
    Ok(match options.retrieval {
        Retrieval::Oracle => None,
        Retrieval::Imagenet => Some(Retriever::Network(Box::new(crate::localize::imagenet_gem(
            options.imagenet_weights.as_deref(),
            gw,
            gh,
            device,
        )?))),
        Retrieval::Histogram => Some(Retriever::WeightFree(WeightFree::default())),
        Retrieval::Thumbnail => Some(Retriever::WeightFree(WeightFree::Thumbnail(
            Default::default(),
        ))),
        Retrieval::Gem => {
            ensure!(
                predictor.is_some(),
                "--retrieval gem uses the trained backbone of --model; without a model use histogram, thumbnail, imagenet, oracle or --gem-weights"
            );
            Some(Retriever::Trained)
        }
    })
}

/// A map ready to localise queries against (see the module's documentation).
pub struct Localizer {
    scene: Scene,
    map: Vec<MapImage>,
    /// The working short side of map and queries (the model's input, else the option's).
    short_side: u32,
    predictor: Option<Predictor>,
    retrieval: Option<(Retriever, Index)>,
    refiner: Option<Refiner>,
    options: LocalizeOptions,
}

impl Localizer {
    /// Loads the map (the training split of `scene`) at the working size, the model of
    /// `options.model`, the retrieval network, indexes the map and prepares the refinement.
    pub fn new(
        scene: Scene,
        options: LocalizeOptions,
        device: &burn::tensor::Device,
        progress: &dyn Progress,
    ) -> Result<Self> {
        let predictor = match &options.model {
            Some(model) => Some(
                reloc_train::load_trained(model, device)
                    .with_context(|| format!("loading the model in {}", model.display()))?,
            ),
            None => None,
        };
        // The images' working size: the training views' (the network input over its scale).
        let short_side = predictor.as_ref().map_or(options.short_side, |p| {
            ((p.width.min(p.height) as f64 / p.input_scale.max(1e-9)).round() as u32).max(1)
        });
        progress.message(&format!(
            "map: {} training images at short side {short_side}",
            scene.split(Split::Train).count()
        ));
        let mut map = crate::localize::load_split(&scene, Split::Train, short_side)?;
        if predictor
            .as_ref()
            .is_some_and(|p| p.model.needs_nn_geometry())
        {
            crate::localize::attach_depth(
                &scene,
                Split::Train,
                &mut map,
                options.map_depth.as_deref(),
            )?;
        }
        ensure!(
            !map.is_empty(),
            "{}: the dataset has no training (map) frames",
            scene.root.display()
        );
        let retrieval = match retriever_for(
            &options,
            predictor.as_ref(),
            map[0].rgb.dimensions(),
            device,
        )? {
            Some(r) => {
                let imgs: Vec<&RgbImage> = map.iter().map(|m| &m.rgb).collect();
                let index = r.describer().index(predictor.as_ref(), &imgs)?;
                Some((r, index))
            }
            None => None,
        };
        let refiner = match &options.refine {
            Some(r) => Some(Refiner::for_map(r.clone(), progress)?),
            None => None,
        };
        Ok(Self {
            scene,
            map,
            short_side,
            predictor,
            retrieval,
            refiner,
            options,
        })
    }

    /// The map's scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The map images' names, in the training split's order (the indices of NN lists).
    pub fn map_names(&self) -> Vec<&str> {
        self.map.iter().map(|m| m.name.as_str()).collect()
    }

    /// The options the localizer was made with (with the refinement's fallback resolved).
    pub fn options(&self) -> LocalizeOptions {
        let mut o = self.options.clone();
        if let Some(r) = &self.refiner {
            o.refine = Some(r.options.clone());
        }
        o
    }

    /// The working short side of map and queries (pixels).
    pub fn short_side(&self) -> u32 {
        self.short_side
    }

    /// Whether a trained model regresses the relative pose.
    pub fn has_model(&self) -> bool {
        self.predictor.is_some()
    }

    /// Computes what queries would otherwise compute on demand (the refinement's features of
    /// every map image), so that the first queries are as fast as the others; what it took
    /// (`None` without refinement).
    pub fn warm_up(&self, progress: &dyn Progress) -> Result<Option<crate::refine::RefineTiming>> {
        match &self.refiner {
            Some(r) => Ok(Some(r.prepare_map(&self.scene, progress)?)),
            None => Ok(None),
        }
    }

    /// The number of map images each query's NN list holds.
    fn list_len(&self) -> usize {
        let refine_k = self.refiner.as_ref().map_or(0, |r| r.options.config.top_k);
        self.options.top_k.max(refine_k).max(1)
    }

    /// Localises one query.
    pub fn localize(&self, query: &Query) -> Result<Answer> {
        let (mut answers, _) =
            self.localize_many(std::slice::from_ref(query), None, &crate::Silent)?;
        answers
            .pop()
            .ok_or_else(|| crate::PipelineError::invalid("no answer for the query"))
    }

    /// Localises `queries`; `given` replaces retrieval by NN lists computed elsewhere (indices
    /// into [`Localizer::map_names`], best first; one list per query), and is needed when the
    /// options name no retrieval index (a pairs file, the oracle, random NNs).
    pub fn localize_many(
        &self,
        queries: &[Query],
        given: Option<&[Vec<usize>]>,
        progress: &dyn Progress,
    ) -> Result<(Vec<Answer>, Throughput)> {
        use rayon::prelude::*;
        if queries.is_empty() {
            return Ok((Vec::new(), Throughput::default()));
        }
        let k = self.list_len();
        let t0 = Instant::now();
        let small: Vec<(String, RgbImage)> = queries
            .par_iter()
            .map(|q| {
                let (rgb, _) = reloc_data::resize_rgb(&q.rgb, &q.camera, self.short_side);
                (q.name.clone(), rgb)
            })
            .collect();
        let lists: Vec<Vec<usize>> = match (given, &self.retrieval) {
            (Some(g), _) => {
                ensure!(
                    g.len() == queries.len(),
                    "{} NN lists for {} queries",
                    g.len(),
                    queries.len()
                );
                ensure!(
                    g.iter().flatten().all(|&j| j < self.map.len()),
                    "an NN list names a map image beyond the map's {}",
                    self.map.len()
                );
                if let Some(i) = g.iter().position(Vec::is_empty) {
                    bail!("query {} has an empty NN list", queries[i].name);
                }
                g.iter().map(|l| l.iter().take(k).copied().collect()).collect()
            }
            (None, Some((r, index))) => {
                let imgs: Vec<&RgbImage> = small.iter().map(|(_, i)| i).collect();
                r.describer()
                    .lists(self.predictor.as_ref(), index, &imgs, k)?
            }
            (None, None) => bail!(
                "this map's NN lists come from a pairs file, the oracle or random picks: pass them (`given`), or open it with a retrieval (histogram, thumbnail, imagenet, gem with a model)"
            ),
        };
        let retrieval_secs = t0.elapsed().as_secs_f64();
        let (mut loc, mut speed) = crate::localize::localize(
            &self.map,
            &small,
            self.predictor.as_ref(),
            NnChoice::Given(&lists),
            self.options.top_k,
            self.options.take,
        )?;
        speed.add_retrieval_secs(retrieval_secs);
        let mut refine_secs = 0.0;
        if let Some(refiner) = &self.refiner {
            let t = Instant::now();
            let feats: Vec<QueryFeatures> = if refiner.parallel_queries() {
                queries
                    .par_iter()
                    .map(|q| refiner.query_features(&q.name, &q.rgb, &q.camera))
                    .collect::<Result<_>>()?
            } else {
                queries
                    .iter()
                    .map(|q| refiner.query_features(&q.name, &q.rgb, &q.camera))
                    .collect::<Result<_>>()?
            };
            let feature_secs = t.elapsed().as_secs_f64();
            let mut timing =
                refiner.refine_queries(&self.scene, &feats, &lists, &mut loc, progress)?;
            timing.query_features_secs += feature_secs;
            refine_secs = t.elapsed().as_secs_f64();
            speed.refine = Some(timing);
        }
        let n = queries.len() as f64;
        let answers = loc
            .into_iter()
            .zip(&lists)
            .map(|(localized, list)| Answer {
                localized,
                neighbours: list.iter().map(|&j| self.map[j].name.clone()).collect(),
                timing: QueryTiming {
                    retrieval_secs: speed.retrieval_secs / n,
                    regression_secs: speed.regression_secs / n,
                    refine_secs: refine_secs / n,
                },
            })
            .collect();
        Ok((answers, speed))
    }
}
