//! `reloc localize`: localise the test split of a dataset (retrieval NN + relative pose, paper
//! Sec. 3.3); predictions as reloc JSON, hloc results and a Cambridge list, with throughput.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::options::Retrieval;
use reloc_train::Take;

#[derive(Args, Debug)]
pub struct LocalizeArgs {
    /// Dataset: its training split is the map, its test split the queries.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Training output folder (`checkpoint.safetensors`, `state.json`). Without it the answer
    /// is the retrieved map image's pose: the retrieval-only baseline.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Inference device: `cpu` (default), `cuda[:N]` or `wgpu` (needs `--features cuda|wgpu`).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Without `--model`: images are resized to this short side for retrieval.
    #[arg(long, default_value_t = 90)]
    pub short_side: u32,
    /// Use a random map image as NN instead of retrieval (supplementary Table 5).
    #[arg(long)]
    pub random_nn: bool,
    /// Retrieval: `gem` (GeM on the trained backbone, default), `imagenet` (GeM on torchvision's
    /// ImageNet MobileNetV2, found as for `reloc train`, fed at `--gem-scale` times the working
    /// size), `histogram` or `thumbnail` (weight-free), or `oracle` (diagnostic: the NN chosen
    /// from the test ground truth, see the docs of `NnChoice::Oracle`).
    #[arg(long, value_enum, default_value_t = Retrieval::Gem)]
    pub retrieval: Retrieval,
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
    #[arg(long)]
    pub gem_weights: Option<PathBuf>,
    /// The ResNet depth of `--gem-weights`.
    #[arg(long, default_value_t = 50)]
    pub gem_depth: u32,
    /// Fuse the relative-pose estimates against the top K retrieved map images (beyond the
    /// paper, which uses K = 1; see `localize`'s docs for the fusion rule).
    #[arg(long, default_value_t = 1)]
    pub top_k: usize,
    /// For `--retrieval oracle`: the largest rotation (°) between query and oracle NN.
    #[arg(long, default_value_t = 30.0)]
    pub oracle_max_rotation_deg: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: &LocalizeArgs) -> Result<()> {
    let options = LocalizeOptions {
        model: args.model.clone(),
        short_side: args.short_side,
        random_nn: args.random_nn,
        retrieval: args.retrieval,
        take: args.take,
        gem_scale: args.gem_scale,
        imagenet_weights: args.imagenet_weights.clone(),
        gem_weights: args.gem_weights.clone(),
        gem_depth: args.gem_depth,
        top_k: args.top_k,
        oracle_max_rotation_deg: args.oracle_max_rotation_deg,
        seed: args.seed,
    };
    let device = reloc_train::select_device(&args.device)?;
    let scene = crate::dataset::open(&args.dataset)?;
    let (_, speed) = localize::run(&scene, &options, &args.out, &device)?;
    eprintln!(
        "localize: {} queries; retrieval {:.0} images/s, regression {:.1} images/s, total {:.1} images/s; predictions in {}/predictions{{.json,_hloc.txt,_cambridge.txt}}",
        speed.queries, speed.retrieval_images_per_sec, speed.regression_images_per_sec, speed.total_images_per_sec, args.out.display()
    );
    Ok(())
}
