//! `reloc index build|query`: the retrieval database of the map images.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use image::RgbImage;
use reloc_data::Split;
use reloc_retrieval::{Index, WeightFree};
use serde::{Deserialize, Serialize};

use crate::localize::load_split;

#[derive(Subcommand, Debug)]
pub enum IndexCommand {
    /// Describe every training image of a dataset and save the database.
    Build(BuildArgs),
    /// Top-k database images for every test image (or for one split).
    Query(QueryArgs),
}

#[derive(Args, Debug)]
pub struct BuildArgs {
    pub dataset: PathBuf,
    /// Images are resized to this short side before describing.
    #[arg(long, default_value_t = 90)]
    pub short_side: u32,
    /// Descriptor: `histogram` (weight-free spatial colour histogram, default), `thumbnail`
    /// (weight-free tiny image), `gem` (GeM on the backbone of `--model`, a `reloc train`
    /// output folder) or `gem-weights` (GeM on a torchvision ResNet from `--gem-weights`, the
    /// paper's off-the-shelf retrieval).
    #[arg(long, default_value = "histogram")]
    pub descriptor: String,
    /// For `--descriptor gem`: the training output folder.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// For `--descriptor gem-weights`: torchvision weights (`.pth` or `.safetensors`).
    #[arg(long)]
    pub gem_weights: Option<PathBuf>,
    /// For `--descriptor gem-weights`: the ResNet depth of the weights (18, 34, 50, 101, 152).
    #[arg(long, default_value_t = 50)]
    pub gem_depth: u32,
    /// Output file (JSON: names, descriptors and the config that made them).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct QueryArgs {
    pub dataset: PathBuf,
    #[arg(long)]
    pub index: PathBuf,
    #[arg(long, default_value_t = 5)]
    pub k: usize,
    /// Write the neighbour lists here (JSON) instead of printing.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What made the descriptors of an index (saved with it; queries are described the same way).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "kebab-case")]
pub enum DescriptorSource {
    WeightFree {
        descriptor: WeightFree,
    },
    /// GeM on the backbone of a trained model folder.
    GemTrained {
        model: PathBuf,
    },
    /// GeM (p = 3) on a torchvision ResNet of `depth` from `weights`.
    GemWeights {
        weights: PathBuf,
        depth: u32,
    },
}

impl DescriptorSource {
    pub fn from_args(a: &BuildArgs) -> Result<Self> {
        Ok(match a.descriptor.as_str() {
            "gem" => Self::GemTrained {
                model: a
                    .model
                    .clone()
                    .context("--descriptor gem needs --model DIR (a `reloc train` output)")?,
            },
            "gem-weights" => Self::GemWeights {
                weights: a
                    .gem_weights
                    .clone()
                    .context("--descriptor gem-weights needs --gem-weights FILE")?,
                depth: a.gem_depth,
            },
            other => Self::WeightFree {
                descriptor: WeightFree::from_name(other).with_context(|| {
                    format!("unknown descriptor `{other}` (histogram, thumbnail, gem, gem-weights)")
                })?,
            },
        })
    }

    /// Describe images (all of one size), one unit row each.
    pub fn describe(&self, images: &[&RgbImage]) -> Result<Vec<Vec<f32>>> {
        let (w, h) = images.first().map(|i| i.dimensions()).unwrap_or((1, 1));
        Ok(match self {
            Self::WeightFree { descriptor } => {
                use rayon::prelude::*;
                images.par_iter().map(|i| descriptor.describe(i)).collect()
            }
            Self::GemTrained { model } => {
                // At the network's training input size, as `reloc localize --retrieval gem`.
                let p = reloc_train::load_trained(model, &burn::tensor::Device::flex())
                    .with_context(|| format!("loading the model in {}", model.display()))?;
                reloc_train::descriptors(&p, images, 32)
            }
            Self::GemWeights { weights, depth } => {
                let net = reloc_train::GemNetwork::load(
                    &reloc_model::BackboneConfig::resnet(*depth),
                    weights,
                    3.0,
                    w,
                    h,
                )?;
                net.descriptors(images, 16)
            }
        })
    }

    pub fn name(&self) -> String {
        match self {
            Self::WeightFree { descriptor } => descriptor.name(),
            Self::GemTrained { model } => format!("GeM on the backbone of {}", model.display()),
            Self::GemWeights { weights, depth } => {
                format!("GeM on ResNet-{depth} from {}", weights.display())
            }
        }
    }
}

/// The saved database.
#[derive(Serialize, Deserialize)]
pub struct SavedIndex {
    pub format: String,
    pub descriptor: DescriptorSource,
    pub short_side: u32,
    pub names: Vec<String>,
    pub index: Index,
}

pub fn run(cmd: &IndexCommand) -> Result<()> {
    match cmd {
        IndexCommand::Build(a) => {
            let scene = crate::dataset::open(&a.dataset)
                .with_context(|| format!("opening {}", a.dataset.display()))?;
            let map = load_split(&scene, Split::Train, a.short_side)?;
            let source = DescriptorSource::from_args(a)?;
            let imgs: Vec<&RgbImage> = map.iter().map(|m| &m.rgb).collect();
            let rows = source.describe(&imgs)?;
            let index = Index::from_rows(&rows, source.name())?;
            let saved = SavedIndex {
                format: "reloc-index".into(),
                descriptor: source,
                short_side: a.short_side,
                names: map.iter().map(|m| m.name.clone()).collect(),
                index,
            };
            std::fs::write(&a.out, serde_json::to_vec(&saved)?)
                .with_context(|| format!("writing {}", a.out.display()))?;
            eprintln!(
                "index: {} map images, {}-d descriptors, written to {}",
                saved.names.len(),
                saved.index.dim,
                a.out.display()
            );
        }
        IndexCommand::Query(a) => {
            let saved: SavedIndex = serde_json::from_slice(
                &std::fs::read(&a.index)
                    .with_context(|| format!("reading {}", a.index.display()))?,
            )
            .with_context(|| format!("{}: not a reloc index", a.index.display()))?;
            // A damaged or hand-edited file: the rows, their size and the names must agree.
            anyhow::ensure!(
                saved.index.dim > 0
                    && saved.index.descriptors.len() == saved.names.len() * saved.index.dim,
                "{}: {} descriptor values for {} names of dimension {} (field `index.descriptors`)",
                a.index.display(),
                saved.index.descriptors.len(),
                saved.names.len(),
                saved.index.dim
            );
            let scene = crate::dataset::open(&a.dataset)?;
            let queries = load_split(&scene, Split::Test, saved.short_side)?;
            let imgs: Vec<&RgbImage> = queries.iter().map(|q| &q.rgb).collect();
            let rows = saved.descriptor.describe(&imgs)?;
            if let Some(r) = rows.first() {
                anyhow::ensure!(
                    r.len() == saved.index.dim,
                    "{}: {}-d index but the queries give {}-d descriptors",
                    a.index.display(),
                    saved.index.dim,
                    r.len()
                );
            }
            let lists: Vec<serde_json::Value> = queries
                .iter()
                .zip(&rows)
                .map(|(q, d)| {
                    let top = saved.index.top_k(d, a.k);
                    serde_json::json!({"query": q.name, "neighbours": top.iter().map(|(i, s)| serde_json::json!({"name": saved.names[*i], "score": s})).collect::<Vec<_>>()})
                })
                .collect();
            let text = serde_json::to_string_pretty(&lists)?;
            match &a.out {
                Some(p) => std::fs::write(p, text)?,
                None => println!("{text}"),
            }
        }
    }
    Ok(())
}
