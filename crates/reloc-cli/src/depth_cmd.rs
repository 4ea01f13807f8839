//! `reloc depth`: sparse metric depth + dense relative prior → fused depth per training image.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::SeedableRng;
use rayon::prelude::*;
use reloc_data::depth_set::{self, DepthSet, DepthSetFrame};
use reloc_data::{load_depth, load_rgb_resized, Frame, Split};
use reloc_depth::dense::{DenseKind, FilePrior};
use reloc_depth::fuse::depth_error;
use reloc_depth::simulate::{simulate_prior, simulate_sparse, SimulationConfig};
use reloc_depth::sparse::depth_from_points;
use reloc_depth::{fuse, AlignConfig, DensePrior, EdgeAwareDensify};
use serde_json::json;

use crate::sheet::depth_image;

#[derive(Args, Debug, Clone)]
pub struct DepthArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Sparse metric depth: `dataset` (the frames' own depth: RGB-D, COLMAP dense maps, exact
    /// rendered depth), `simulate` (MVS-like sparsification of the frames' exact depth),
    /// `nvm:PATH` or `colmap:DIR` (SfM points observed by each image).
    #[arg(long, default_value = "dataset")]
    pub sparse: String,
    /// Dense relative prior: `densify` (built-in edge-aware densification), `simulate` (affine
    /// map of the exact inverse depth, blurred and noisy), `files:DIR` or `files:DIR:depth`
    /// (MiDaS/DPT outputs; inverse depth unless `:depth`), `onnx:MODEL.onnx[:WxH][:depth]` (run
    /// a user-supplied ONNX depth network in-process; needs the `onnx` cargo feature; input
    /// 384x384 and ImageNet normalisation unless given), `none` (sparse only).
    #[arg(long, default_value = "densify")]
    pub dense: String,
    #[arg(long)]
    pub out: PathBuf,
    /// Working resolution: short side in pixels (default: the images' own).
    #[arg(long)]
    pub short_side: Option<u32>,
    /// Which frames: `train` (default: what synthesis and training read), `test` or `all`.
    #[arg(long, value_enum, default_value_t = DepthSplit::Train)]
    pub split: DepthSplit,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The frames `reloc depth` processes.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthSplit {
    Train,
    Test,
    All,
}

impl DepthSplit {
    fn admits(self, split: Split) -> bool {
        match self {
            DepthSplit::All => true,
            DepthSplit::Train => split == Split::Train,
            DepthSplit::Test => split == Split::Test,
        }
    }
}

enum Sparse {
    Dataset,
    Simulate,
    Points(HashMap<String, Vec<Vector3<f64>>>),
}

fn stem(name: &str) -> String {
    reloc_data::name_stem(name).to_string()
}

fn sparse_source(spec: &str) -> Result<Sparse> {
    if spec == "dataset" {
        return Ok(Sparse::Dataset);
    }
    if spec == "simulate" {
        return Ok(Sparse::Simulate);
    }
    if let Some(p) = spec.strip_prefix("nvm:") {
        let m = reloc_data::nvm::read_nvm(std::path::Path::new(p))?;
        let mut map = HashMap::new();
        for (i, c) in m.cameras.iter().enumerate() {
            map.insert(
                stem(&c.name),
                reloc_depth::sparse::nvm_points_for_image(&m, i),
            );
        }
        return Ok(Sparse::Points(map));
    }
    if let Some(p) = spec.strip_prefix("colmap:") {
        let m = reloc_data::colmap::read_model(std::path::Path::new(p))?;
        let xyz: HashMap<u64, Vector3<f64>> = m.points.iter().map(|p| (p.id, p.xyz)).collect();
        let mut map = HashMap::new();
        for im in &m.images {
            let pts = im
                .points2d
                .iter()
                .filter_map(|q| q.point3d_id.and_then(|id| xyz.get(&id).copied()))
                .collect();
            map.insert(stem(&im.name), pts);
        }
        return Ok(Sparse::Points(map));
    }
    bail!("unknown --sparse `{spec}`: expected dataset, simulate, nvm:PATH or colmap:DIR")
}

pub fn run(args: &DepthArgs) -> Result<DepthSet> {
    let scene = crate::dataset::open(&args.dataset)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let frames: Vec<&Frame> = scene
        .frames
        .iter()
        .filter(|f| args.split.admits(f.split))
        .collect();
    if frames.is_empty() {
        bail!(
            "{}: no frames in split {:?}",
            args.dataset.display(),
            args.split
        );
    }
    let sparse = sparse_source(&args.sparse)?;
    let sim = SimulationConfig::default();
    let densify = EdgeAwareDensify::default();
    let external: Option<Box<dyn reloc_depth::DensePrior>> = external_prior(&args.dense)?;
    if !matches!(args.dense.as_str(), "densify" | "simulate" | "none") && external.is_none() {
        bail!(
            "unknown --dense `{}`: expected densify, simulate, files:DIR[:depth], onnx:MODEL[:WxH][:depth] or none",
            args.dense
        );
    }
    std::fs::create_dir_all(args.out.join("maps"))
        .with_context(|| format!("creating {}", args.out.display()))?;
    // Fused maps are written at 1 mm per unit (65 m range); see docs/formats.md.
    let scale_m = 0.001;
    let bar = ProgressBar::new(frames.len() as u64).with_message("fusing depth");
    let align = AlignConfig::default();
    let preview_step = (frames.len() / 6).max(1);
    let results: Vec<Result<(DepthSetFrame, Option<Vec<image::RgbImage>>)>> = frames
        .par_iter()
        .enumerate()
        .map(
            |(k, f)| -> Result<(DepthSetFrame, Option<Vec<image::RgbImage>>)> {
                let short = args
                    .short_side
                    .unwrap_or(f.camera.width.min(f.camera.height));
                let (rgb, cam) = load_rgb_resized(&f.image_path, &f.camera, short)?;
                let own = match &f.depth {
                    Some(d) => Some(load_depth(d)?.resized_nearest(cam.width, cam.height)),
                    None => None,
                };
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                    args.seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                let sparse_map = match &sparse {
                    Sparse::Dataset => own.clone().with_context(|| {
                        format!(
                            "{}: frame {} has no depth (--sparse dataset)",
                            args.dataset.display(),
                            f.name
                        )
                    })?,
                    Sparse::Simulate => {
                        let exact = own.as_ref().with_context(|| {
                            format!("frame {} has no exact depth to simulate from", f.name)
                        })?;
                        simulate_sparse(exact, &rgb, &sim, &mut rng)
                    }
                    Sparse::Points(map) => {
                        let pts = map
                            .get(&stem(&f.name))
                            .with_context(|| format!("frame {} is not in the SfM model", f.name))?;
                        depth_from_points(pts, &cam, &f.pose)
                    }
                };
                let prior = match (args.dense.as_str(), &external) {
                    ("none", _) => None,
                    ("densify", _) => Some(densify.predict(&f.name, &rgb, &sparse_map)?),
                    ("simulate", _) => {
                        let exact = own.as_ref().with_context(|| {
                            format!(
                                "frame {} has no exact depth to simulate a prior from",
                                f.name
                            )
                        })?;
                        Some(simulate_prior(exact, &sim, &mut rng))
                    }
                    (_, Some(ext)) => Some(ext.predict(&f.name, &rgb, &sparse_map)?),
                    _ => None,
                };
                let (fused, mut report) = match prior {
                    Some(p) => {
                        let (fused, rep) = fuse(&sparse_map, &p, &align)
                            .with_context(|| format!("fusing {}", f.name))?;
                        (fused, serde_json::to_value(&rep)?)
                    }
                    None => (
                        sparse_map.clone(),
                        json!({"sparse_fraction": sparse_map.valid_fraction()}),
                    ),
                };
                if let Some(exact) = &own {
                    if !matches!(sparse, Sparse::Dataset) || args.dense != "none" {
                        let (med, mean, cov) = depth_error(&fused, exact);
                        report["error_vs_dataset_depth"] =
                            json!({"median_rel": med, "mean_rel": mean, "coverage": cov});
                    }
                }
                let file = DepthSet::file_for(&f.name);
                let path = args.out.join(&file);
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                fused
                    .to_u16(scale_m)
                    .save(&path)
                    .with_context(|| format!("writing {}", path.display()))?;
                bar.inc(1);
                let tiles = (k % preview_step == 0)
                    .then(|| vec![rgb.clone(), depth_image(&sparse_map), depth_image(&fused)]);
                Ok((
                    DepthSetFrame {
                        name: f.name.clone(),
                        file,
                        camera: cam,
                        report,
                    },
                    tiles,
                ))
            },
        )
        .collect();
    bar.finish_and_clear();
    let mut set = DepthSet::new(scale_m, args.sparse.clone(), args.dense.clone());
    let mut failures = Vec::new();
    let mut rows = Vec::new();
    for r in results {
        match r {
            Ok((f, tiles)) => {
                set.frames.push(f);
                rows.extend(tiles);
            }
            Err(e) => failures.push(format!("{e:#}")),
        }
    }
    for f in failures.iter().take(10) {
        eprintln!("error: {f}");
    }
    if set.frames.is_empty() {
        bail!("no depth map could be made ({} failures)", failures.len());
    }
    depth_set::write(&args.out, &set)?;
    // Preview: colour | sparse depth | fused depth (near = red, far = blue, invalid = black).
    crate::sheet::contact_sheet(&rows).save(args.out.join("preview.png"))?;
    let med: Vec<f64> = set
        .frames
        .iter()
        .filter_map(|f| f.report["error_vs_dataset_depth"]["median_rel"].as_f64())
        .collect();
    let sparse_frac: Vec<f64> = set
        .frames
        .iter()
        .filter_map(|f| f.report["sparse_fraction"].as_f64())
        .collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    eprintln!(
        "depth: {} maps written to {} ({} failed); mean sparse fraction {:.3}; mean median relative error vs dataset depth {:.4}",
        set.frames.len(),
        args.out.display(),
        failures.len(),
        mean(&sparse_frac),
        mean(&med)
    );
    Ok(set)
}

/// The `files:` and `onnx:` priors of `--dense` (`None` for the built-in ones).
fn external_prior(spec: &str) -> Result<Option<Box<dyn reloc_depth::DensePrior>>> {
    if let Some(rest) = spec.strip_prefix("files:") {
        let (dir, kind) = match rest.strip_suffix(":depth") {
            Some(d) => (d, DenseKind::Depth),
            None => (rest, DenseKind::InverseDepth),
        };
        return Ok(Some(Box::new(FilePrior {
            dir: PathBuf::from(dir),
            kind,
        })));
    }
    if let Some(rest) = spec.strip_prefix("onnx:") {
        return onnx_prior(rest).map(Some);
    }
    Ok(None)
}

#[cfg(feature = "onnx")]
fn onnx_prior(rest: &str) -> Result<Box<dyn reloc_depth::DensePrior>> {
    use reloc_depth::onnx::{OnnxPrior, OnnxPriorConfig};
    let mut cfg = OnnxPriorConfig::default();
    let mut parts: Vec<&str> = rest.split(':').collect();
    if parts.last() == Some(&"depth") && parts.len() > 1 {
        cfg.kind = DenseKind::Depth;
        parts.pop();
    }
    if let Some(size) = parts
        .last()
        .and_then(|p| crate::world_cmd::parse_size(p).ok())
    {
        (cfg.input_width, cfg.input_height) = size;
        parts.pop();
    }
    let path = PathBuf::from(parts.join(":"));
    Ok(Box::new(OnnxPrior::load(&path, cfg)?))
}

#[cfg(not(feature = "onnx"))]
fn onnx_prior(_rest: &str) -> Result<Box<dyn reloc_depth::DensePrior>> {
    bail!("--dense onnx:… needs reloc built with the `onnx` feature: cargo build --release -p reloc-cli --features onnx")
}
