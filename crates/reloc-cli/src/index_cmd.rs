//! `reloc index build|query`: the retrieval database of the map images.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use reloc_pipeline::index::{self, DescriptorSource, SavedIndex};
use reloc_pipeline::options::{FrameSplit, Retrieval};

#[derive(Subcommand, Debug)]
pub enum IndexCommand {
    /// Describe every training image of a dataset and save the database.
    Build(BuildArgs),
    /// Top-k database images for every test image (or for one split).
    Query(QueryArgs),
}

#[derive(Args, Debug)]
pub struct BuildArgs {
    /// Dataset folder: its training split is the map.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Images are resized to this short side before describing.
    #[arg(long, default_value_t = 90)]
    pub short_side: u32,
    /// Retrieval, as `reloc localize --retrieval` names it: `histogram` (weight-free spatial
    /// colour histogram, default), `thumbnail` (weight-free tiny image), `gem` (GeM on the
    /// trained backbone of `--model`) or `imagenet` (GeM on torchvision's ImageNet
    /// MobileNetV2, fed at `--gem-scale` times the image size). (`oracle` needs the queries'
    /// true poses: `reloc localize` only.)
    #[arg(long, value_enum, default_value_t = Retrieval::Histogram)]
    pub retrieval: Retrieval,
    /// For `--retrieval gem`: the training output folder.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// For `--retrieval imagenet`: the MobileNetV2 weights file (default: searched).
    #[arg(long)]
    pub imagenet_weights: Option<PathBuf>,
    /// For `--retrieval imagenet`: the network's input is the image size times this.
    #[arg(long, default_value_t = 2.0)]
    pub gem_scale: f64,
    /// Off-the-shelf GeM retrieval (the paper's): torchvision ResNet weights (`.pth` or
    /// `.safetensors`); takes the place of `--retrieval`.
    #[arg(long, conflicts_with = "retrieval")]
    pub gem_weights: Option<PathBuf>,
    /// For `--gem-weights`: the ResNet depth of the weights (18, 34, 50, 101, 152).
    #[arg(long, default_value_t = 50)]
    pub gem_depth: u32,
    /// Output file (JSON: names, descriptors and the config that made them).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct QueryArgs {
    /// Dataset folder: its training split is the map.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The database written by `reloc index build`.
    #[arg(long)]
    pub index: PathBuf,
    /// Neighbours listed per test image.
    #[arg(long, default_value_t = 5)]
    pub k: usize,
    /// Write the neighbour lists here (JSON) instead of printing.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write them as hloc retrieval pairs (`query db` per line, best first), which
    /// `reloc localize --pairs` and hloc read.
    #[arg(long)]
    pub pairs: Option<PathBuf>,
}

pub fn run(cmd: &IndexCommand) -> Result<()> {
    match cmd {
        IndexCommand::Build(a) => {
            // Options first, before any image is read.
            let source = DescriptorSource::new(
                a.retrieval,
                a.model.as_deref(),
                a.imagenet_weights.as_deref(),
                a.gem_scale,
                a.gem_weights.as_deref(),
                a.gem_depth,
            )?;
            let opened = crate::dataset::open_for(
                &a.dataset,
                reloc_pipeline::screen::Needs::images(FrameSplit::Train),
            )?;
            let saved = index::build(&opened.scene, a.short_side, source)?;
            saved.save(&a.out)?;
            opened.finish(&a.out, true, &[])?;
            eprintln!(
                "index: {} map images, {}-d descriptors, written to {}",
                saved.names.len(),
                saved.index.dim,
                a.out.display()
            );
        }
        IndexCommand::Query(a) => {
            let saved = SavedIndex::load(&a.index)?;
            let scene = crate::dataset::open(&a.dataset)?;
            let lists = saved
                .query(&scene, a.k)
                .with_context(|| format!("querying {}", a.index.display()))?;
            if let Some(p) = &a.pairs {
                let named: Vec<(String, Vec<String>)> = lists
                    .iter()
                    .map(|l| {
                        (
                            l.query.clone(),
                            l.neighbours.iter().map(|n| n.name.clone()).collect(),
                        )
                    })
                    .collect();
                std::fs::write(p, reloc_data::pairs::format_pairs(&named))
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            let text = serde_json::to_string_pretty(&lists)?;
            match &a.out {
                Some(p) => {
                    std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?
                }
                None => println!("{text}"),
            }
        }
    }
    Ok(())
}
