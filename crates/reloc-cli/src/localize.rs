//! `reloc localize`: localise the test split of a dataset (retrieval NN + relative pose, paper
//! Sec. 3.3); predictions as reloc JSON, hloc results and a Cambridge list, with throughput.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::options::Retrieval;
use reloc_pipeline::options::SparseSource;
use reloc_train::Take;

#[derive(Args, Debug)]
pub struct LocalizeArgs {
    /// Dataset: its training split is the map, its test split the queries.
    #[arg(long)]
    pub dataset: PathBuf,
    #[command(flatten)]
    pub map: MapArgs,
    /// Use a random map image as NN instead of retrieval (supplementary Table 5).
    #[arg(long, conflicts_with_all = ["retrieval", "gem_weights"])]
    pub random_nn: bool,
    /// hloc retrieval pairs (`query db` per line, best first, as hloc's `pairs_from_retrieval`
    /// writes them from NetVLAD or AP-GeM): each query's NN list, in place of `--retrieval`.
    /// Names are the dataset's frame names (`reloc index query --pairs` writes such a file).
    #[arg(long, conflicts_with_all = ["retrieval", "gem_weights", "random_nn"])]
    pub pairs: Option<PathBuf>,
    /// For `--retrieval oracle`: the largest rotation (°) between query and oracle NN.
    #[arg(long, default_value_t = 30.0)]
    pub oracle_max_rotation_deg: f64,
    /// Output folder: predictions (reloc JSON, hloc, Cambridge), throughput, the refinement's config.
    #[arg(long)]
    pub out: PathBuf,
}

/// How a map is held for queries: the model, the retrieval, the refinement (`reloc localize`
/// and `reloc serve` alike).
#[derive(Args, Debug, Clone)]
pub struct MapArgs {
    /// Training output folder (`checkpoint.safetensors`, `state.json`). Without it the answer
    /// is the retrieved map image's pose: the retrieval-only baseline.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// For a model whose head reads the map's depth (the `cpu-xfeat` preset's correspondence
    /// head): a `reloc depth` output folder, the fused depth it was trained with (default: the
    /// dataset's own depth).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Inference device: `cpu` (default), `cuda[:N]` or `wgpu` (needs `--features cuda|wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Without `--model`: images are resized to this short side for retrieval.
    #[arg(long, default_value_t = 90)]
    pub short_side: u32,
    /// Retrieval: `gem` (GeM on the trained backbone of `--model`), `imagenet` (GeM on
    /// torchvision's ImageNet MobileNetV2, found as for `reloc train`, fed at `--gem-scale` times
    /// the working size), `histogram` or `thumbnail` (weight-free), or `oracle` (diagnostic: the
    /// NN chosen from the test ground truth, see the docs of `NnChoice::Oracle`). Default: `gem`
    /// with `--model`; without one `imagenet` when its weights are found, else `histogram` (it
    /// says which).
    #[arg(long, value_enum)]
    pub retrieval: Option<Retrieval>,
    /// What of the predicted relative pose the answer takes: `both` (the paper), `rotation`
    /// (predicted rotation, NN's centre) or `translation` (predicted centre, NN's rotation).
    #[arg(long, default_value = "both", value_parser = crate::take_parser())]
    pub take: Take,
    /// For `--retrieval imagenet` / `--gem-weights`: the network's input is the working size
    /// times this (GeM's descriptors of the 160x90 demo views are better at 320x180).
    #[arg(long, default_value_t = 2.0)]
    pub gem_scale: f64,
    /// For `--retrieval imagenet`: the MobileNetV2 weights file (default: searched).
    #[arg(long)]
    pub imagenet_weights: Option<PathBuf>,
    /// Off-the-shelf GeM retrieval (the paper's): torchvision ResNet weights (`.pth` or
    /// `.safetensors`); takes the place of `--retrieval`.
    #[arg(long, conflicts_with = "retrieval")]
    pub gem_weights: Option<PathBuf>,
    /// The ResNet depth of `--gem-weights`.
    #[arg(long, default_value_t = 50)]
    pub gem_depth: u32,
    /// Fuse the relative-pose estimates against the top K retrieved map images (beyond the
    /// paper, which uses K = 1; see `localize`'s docs for the fusion rule).
    #[arg(long, default_value_t = 1)]
    pub top_k: usize,
    /// Seed of every random choice: the same seed gives the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Geometric refinement of every answer (beyond the paper): `pnp` matches local features of
    /// the query (the scene preset's: XFeat outdoors, XFeat + LighterGlue indoors, SIFT or ORB
    /// where their weights are not found; `--refine-features`) with its top-K retrieved map
    /// images, lifts them to 3-D with the map's metric
    /// depth and solves PnP + RANSAC with a Levenberg-Marquardt finish; the answer falls back to
    /// the regressed pose (or the NN's, without a model) when too few matches agree. Each
    /// prediction says which (`refine.status`) and why.
    #[arg(long, value_parser = ["pnp"])]
    pub refine: Option<String>,
    /// Map images matched per query for `--refine pnp` (default: the preset's, 3 indoor, 10
    /// outdoor).
    #[arg(long)]
    pub refine_top_k: Option<usize>,
    /// The map depth for `--refine pnp`: a folder written by `reloc depth` (default: the
    /// dataset's own depth when every training frame has it, else `depth/` beside the dataset).
    #[arg(long, conflicts_with = "refine_points")]
    pub refine_depth: Option<PathBuf>,
    /// The map's 3-D for `--refine pnp` from an SfM model instead of depth: `nvm:FILE` or
    /// `colmap:DIR` or `kapture:DIR` (its `reconstruction/`) (the points each map image observes;
    /// a map keypoint takes the nearest one).
    #[arg(long, value_parser = refine_points_parser)]
    pub refine_points: Option<SparseSource>,
    /// Local features for `--refine pnp`: `xfeat` (the learned XFeat network, its `xfeat.pt`
    /// found as `reloc weights` finds it or given with `--refine-weights`), `xfeat-lighterglue`
    /// (XFeat matched by the LighterGlue attention matcher, `xfeat-lighterglue.pt`), `sift` or
    /// `orb` (default: the preset's).
    #[arg(long, value_parser = reloc_refine::Detector::NAMES)]
    pub refine_features: Option<String>,
    /// The weights of `--refine-features xfeat` or `xfeat-lighterglue` (default: `xfeat.pt` or
    /// `xfeat-lighterglue.pt` in `$RELOC_WEIGHTS` or reloc's cache, where `reloc weights fetch
    /// xfeat` / `xfeat-lighterglue` puts them).
    #[arg(long)]
    pub refine_weights: Option<PathBuf>,
    /// Refinement settings preset: `indoor` or `outdoor` (default: detected from the training
    /// poses, as for synthesis).
    #[arg(long = "scene", value_parser = crate::scene_preset_parser())]
    pub refine_preset: Option<reloc_synth::ScenePreset>,
    /// Refinement settings from a TOML or JSON file (a `RefineConfig`; fields left out take the
    /// preset's values); `--refine-top-k` still applies on top.
    #[arg(long)]
    pub refine_config: Option<PathBuf>,
}

impl MapArgs {
    /// The retrieval asked for, else the default that runs (see `--retrieval`), said on stderr
    /// unless `quiet` (another source of NN lists replaces it).
    pub fn retrieval(&self, pairs: bool, quiet: bool) -> Retrieval {
        if let Some(r) = self.retrieval {
            return r;
        }
        let (retrieval, why) = localize::default_retrieval(
            self.model.is_some(),
            pairs,
            self.imagenet_weights.as_deref(),
        );
        if let Some(why) = why.filter(|_| self.gem_weights.is_none() && !quiet) {
            eprintln!("[reloc] {why}");
        }
        retrieval
    }

    /// The scene frames the localizer reads: the images, and the map's own depth when the
    /// refinement reads it.
    pub fn needs(&self) -> reloc_pipeline::screen::Needs {
        reloc_pipeline::screen::Needs {
            split: reloc_pipeline::options::FrameSplit::All,
            image: true,
            depth: self.refine.is_some()
                && self.refine_depth.is_none()
                && self.refine_points.is_none(),
        }
    }

    /// The localizer's options for the map `scene` read from `dataset` (`pairs`: NN lists come
    /// from a pairs file); the refinement's features fallback resolved, so that what is saved
    /// says what runs.
    pub fn options(
        &self,
        scene: &reloc_data::Scene,
        dataset: &std::path::Path,
        pairs: Option<PathBuf>,
        random_nn: bool,
        oracle_max_rotation_deg: f64,
    ) -> Result<LocalizeOptions> {
        let refine = match self.refine.as_deref() {
            Some(_) => Some(reloc_pipeline::refine::resolve_features(
                self.refine_options(scene, dataset)?,
                &crate::progress::Bars::default(),
            )),
            None => None,
        };
        Ok(LocalizeOptions {
            model: self.model.clone(),
            short_side: self.short_side,
            random_nn,
            retrieval: self.retrieval(pairs.is_some(), random_nn),
            take: self.take,
            gem_scale: self.gem_scale,
            imagenet_weights: self.imagenet_weights.clone(),
            gem_weights: self.gem_weights.clone(),
            gem_depth: self.gem_depth,
            top_k: self.top_k,
            oracle_max_rotation_deg,
            pairs,
            seed: self.seed,
            refine,
            map_depth: self.depth.clone(),
        })
    }

    /// The refinement options of `--refine pnp` ([`reloc_pipeline::refine::RefineRequest`]).
    fn refine_options(
        &self,
        scene: &reloc_data::Scene,
        dataset: &std::path::Path,
    ) -> Result<reloc_pipeline::refine::RefineOptions> {
        let request = reloc_pipeline::refine::RefineRequest {
            preset: self.refine_preset,
            config_file: self.refine_config.clone(),
            features: self.refine_features.clone(),
            top_k: self.refine_top_k,
            seed: self.seed,
            depth: self.refine_depth.clone(),
            points: self.refine_points.clone(),
            weights: self.refine_weights.clone(),
        };
        Ok(request.options(scene, dataset)?)
    }
}

pub fn run(args: &LocalizeArgs) -> Result<()> {
    let device = reloc_train::select_device(&args.map.device)?;
    let opened = crate::dataset::open_for(&args.dataset, args.map.needs())?;
    let scene = &opened.scene;
    let options = args.map.options(
        scene,
        &args.dataset,
        args.pairs.clone(),
        args.random_nn,
        args.oracle_max_rotation_deg,
    )?;
    if let Some(r) = &options.refine {
        reloc_pipeline::error::fs::create_dir_all(&args.out)?;
        reloc_pipeline::error::fs::write_json(&args.out.join("refine_config.json"), r)?;
    }
    let (_, speed) = localize::run(
        scene,
        &options,
        &args.out,
        &device,
        &crate::progress::Bars::default(),
    )?;
    opened.finish(&args.out, false, &[])?;
    // Without a model there is no regression (its rate is NaN): say so instead of "NaN".
    let regression = if speed.regression_images_per_sec.is_finite() {
        format!("regression {:.1} images/s", speed.regression_images_per_sec)
    } else {
        "no regression (no --model)".to_string()
    };
    eprintln!(
        "localize: {} queries; retrieval {:.0} images/s, {regression}, total {:.1} images/s; predictions in {}/predictions{{.json,_hloc.txt,_cambridge.txt}}",
        speed.queries, speed.retrieval_images_per_sec, speed.total_images_per_sec, args.out.display()
    );
    if let Some(r) = &speed.refine {
        let [f, m, p, l] = r.per_query_ms();
        eprintln!(
            "refinement: {} refined ({} of {} retried from their own pose), {} fell back; per query {f:.1} ms features + {m:.1} ms matching + {p:.1} ms PnP + {l:.1} ms refinement; map features {:.1} s for {} images",
            r.refined, r.retry_refined, r.retried, r.fallback, r.map_features_secs, r.map_images
        );
    }
    Ok(())
}

/// `--refine-points`: an SfM model, `nvm:FILE`, `colmap:DIR` or `kapture:DIR`.
fn refine_points_parser(s: &str) -> std::result::Result<SparseSource, String> {
    match s.parse::<SparseSource>()? {
        spec @ (SparseSource::Nvm(_) | SparseSource::Colmap(_) | SparseSource::Kapture(_)) => {
            Ok(spec)
        }
        _ => Err(format!(
            "`{s}`: expected nvm:FILE, colmap:DIR or kapture:DIR"
        )),
    }
}
