//! Fused depth for every frame of a split (paper Sec. 3.2): sparse metric depth (the dataset's,
//! simulated, or SfM points) aligned with a dense relative prior by scale and shift, written as
//! a depth set (`depth.json` + 16-bit PNG maps, docs/formats.md) with a preview sheet.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Vector3;
use rand::SeedableRng;
use rayon::prelude::*;
use reloc_data::depth_set::{self, DepthSet, DepthSetFrame};
use reloc_data::DepthPng;
use reloc_data::{load_frame_depth, load_rgb_resized, Frame, Scene};
use reloc_depth::dense::FilePrior;
use reloc_depth::fuse::depth_error;
use reloc_depth::simulate::{simulate_prior, simulate_sparse, SimulationConfig};
use reloc_depth::sparse::depth_from_points;
use reloc_depth::{fuse, AlignConfig, DensePrior, EdgeAwareDensify};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::error::{bail, fs, Context, Result};
use crate::options::{DenseSource, FrameSplit, SparseSource};
use crate::sheet::depth_image;
use crate::Progress;

/// Options of the depth stage.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DepthOptions {
    pub sparse: SparseSource,
    pub dense: DenseSource,
    /// Working resolution: short side in pixels (`None`: the images' own).
    pub short_side: Option<u32>,
    /// Which frames (`Train`: what synthesis and training read).
    pub split: FrameSplit,
    pub seed: u64,
    /// Frames whose names cannot name a file safely (`reloc_data::safe_path`), or whose image
    /// or depth cannot be read, are skipped and listed in [`DepthOutcome::skipped`] instead of
    /// stopping the stage (fusion failures on readable files are counted either way).
    #[serde(default)]
    pub skip_bad: bool,
}

/// What the depth stage made.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DepthOutcome {
    /// Maps written.
    pub maps: usize,
    /// One message per frame that failed.
    pub failures: Vec<String>,
    /// With `skip_bad`: one message per frame skipped for its name or an unreadable file.
    #[serde(default)]
    pub skipped: Vec<String>,
    /// Mean fraction of pixels with sparse depth.
    #[serde(with = "reloc_geometry::json_f64")]
    pub mean_sparse_fraction: f64,
    /// Mean over frames of the median relative error against the dataset's own depth (NaN when
    /// the frames have none).
    #[serde(with = "reloc_geometry::json_f64")]
    pub mean_median_rel_error: f64,
}

/// One frame's depth-set record and its preview tiles (every `preview_step`-th frame).
type Made = (DepthSetFrame, Option<Vec<image::RgbImage>>);

/// Why a frame has no map: its image or depth could not be read (a bad file: the stage stops,
/// or with `skip_bad` lists it), its map could not be written (the stage stops: a full disk is
/// not a bad frame), or fusing failed on good files (counted in `failures`).
enum Failure {
    File(crate::PipelineError),
    Write(crate::PipelineError),
    Frame(crate::PipelineError),
}

impl Failure {
    fn file(e: reloc_data::DataError) -> Self {
        Self::File(e.into())
    }
}

pub(crate) enum Sparse {
    Dataset,
    Simulate,
    /// The SfM points each image observes, by the image name's stem.
    Points(HashMap<String, Vec<Vector3<f64>>>),
}

pub(crate) fn stem(name: &str) -> String {
    reloc_data::name_stem(name).to_string()
}

pub(crate) fn sparse_source(spec: &SparseSource) -> Result<Sparse> {
    let p = match spec {
        SparseSource::Dataset => return Ok(Sparse::Dataset),
        SparseSource::Simulate => return Ok(Sparse::Simulate),
        SparseSource::Kapture(dir) => {
            let seen = reloc_data::kapture::read_reconstruction_points(dir)?;
            return Ok(Sparse::Points(
                seen.into_iter()
                    .map(|(name, pts)| (stem(&name), pts))
                    .collect(),
            ));
        }
        SparseSource::Nvm(p) | SparseSource::Colmap(p) => p,
    };
    if let SparseSource::Nvm(_) = spec {
        let m = reloc_data::nvm::read_nvm(p)?;
        let mut map = HashMap::new();
        for (i, c) in m.cameras.iter().enumerate() {
            map.insert(
                stem(&c.name),
                reloc_depth::sparse::nvm_points_for_image(&m, i),
            );
        }
        return Ok(Sparse::Points(map));
    }
    {
        let m = reloc_data::colmap::read_model(p)?;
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
        Ok(Sparse::Points(map))
    }
}

/// What fusing one frame needs (shared by the worker threads).
struct Fuser<'a> {
    scene: &'a Scene,
    args: &'a DepthOptions,
    out: &'a Path,
    /// The dataset, as errors name it.
    source: &'a str,
    sparse: Sparse,
    sim: SimulationConfig,
    densify: EdgeAwareDensify,
    external: Option<Box<dyn reloc_depth::DensePrior>>,
    align: AlignConfig,
    /// Metres per unit of the written 16-bit maps.
    scale_m: f64,
    /// Every `preview_step`-th frame goes into the preview sheet.
    preview_step: usize,
    progress: &'a dyn Progress,
}

impl Fuser<'_> {
    /// Reads frame `k`'s files (an error here is a bad file, which stops the stage), fuses and
    /// writes its map.
    fn frame(&self, k: usize, f: &Frame) -> std::result::Result<Made, Failure> {
        let short = self
            .args
            .short_side
            .unwrap_or(f.camera.width.min(f.camera.height));
        let (rgb, cam) =
            load_rgb_resized(&f.image_path, &f.camera, short).map_err(Failure::file)?;
        let own = match &f.depth {
            Some(_) => Some(
                load_frame_depth(f)
                    .map_err(Failure::file)?
                    .resized_nearest(cam.width, cam.height),
            ),
            None => None,
        };
        self.fuse(k, f, &rgb, cam, own.as_ref())
            .map_err(|e| match e {
                crate::PipelineError::Io { .. } | crate::PipelineError::Image { .. } => {
                    Failure::Write(e)
                }
                e => Failure::Frame(e),
            })
    }

    /// The sparse map of frame `f` from the configured source.
    fn sparse_map(
        &self,
        f: &Frame,
        rgb: &image::RgbImage,
        cam: &reloc_geometry::PinholeCamera,
        own: Option<&reloc_geometry::DepthMap>,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<reloc_geometry::DepthMap> {
        Ok(match &self.sparse {
            Sparse::Dataset => own.cloned().with_context(|| {
                format!(
                    "{}: frame {} has no depth (--sparse dataset)",
                    self.scene.root.display(),
                    f.name
                )
            })?,
            Sparse::Simulate => {
                let exact = own.with_context(|| {
                    format!("frame {} has no exact depth to simulate from", f.name)
                })?;
                simulate_sparse(exact, rgb, &self.sim, rng)
            }
            Sparse::Points(map) => {
                let pts = map
                    .get(&stem(&f.name))
                    .with_context(|| format!("frame {} is not in the SfM model", f.name))?;
                depth_from_points(pts, cam, &f.pose)
            }
        })
    }

    /// Fuses frame `k` (sparse map, dense prior, alignment), writes its map and reports it.
    fn fuse(
        &self,
        k: usize,
        f: &Frame,
        rgb: &image::RgbImage,
        cam: reloc_geometry::PinholeCamera,
        own: Option<&reloc_geometry::DepthMap>,
    ) -> Result<Made> {
        let args = self.args;
        let mut rng =
            rand_chacha::ChaCha8Rng::seed_from_u64(reloc_geometry::seed::mix(args.seed, k as u64));
        let sparse_map = self.sparse_map(f, rgb, &cam, own, &mut rng)?;
        let prior = match (&args.dense, &self.external) {
            (DenseSource::None, _) => None,
            (DenseSource::Densify, _) => Some(self.densify.predict(&f.name, rgb, &sparse_map)?),
            (DenseSource::Simulate, _) => {
                let exact = own.with_context(|| {
                    format!(
                        "frame {} has no exact depth to simulate a prior from",
                        f.name
                    )
                })?;
                Some(simulate_prior(exact, &self.sim, &mut rng))
            }
            (_, Some(ext)) => Some(ext.predict(&f.name, rgb, &sparse_map)?),
            _ => None,
        };
        let (fused, mut report) = match prior {
            Some(p) => {
                let (fused, rep) = fuse(&sparse_map, &p, &self.align)
                    .with_context(|| format!("fusing {}", f.name))?;
                (fused, serde_json::to_value(&rep).unwrap_or_default())
            }
            None => (
                sparse_map.clone(),
                json!({"sparse_fraction": sparse_map.valid_fraction()}),
            ),
        };
        if let Some(exact) = own {
            if !matches!(self.sparse, Sparse::Dataset) || args.dense != DenseSource::None {
                let (med, mean, cov) = depth_error(&fused, exact);
                report["error_vs_dataset_depth"] =
                    json!({"median_rel": med, "mean_rel": mean, "coverage": cov});
            }
        }
        let file = DepthSet::file_for(&f.name);
        let path = reloc_data::safe_path::output_path(self.out, &file, self.source)?;
        fs::save_image(&fused.to_u16(self.scale_m), &path)?;
        self.progress.inc();
        let tiles = k
            .is_multiple_of(self.preview_step)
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
    }
}

/// Fuses depth for the frames of `scene` that `args.split` admits and writes the depth set into
/// `out` (`depth.json`, `maps/`, `preview.png`: colour | sparse | fused).
pub fn run(
    scene: &Scene,
    args: &DepthOptions,
    out: &Path,
    progress: &dyn Progress,
) -> Result<DepthOutcome> {
    let admitted: Vec<&Frame> = scene
        .frames
        .iter()
        .filter(|f| args.split.admits(f.split))
        .collect();
    // Every map's path, from the frame's name, checked before any work: a name from the dataset
    // never chooses where the map is written, and two frames never write one file.
    let source = scene.root.display().to_string();
    let mut names = reloc_data::safe_path::OutputNames::default();
    let mut frames: Vec<&Frame> = Vec::with_capacity(admitted.len());
    let mut skipped = Vec::new();
    for f in admitted {
        let file = DepthSet::file_for(&f.name);
        let checked = reloc_data::safe_path::check_name(&f.name, &source)
            .and_then(|()| reloc_data::safe_path::output_path(out, &file, &source))
            .and_then(|p| names.claim(&p, &f.name, &source));
        match checked {
            Ok(()) => frames.push(f),
            Err(e) if args.skip_bad => skipped.push(e.to_string()),
            Err(e) => return Err(e.into()),
        }
    }
    if frames.is_empty() {
        bail!(
            "{}: no frames in split {:?}",
            scene.root.display(),
            args.split
        );
    }
    let fuser = Fuser {
        scene,
        args,
        out,
        source: &source,
        sparse: sparse_source(&args.sparse)?,
        sim: SimulationConfig::default(),
        densify: EdgeAwareDensify::default(),
        external: external_prior(&args.dense)?,
        align: AlignConfig::default(),
        // Fused maps are written at 1 mm per unit (65 m range); see docs/formats.md.
        scale_m: 0.001,
        preview_step: (frames.len() / 6).max(1),
        progress,
    };
    let scale_m = fuser.scale_m;
    // The manifest is written last; an earlier one goes first, so that a run killed while it
    // rewrites the maps never leaves a manifest beside half-written maps.
    fs::remove_file_if_present(&out.join(depth_set::MANIFEST))?;
    fs::create_dir_all(&out.join("maps"))?;
    progress.start("fusing depth", frames.len() as u64);
    let results: Vec<std::result::Result<Made, Failure>> = frames
        .par_iter()
        .enumerate()
        .map(|(k, f)| fuser.frame(k, f))
        .collect();
    progress.finish();
    let mut set = DepthSet::new(scale_m, args.sparse.to_string(), args.dense.to_string());
    let mut failures = Vec::new();
    let mut rows = Vec::new();
    for r in results {
        match r {
            Ok((f, tiles)) => {
                set.frames.push(f);
                rows.extend(tiles);
            }
            Err(Failure::Frame(e)) => failures.push(format!("{e:#}")),
            Err(Failure::Write(e)) => return Err(e),
            Err(Failure::File(e)) if args.skip_bad => skipped.push(e.to_string()),
            // The first bad file in frame order; no manifest is written.
            Err(Failure::File(e)) => return Err(e),
        }
    }
    if set.frames.is_empty() {
        bail!("no depth map could be made ({} failures)", failures.len());
    }
    depth_set::write(out, &set)?;
    // Preview: colour | sparse depth | fused depth (near = red, far = blue, invalid = black).
    fs::save_image(
        &crate::sheet::contact_sheet(&rows),
        &out.join("preview.png"),
    )?;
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
    Ok(DepthOutcome {
        maps: set.frames.len(),
        failures,
        skipped,
        mean_sparse_fraction: mean(&sparse_frac),
        mean_median_rel_error: mean(&med),
    })
}

/// The `files:` and `onnx:` priors of `--dense` (`None` for the built-in ones).
fn external_prior(spec: &DenseSource) -> Result<Option<Box<dyn reloc_depth::DensePrior>>> {
    Ok(match spec {
        DenseSource::Files { dir, kind } => Some(Box::new(FilePrior {
            dir: dir.clone(),
            kind: *kind,
        })),
        DenseSource::Onnx { model, size, kind } => Some(onnx_prior(model, *size, *kind)?),
        DenseSource::Densify | DenseSource::Simulate | DenseSource::None => None,
    })
}

#[cfg(feature = "onnx")]
fn onnx_prior(
    model: &Path,
    size: Option<(u32, u32)>,
    kind: reloc_depth::dense::DenseKind,
) -> Result<Box<dyn reloc_depth::DensePrior>> {
    use reloc_depth::onnx::{OnnxPrior, OnnxPriorConfig};
    let mut cfg = OnnxPriorConfig {
        kind,
        ..OnnxPriorConfig::default()
    };
    if let Some(size) = size {
        (cfg.input_width, cfg.input_height) = size;
    }
    Ok(Box::new(OnnxPrior::load(model, cfg)?))
}

#[cfg(not(feature = "onnx"))]
fn onnx_prior(
    _model: &Path,
    _size: Option<(u32, u32)>,
    _kind: reloc_depth::dense::DenseKind,
) -> Result<Box<dyn reloc_depth::DensePrior>> {
    bail!("--dense onnx:… needs reloc built with the `onnx` feature: cargo build --release -p reloc-cli --features onnx")
}
