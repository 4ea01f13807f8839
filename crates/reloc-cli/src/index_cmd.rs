//! `reloc index build|query`: the retrieval database of the map images.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use reloc_data::Split;
use reloc_retrieval::{thumbnail_descriptor, Index, ThumbnailConfig};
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

/// The saved database.
#[derive(Serialize, Deserialize)]
pub struct SavedIndex {
    pub format: String,
    pub descriptor: ThumbnailConfig,
    pub short_side: u32,
    pub names: Vec<String>,
    pub index: Index,
}

pub fn run(cmd: &IndexCommand) -> Result<()> {
    match cmd {
        IndexCommand::Build(a) => {
            let scene = reloc_data::open(&a.dataset)
                .with_context(|| format!("opening {}", a.dataset.display()))?;
            let map = load_split(&scene, Split::Train, a.short_side)?;
            let cfg = ThumbnailConfig::default();
            let index = reloc_retrieval::thumbnail_index(map.iter().map(|m| &m.rgb), &cfg);
            let saved = SavedIndex {
                format: "reloc-index".into(),
                descriptor: cfg,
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
            let scene = reloc_data::open(&a.dataset)?;
            let queries = load_split(&scene, Split::Test, saved.short_side)?;
            let lists: Vec<serde_json::Value> = queries
                .iter()
                .map(|q| {
                    let top = saved.index.top_k(&thumbnail_descriptor(&q.rgb, &saved.descriptor), a.k);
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
