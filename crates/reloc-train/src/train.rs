//! The training loop.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use reloc_geometry::{rotation_error_deg, translation_error_m};
use reloc_model::import::{load_safetensors, save_safetensors};
use reloc_synth::{SynthEngine, WarpBuffers};
use serde::{Deserialize, Serialize};

use crate::loss::pose_loss_over;
use crate::pairs::{draw_pairs, make_sample, pair_index, pair_targets, real_pairs, Sample};
use crate::parallel::Placement;
use crate::predict::{predict_relative, Predictor, Take};
use crate::tensor::{images_to_data, rows_to_tensor, to_vec};
use crate::{SynthMode, TrainConfig, TrainError, TranslationFrame};

/// One epoch's line of `metrics.jsonl`. Values that are not numbers (no validation pairs, a
/// diverged loss) are written as JSON `null` (NaN) or `"inf"` and read back as they were
/// ([`reloc_geometry::json_f64`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub lr: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub loss: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub loss_quaternion: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub loss_translation_m: f64,
    pub synthetic_fraction: f64,
    pub usable_fraction: f64,
    pub seconds: f64,
    pub pairs_per_second: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub val_median_translation_m: f64,
    #[serde(with = "reloc_geometry::json_f64")]
    pub val_median_rotation_deg: f64,
}

/// `state.json` beside the checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    pub epochs_completed: usize,
    /// Network input size (the training views' size).
    #[serde(default)]
    pub input_width: u32,
    #[serde(default)]
    pub input_height: u32,
    pub mode: SynthMode,
    pub config: TrainConfig,
    /// The ImageNet weights the backbone started from (when `config.pretrained`).
    #[serde(default)]
    pub backbone_weights: Option<WeightsUsed>,
}

/// A weights file a run started from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WeightsUsed {
    pub path: String,
    pub sha256: String,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct TrainOutcome {
    pub checkpoint: PathBuf,
    pub metrics: Vec<EpochMetrics>,
    pub real_pairs: usize,
    /// With `feature_cache`: whether the real views' features came from it (else computed).
    pub features_from_cache: bool,
    /// What the caller should tell the user (e.g. a resume without optimiser state).
    pub warnings: Vec<String>,
}

/// `v` as pretty JSON for the file `path`; a value that cannot be serialised is an error naming
/// the file (never an empty file committed in its place).
fn json_for<T: serde::Serialize>(v: &T, path: &Path) -> Result<String, TrainError> {
    serde_json::to_string_pretty(v).map_err(|e| io(path, format!("cannot serialise: {e}")))
}

fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Train a relative pose model on the engine's training views (already at the working
/// resolution) and write `checkpoint.safetensors` (eval-mode weights), `state.json`,
/// `config.json` and `metrics.jsonl` (one line per epoch) into `out`, plus the
/// training state needed to resume (`resume/model-E.bpk`, `resume/optim-E.bpk`: burnpack files
/// of the weights with their parameter ids and of the Adam moments and step counts).
///
/// With `resume`, a run continues after the last completed epoch and ends exactly where an
/// uninterrupted run of the same seed ends (tested with SIGKILL in `reloc-cli`): the data of
/// every epoch is drawn from an RNG seeded by `(seed, epoch)`, the backend RNG (dropout) is
/// re-seeded the same way at each epoch start, and the optimiser state is restored. Every epoch
/// is committed by writing its files first and renaming `state.json` last, so a kill at any
/// moment leaves a consistent last epoch.
/// `progress(epoch, step, steps, loss)` is called after every step.
///
/// `placement` holds the plain (non-autodiff) devices to train on: `Device::flex()` (CPU) or
/// GPU devices from [`crate::select_device`]; with several devices, or several machines, each
/// trains a replica on its shard of every batch and the gradients are all-reduced
/// ([`crate::parallel`]). `backbone_weights`: torchvision's ImageNet file for the backbone,
/// required when `cfg.pretrained` (see `reloc_model::weights::find`).
#[allow(clippy::too_many_arguments)] // one call site per front end; a struct would only rename them
pub fn train(
    engine: &SynthEngine,
    cfg: &TrainConfig,
    mode: SynthMode,
    out: &Path,
    resume: bool,
    placement: &Placement,
    backbone_weights: Option<&Path>,
    feature_cache: Option<&Path>,
    progress: &(dyn Fn(usize, usize, usize, f64) + Sync),
) -> Result<TrainOutcome, TrainError> {
    placement.check(cfg.batch_size)?;
    if cfg.model.head.needs_nn_geometry() {
        if cfg.freeze_backbone != reloc_model::Freeze::All {
            return Err(TrainError::Invalid(
                "the correspondence head trains on cached features: set freeze_backbone to all (--freeze-backbone all)".into(),
            ));
        }
        if cfg.translation_frame != TranslationFrame::NnCamera {
            return Err(TrainError::Invalid(
                "the correspondence head gives the translation in the NN camera's frame: set translation_frame to nn_camera".into(),
            ));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let views = &engine.views;
    if views.len() < 2 {
        return Err(TrainError::Invalid("need at least 2 training views".into()));
    }
    // The network's input size: the training views' size times `input_scale`.
    let (w, h) = cfg.input_size(views[0].rgb.dimensions());
    let index = pair_index(views, &cfg.pair_retrieval);
    let pairs = real_pairs(views, &index, cfg);
    if pairs.pairs.is_empty() {
        return Err(TrainError::Invalid(
            "no real training pairs (check max_pair_distance_l1_m)".into(),
        ));
    }
    let config_path = out.join("config.json");
    reloc_data::reloc_layout::write_atomic(
        &config_path,
        json_for(&(cfg, mode), &config_path)?.as_bytes(),
    )?;
    let base_device = placement.devices[0].clone();
    let device = base_device.clone().autodiff();
    device.seed(cfg.seed);
    let mut model = cfg.model.init(&device)?;
    let weights_used = match (cfg.pretrained, backbone_weights) {
        (false, _) => None,
        (true, None) => {
            return Err(TrainError::Invalid(format!(
                "the config starts {} from ImageNet weights (pretrained = true) but no weights file was given",
                cfg.model.backbone.torchvision_name()
            )))
        }
        (true, Some(p)) => {
            reloc_model::import::load_torchvision_backbone(&mut model.backbone, p)?;
            let sha256 = reloc_model::weights::sha256_file(p)
                .map_err(|e| TrainError::Invalid(e.to_string()))?;
            Some(WeightsUsed {
                path: p.display().to_string(),
                sha256,
            })
        }
    };
    let refreeze = |m: reloc_model::RelativePoseModel| refrozen(m, cfg.freeze_backbone);
    model = refreeze(model);
    let ckpt = out.join("checkpoint.safetensors");
    let state_path = out.join("state.json");
    let mut warnings = Vec::new();
    let (start_epoch, mut metrics, mut model, optim) = recover(
        out,
        resume,
        model,
        // burn's Adam, fused into one pass per parameter on the CPU (`reloc_model::optim`).
        reloc_model::optim::FusedAdam::module_optimizer(),
        cfg.freeze_backbone,
        &mut warnings,
    )?;
    if cfg.bn_eval_after_first_drop && start_epoch >= cfg.lr_step_epochs {
        model = refreeze(model.into_eval_mode_training());
    }
    // Replica d > 0: replica 0's weights and optimiser state on its own device.
    let peers = if placement.is_parallel() {
        crate::parallel::register(placement)?
            .into_iter()
            .map(Some)
            .collect()
    } else {
        vec![None]
    };
    let first_peer = placement.first_peer();
    let mut replicas: Vec<Replica> = placement
        .devices
        .iter()
        .zip(peers)
        .enumerate()
        .map(|(d, (dev, peer))| {
            let device = dev.clone().autodiff();
            Replica {
                model: if d == 0 {
                    model.clone()
                } else {
                    model.clone().fork(&device)
                },
                optim: optim.clone(),
                device,
                peer_index: first_peer + d,
                peer,
            }
        })
        .collect();
    drop((model, optim));
    let steps = cfg.steps_for(pairs.pairs.len());
    // A frozen backbone runs once per image: real views now, synthetic views per pool.
    let cached = cfg.freeze_backbone == reloc_model::Freeze::All;
    let (real_features, features_from_cache) = if cached {
        real_view_features(
            cfg,
            views,
            &replicas[0].model.fold_batchnorm(),
            weights_used.as_ref(),
            (w, h),
            feature_cache,
            &base_device,
        )?
    } else {
        (crate::cached::FeatureStore::default(), false)
    };
    // The correspondence head reads each NN's cell geometry from its row.
    let geometry = cfg.model.head.needs_nn_geometry();
    let real_features = if geometry {
        real_features.with_geometry(|i, grid| {
            Some(crate::cells::cell_geometry(
                &views[i].depth,
                &views[i].camera,
                grid,
            ))
        })
    } else {
        real_features
    };
    let ctx = Run {
        engine,
        cfg,
        mode,
        out,
        base_device: &base_device,
        size: (w, h),
        pairs: &pairs,
        ckpt: &ckpt,
        state_path: &state_path,
    };
    let refresh = cfg.pool_refresh_epochs.max(1);
    // The frozen backbone's cache key: the pools' rotated copies go through the cache too.
    let cache_key = crate::predict::frozen_features_key(
        cfg,
        weights_used.as_ref().map(|u| u.sha256.as_str()),
        w,
        h,
    );
    let mut pool: Option<(usize, crate::cached::SynthPool)> = None;
    for epoch in start_epoch..cfg.epochs {
        if cfg.bn_eval_after_first_drop && epoch == cfg.lr_step_epochs && epoch > 0 {
            for r in &mut replicas {
                r.model = refreeze(r.model.clone().into_eval_mode_training());
            }
        }
        let lr = cfg.lr_at(epoch);
        let t0 = Instant::now();
        let epoch_seed = reloc_geometry::seed::mix(cfg.seed, epoch as u64 + 1);
        let mut rng = ChaCha8Rng::seed_from_u64(epoch_seed);
        for r in &replicas {
            // Dropout masks of this epoch: replica 0 as a single-device run, the others their own.
            let s = epoch_seed.rotate_left(17);
            r.device.seed(match r.peer_index {
                0 => s,
                g => reloc_geometry::seed::mix(s, g as u64),
            });
        }
        if cached && pool.as_ref().map(|p| p.0) != Some(epoch / refresh) {
            let round = epoch / refresh;
            let pool_seed = reloc_geometry::seed::mix_second(cfg.seed, round as u64 + 1);
            pool = Some((
                round,
                crate::cached::build_pool(
                    engine,
                    &replicas[0].model.fold_batchnorm(),
                    mode,
                    pool_seed,
                    cfg.fill_holes,
                    (w, h),
                    geometry,
                    feature_cache.zip(cache_key.as_deref()),
                    &base_device,
                )?,
            ));
        }
        let (r, sums) = run_epoch(
            &ctx,
            replicas,
            placement.peers(),
            epoch,
            steps,
            lr,
            &mut rng,
            pool.as_ref().map(|p| &p.1),
            &real_features,
            progress,
        )?;
        replicas = r;
        let secs = t0.elapsed().as_secs_f64();
        // Validation on held-out real pairs: relative pose → absolute pose → errors.
        let model = &replicas[0].model;
        let (vt, vr) = validate(&ctx, model, cached.then_some(&real_features));
        let m = EpochMetrics {
            epoch,
            lr,
            loss: sums.loss / steps as f64,
            loss_quaternion: sums.quaternion / steps as f64,
            loss_translation_m: sums.translation_m / steps as f64,
            synthetic_fraction: sums.synthetic as f64 / sums.samples.max(1) as f64,
            usable_fraction: sums.usable as f64 / sums.samples.max(1) as f64,
            seconds: secs,
            pairs_per_second: sums.samples as f64 / secs.max(1e-9),
            val_median_translation_m: vt,
            val_median_rotation_deg: vr,
        };
        metrics.push(m);
        commit(
            &ctx,
            model,
            &replicas[0].optim,
            epoch,
            &metrics,
            &weights_used,
        )?;
    }
    let peers: Vec<_> = replicas.into_iter().filter_map(|r| r.peer).collect();
    if !peers.is_empty() {
        crate::parallel::finish(peers)?;
    }
    Ok(TrainOutcome {
        checkpoint: ckpt,
        metrics,
        real_pairs: pairs.pairs.len(),
        features_from_cache,
        warnings,
    })
}

/// The frozen backbone's features of the real views, computed once (from the disk cache in
/// `feature_cache` when it holds them: the second value says so).
fn real_view_features(
    cfg: &TrainConfig,
    views: &[reloc_synth::TrainingView],
    model: &reloc_model::RelativePoseModel,
    weights_used: Option<&WeightsUsed>,
    (w, h): (u32, u32),
    feature_cache: Option<&Path>,
    device: &Device,
) -> Result<(crate::cached::FeatureStore, bool), TrainError> {
    let imgs: Vec<&image::RgbImage> = views.iter().map(|v| &v.rgb).collect();
    let key =
        crate::predict::frozen_features_key(cfg, weights_used.map(|u| u.sha256.as_str()), w, h);
    Ok(match (feature_cache, key) {
        (Some(dir), Some(key)) => {
            crate::cached::pooled_features_cached(dir, &key, model, &imgs, w, h, device)?
        }
        _ => (
            crate::cached::pooled_features(model, &imgs, w, h, device),
            false,
        ),
    })
}

/// What one training run holds fixed across its epochs.
struct Run<'a> {
    engine: &'a SynthEngine,
    cfg: &'a TrainConfig,
    mode: SynthMode,
    out: &'a Path,
    /// The plain device replica 0 runs inference on (validation).
    base_device: &'a Device,
    /// The network's input size.
    size: (u32, u32),
    pairs: &'a crate::pairs::PairSet,
    ckpt: &'a Path,
    state_path: &'a Path,
}

/// Sums over one epoch's steps.
#[derive(Default)]
struct EpochSums {
    loss: f64,
    quaternion: f64,
    translation_m: f64,
    synthetic: usize,
    usable: usize,
    samples: usize,
}

/// The model with its backbone frozen as `freeze` says.
fn refrozen(
    mut m: reloc_model::RelativePoseModel,
    freeze: reloc_model::Freeze,
) -> reloc_model::RelativePoseModel {
    m.backbone = m.backbone.apply_freeze(freeze);
    m
}

/// Recover: with `resume` and a committed run in `out`, the model, the optimiser and the
/// metrics of its last committed epoch (and that epoch count); else a clean start (old metrics
/// and resume files removed) with `model` and `optim` as given.
fn recover(
    out: &Path,
    resume: bool,
    mut model: reloc_model::RelativePoseModel,
    mut optim: burn::optim::ModuleOptimizer,
    freeze: reloc_model::Freeze,
    warnings: &mut Vec<String>,
) -> Result<
    (
        usize,
        Vec<EpochMetrics>,
        reloc_model::RelativePoseModel,
        burn::optim::ModuleOptimizer,
    ),
    TrainError,
> {
    let ckpt = out.join("checkpoint.safetensors");
    let state_path = out.join("state.json");
    let refreeze = |m: reloc_model::RelativePoseModel| refrozen(m, freeze);
    let mut start_epoch = 0;
    let mut metrics: Vec<EpochMetrics> = Vec::new();
    if resume && state_path.is_file() && !ckpt.is_file() {
        return Err(TrainError::Invalid(format!(
            "--resume: {} exists but {} does not; refusing to start over in a folder that holds a run",
            state_path.display(),
            ckpt.display()
        )));
    }
    if resume && state_path.is_file() && ckpt.is_file() {
        start_epoch = read_state(out)?.epochs_completed;
        let (model_path, optim_path) = resume_paths(out, start_epoch);
        if model_path.is_file() && optim_path.is_file() {
            model = refreeze(
                model
                    .try_load_file(&model_path)
                    .map_err(|e| io(&model_path, e))?,
            );
            optim = optim.load(&optim_path).map_err(|e| io(&optim_path, e))?;
            // A kill between the checkpoint's rename and the state's commit can leave a newer
            // inference checkpoint beside the committed state, and files of other epochs in
            // `resume/`: make both agree with the committed epoch again.
            write_checkpoint(&model.valid(), &ckpt)?;
            if let Ok(entries) = std::fs::read_dir(out.join("resume")) {
                for e in entries.flatten() {
                    let p = e.path();
                    if p != model_path && p != optim_path {
                        let _ = std::fs::remove_file(p);
                    }
                }
            }
        } else {
            // A folder from before the resume files existed: weights only, Adam restarts.
            warnings.push(format!(
                "{} has no optimiser state for epoch {start_epoch}; resuming from the weights with fresh Adam moments",
                out.display()
            ));
            load_safetensors(&mut model, &ckpt)?;
        }
        // Keep only the committed epochs' lines (a kill may have left one more).
        metrics = read_metrics(out)?
            .into_iter()
            .filter(|m| m.epoch < start_epoch)
            .collect();
        write_metrics(out, &metrics)?;
    } else {
        let _ = std::fs::remove_file(out.join("metrics.jsonl"));
        let _ = std::fs::remove_dir_all(out.join("resume"));
    }
    Ok((start_epoch, metrics, model, optim))
}

/// One model replica on its device, with its optimiser and, in a data-parallel run, its
/// burn-collective peer.
struct Replica {
    model: reloc_model::RelativePoseModel,
    optim: burn::optim::ModuleOptimizer,
    /// The autodiff device the replica trains on.
    device: Device,
    /// Its shard of every batch among all the run's peers ([`crate::parallel::shard_range`]).
    peer_index: usize,
    peer: Option<crate::parallel::Peer>,
}

/// One step's batch on the host: every sample's network inputs (cached features with a
/// frozen backbone, else images), targets and loss weights. Replicas take their rows.
struct HostBatch {
    q: Vec<f32>, // [B, C, H, W] flattened
    n: Vec<f32>, // [B, C, H, W] flattened
    /// One sample's `[C, H, W]`.
    dims: [usize; 3],
    /// Cached backbone features (run the head alone) rather than images.
    pooled: bool,
    targets: Vec<([f32; 3], [f32; 4])>,
    weights: Vec<[f32; 1]>,
    /// Σ weights over the whole batch (Eq. 3's normaliser for every shard).
    weight: f32,
}

impl HostBatch {
    /// Rows `rows` of `values` as a `[rows, C, H, W]` tensor on `device`.
    fn rows(&self, values: &[f32], rows: &std::ops::Range<usize>, device: &Device) -> Tensor<4> {
        let [c, h, w] = self.dims;
        let per = c * h * w;
        Tensor::from_data(
            TensorData::new(
                values[rows.start * per..rows.end * per].to_vec(),
                [rows.len(), c, h, w],
            ),
            device,
        )
    }
}

/// What one replica's shard gave: Σ over the whole run's shards of Eq. 3's weighted terms
/// (after the all-reduce): the loss, and the weighted sums of the quaternion and translation
/// L1 terms.
struct StepSums {
    loss: f64,
    quaternion: f64,
    translation_m: f64,
}

/// One epoch's steps: batches drawn from `rng`, on cached features when a pool is given (frozen
/// backbone), else on synthesised images, each split over the replicas (one thread each when
/// there are several); `progress` after every step.
#[allow(clippy::too_many_arguments)]
fn run_epoch(
    ctx: &Run,
    mut replicas: Vec<Replica>,
    peers: usize,
    epoch: usize,
    steps: usize,
    lr: f64,
    rng: &mut ChaCha8Rng,
    pool: Option<&crate::cached::SynthPool>,
    real_features: &crate::cached::FeatureStore,
    progress: &(dyn Fn(usize, usize, usize, f64) + Sync),
) -> Result<(Vec<Replica>, EpochSums), TrainError> {
    let Run {
        engine,
        cfg,
        mode,
        pairs,
        size: (w, h),
        ..
    } = *ctx;
    let mut sums = EpochSums::default();
    for step in 0..steps {
        let chosen = draw_pairs(&pairs.pairs, cfg.batch_size, rng);
        // Inputs of the batch and, per sample, (query pose, NN pose, weight, synthetic): cached
        // features with a frozen backbone, else images.
        let (q, n, dims, labels) = if let Some(pool) = pool {
            let samples: Vec<crate::cached::CachedSample> = chosen
                .iter()
                .map(|(pair, s)| {
                    let mut r = ChaCha8Rng::seed_from_u64(*s);
                    crate::cached::make_cached_sample(
                        engine,
                        pool,
                        *pair,
                        mode,
                        epoch,
                        cfg.epochs,
                        cfg.model.head.needs_nn_geometry(),
                        &mut r,
                    )
                })
                .collect();
            let qs: Vec<_> = samples.iter().map(|s| s.query).collect();
            let ns: Vec<_> = samples.iter().map(|s| s.nn).collect();
            let q = crate::cached::gather_rows(real_features, pool, &qs).concat(); // [B, C, gh, gw]
            let n = crate::cached::gather_rows(real_features, pool, &ns).concat(); // [B, C, gh, gw]
            let labels: Vec<Label> = samples
                .iter()
                .map(|s| (s.query_pose, s.nn_pose, s.weight, s.synthetic))
                .collect();
            (q, n, real_features.dims, labels)
        } else {
            let samples: Vec<Sample> = chosen
                .par_iter()
                .map_init(WarpBuffers::default, |bufs, (pair, s)| {
                    let mut r = ChaCha8Rng::seed_from_u64(*s);
                    make_sample(
                        engine,
                        *pair,
                        mode,
                        epoch,
                        cfg.epochs,
                        &mut r,
                        bufs,
                        cfg.fill_holes,
                    )
                })
                .collect();
            let qi: Vec<&image::RgbImage> = samples.iter().map(|s| &s.query).collect();
            let ni: Vec<&image::RgbImage> = samples.iter().map(|s| &s.nn).collect();
            let q = images_to_data(&qi, w, h, Some((cfg.colour_jitter, &mut *rng))); // [B, 3, H, W]
            let n = images_to_data(&ni, w, h, Some((cfg.colour_jitter, &mut *rng))); // [B, 3, H, W]
            let labels: Vec<Label> = samples
                .iter()
                .map(|s| (s.query_pose, s.nn_pose, s.weight, s.synthetic))
                .collect();
            (q, n, [3, h as usize, w as usize], labels)
        };
        let weights: Vec<[f32; 1]> = labels.iter().map(|l| [l.2]).collect();
        let batch = HostBatch {
            q,
            n,
            dims,
            pooled: pool.is_some(),
            targets: labels
                .iter()
                .map(|(qp, np, _, _)| pair_targets(qp, np, cfg.translation_frame))
                .collect(),
            weight: weights.iter().map(|w| w[0]).sum(),
            weights,
        };
        let (r, got) = step_replicas(replicas, &batch, peers, lr, cfg)?;
        replicas = r;
        let wsum = batch.weight.max(1e-6) as f64;
        sums.loss += got.loss;
        sums.quaternion += got.quaternion / wsum;
        sums.translation_m += got.translation_m / wsum;
        sums.synthetic += labels.iter().filter(|l| l.3).count();
        sums.usable += labels.iter().filter(|l| l.2 > 0.0).count();
        sums.samples += labels.len();
        progress(epoch, step + 1, steps, got.loss);
    }
    Ok((replicas, sums))
}

/// One step of every replica on its shard of `batch` (in its own thread when there are
/// several); the sums are the whole run's (all-reduced), the same on every replica.
fn step_replicas(
    replicas: Vec<Replica>,
    batch: &HostBatch,
    peers: usize,
    lr: f64,
    cfg: &TrainConfig,
) -> Result<(Vec<Replica>, StepSums), TrainError> {
    let results: Vec<Result<(Replica, StepSums), TrainError>> = if replicas.len() == 1 {
        replicas
            .into_iter()
            .map(|r| step_on(r, batch, peers, lr, cfg))
            .collect()
    } else {
        std::thread::scope(|s| {
            let handles: Vec<_> = replicas
                .into_iter()
                .map(|r| s.spawn(move || step_on(r, batch, peers, lr, cfg)))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(TrainError::Invalid("a training replica panicked".into()))
                    })
                })
                .collect()
        })
    };
    let mut replicas = Vec::with_capacity(results.len());
    let mut sums = None;
    for r in results {
        let (replica, s) = r?;
        sums.get_or_insert(s);
        replicas.push(replica);
    }
    let sums = sums.ok_or_else(|| TrainError::Invalid("no training replica".into()))?;
    Ok((replicas, sums))
}

/// One replica's step: the loss (Eq. 3, normalised by the whole batch's weight) of its shard's
/// predictions, backward pass, gradients summed over the run's peers, Adam step (skipped when
/// every sample of the batch has weight 0).
fn step_on(
    mut r: Replica,
    batch: &HostBatch,
    peers: usize,
    lr: f64,
    cfg: &TrainConfig,
) -> Result<(Replica, StepSums), TrainError> {
    let rows = crate::parallel::shard_range(batch.targets.len(), peers, r.peer_index);
    let device = &r.device;
    let q = batch.rows(&batch.q, &rows, device); // [b, C, H, W]
    let n = batch.rows(&batch.n, &rows, device); // [b, C, H, W]
    let (t_pred, q_pred) = if batch.pooled {
        r.model.forward_pooled(q, n)
    } else {
        r.model.forward(q, n)
    };
    let targets = &batch.targets[rows.clone()];
    let t_star = rows_to_tensor(&targets.iter().map(|t| t.0).collect::<Vec<_>>(), device); // [b, 3]
    let q_star = rows_to_tensor(&targets.iter().map(|t| t.1).collect::<Vec<_>>(), device); // [b, 4]
    let wts = rows_to_tensor(&batch.weights[rows.clone()], device); // [b, 1]
    let (loss, lq, lt) = pose_loss_over(
        t_pred,
        q_pred,
        t_star,
        q_star,
        wts,
        cfg.beta,
        cfg.gamma,
        batch.weight,
    );
    let lv = to_vec(loss.clone())[0];
    let wv = batch.weights[rows].iter().map(|w| w[0]);
    let weighted = |v: Vec<f32>| v.iter().zip(wv.clone()).map(|(a, b)| a * b).sum::<f32>();
    let mut local = vec![lv, weighted(to_vec(lq)), weighted(to_vec(lt))];
    if batch.weights.iter().any(|w| w[0] > 0.0) {
        let mut grads = GradientsParams::from_grads(loss.backward(), &r.model);
        if let Some(peer) = &r.peer {
            grads = peer.all_reduce_grads(&r.model, grads)?;
        }
        r.model = r.optim.step(lr, r.model, grads);
    }
    if let Some(peer) = &r.peer {
        local = peer.all_reduce_sum(local)?;
    }
    let sums = StepSums {
        loss: local[0] as f64,
        quaternion: local[1] as f64,
        translation_m: local[2] as f64,
    };
    Ok((r, sums))
}

/// Validation on the held-out real pairs: median translation and rotation error of the
/// absolute poses composed from the predictions (NaN without validation pairs). With a frozen
/// backbone the real views' features are given.
fn validate(
    ctx: &Run,
    model: &reloc_model::RelativePoseModel,
    real_features: Option<&crate::cached::FeatureStore>,
) -> (f64, f64) {
    let Run {
        cfg,
        pairs,
        base_device,
        size: (w, h),
        ..
    } = *ctx;
    let views = &ctx.engine.views;
    if pairs.val.is_empty() {
        (f64::NAN, f64::NAN)
    } else {
        let pred = Predictor {
            model: model.fold_batchnorm(),
            width: w,
            height: h,
            device: base_device.clone(),
            translation_frame: cfg.translation_frame,
            input_scale: cfg.input_scale,
            frozen_key: None,
        };
        // A frozen backbone's features of the real views are already here.
        let rel = if let Some(real_features) = real_features {
            let qs: Vec<&[f32]> = pairs
                .val
                .iter()
                .map(|(i, _)| real_features.row(*i))
                .collect();
            let ns: Vec<&[f32]> = pairs
                .val
                .iter()
                .map(|(_, j)| real_features.row(*j))
                .collect();
            crate::predict::predict_relative_pooled(&pred, &qs, &ns, real_features.dims, 16)
        } else {
            let qs: Vec<&image::RgbImage> = pairs.val.iter().map(|(i, _)| &views[*i].rgb).collect();
            let ns: Vec<&image::RgbImage> = pairs.val.iter().map(|(_, j)| &views[*j].rgb).collect();
            predict_relative(&pred, &qs, &ns, 16)
        };
        let mut et = Vec::new();
        let mut er = Vec::new();
        for ((i, j), r) in pairs.val.iter().zip(&rel) {
            let est = pred.compose(&views[*j].pose, r, Take::Both);
            et.push(translation_error_m(&est, &views[*i].pose));
            er.push(rotation_error_deg(&est, &views[*i].pose));
        }
        // The rule `reloc eval` uses, so metrics.jsonl and the evaluation agree.
        (
            reloc_geometry::stats::median(&et),
            reloc_geometry::stats::median(&er),
        )
    }
}

/// Commits an epoch: resume files, inference checkpoint (atomically, from the eval-mode
/// snapshot) and metrics first, `state.json` last (its rename is the commit), then the previous
/// epoch's resume files are dropped.
fn commit(
    ctx: &Run,
    model: &reloc_model::RelativePoseModel,
    optim: &burn::optim::ModuleOptimizer,
    epoch: usize,
    metrics: &[EpochMetrics],
    weights_used: &Option<WeightsUsed>,
) -> Result<(), TrainError> {
    let Run {
        cfg,
        mode,
        out,
        ckpt,
        state_path,
        ..
    } = *ctx;
    // Commit the epoch: resume files, inference checkpoint (atomically, from the eval-mode
    // snapshot) and metrics first, `state.json` last (its rename is the commit), then drop
    // the previous epoch's resume files.
    let (model_path, optim_path) = resume_paths(out, epoch + 1);
    if let Some(parent) = model_path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| io(parent, e))?;
    }
    model
        .valid()
        .save_file(&model_path)
        .map_err(|e| io(&model_path, e))?;
    optim.save(&optim_path).map_err(|e| io(&optim_path, e))?;
    write_checkpoint(&model.valid(), ckpt)?;
    write_metrics(out, metrics)?;
    let st = TrainState {
        epochs_completed: epoch + 1,
        input_width: ctx.size.0,
        input_height: ctx.size.1,
        mode,
        config: cfg.clone(),
        backbone_weights: weights_used.clone(),
    };
    reloc_data::reloc_layout::write_atomic(state_path, json_for(&st, state_path)?.as_bytes())?;
    let (old_model, old_optim) = resume_paths(out, epoch);
    let _ = std::fs::remove_file(old_model);
    let _ = std::fs::remove_file(old_optim);
    Ok(())
}

/// A training sample's labels: query pose, NN pose, loss weight, synthetic.
type Label = (reloc_geometry::Pose, reloc_geometry::Pose, f32, bool);

/// Write the inference checkpoint atomically: saved to a temporary sibling, then flushed and
/// renamed by reloc's atomic writer ([`reloc_data::reloc_layout::persist`]).
fn write_checkpoint<M: Module>(model: &M, ckpt: &Path) -> Result<(), TrainError> {
    let tmp = ckpt.with_extension("tmp.safetensors");
    save_safetensors(model, &tmp)?;
    reloc_data::reloc_layout::persist(&tmp, ckpt).map_err(TrainError::from)
}

/// The resume files of the state after `epochs_completed` epochs.
fn resume_paths(out: &Path, epochs_completed: usize) -> (PathBuf, PathBuf) {
    let dir = out.join("resume");
    (
        dir.join(format!("model-{epochs_completed}.bpk")),
        dir.join(format!("optim-{epochs_completed}.bpk")),
    )
}

/// Rewrite `metrics.jsonl` (one line per epoch) atomically.
fn write_metrics(out: &Path, metrics: &[EpochMetrics]) -> Result<(), TrainError> {
    let path = out.join("metrics.jsonl");
    let mut text = String::new();
    for m in metrics {
        text.push_str(
            &serde_json::to_string(m).map_err(|e| io(&path, format!("cannot serialise: {e}")))?,
        );
        text.push('\n');
    }
    Ok(reloc_data::reloc_layout::write_atomic(
        &path,
        text.as_bytes(),
    )?)
}

/// Load a checkpoint written by [`train`] for inference on the CPU.
pub fn load_predictor(dir: &Path, width: u32, height: u32) -> Result<Predictor, TrainError> {
    load_predictor_on(dir, width, height, &Device::flex())
}

/// Load a checkpoint written by [`train`] for inference on `device`, fed at `width x height`.
pub fn load_predictor_on(
    dir: &Path,
    width: u32,
    height: u32,
    device: &Device,
) -> Result<Predictor, TrainError> {
    predictor_from_state(dir, &read_state(dir)?, width, height, device)
}

/// Load a checkpoint written by [`train`] for inference on `device`, at the input size it was
/// trained with (from `state.json`, read once).
pub fn load_trained(dir: &Path, device: &Device) -> Result<Predictor, TrainError> {
    let st = read_state(dir)?;
    let (w, h) = (st.input_width, st.input_height);
    if w == 0 || h == 0 {
        return Err(TrainError::Invalid(format!(
            "{}: state.json has no input size (retrain with this version)",
            dir.display()
        )));
    }
    predictor_from_state(dir, &st, w, h, device)
}

fn predictor_from_state(
    dir: &Path,
    st: &TrainState,
    width: u32,
    height: u32,
    device: &Device,
) -> Result<Predictor, TrainError> {
    let device = device.clone();
    // The solver's inference steps where the head has them (they have no weights).
    let mut model = st.config.model.for_inference().init(&device)?;
    load_safetensors(&mut model, dir.join("checkpoint.safetensors"))?;
    Ok(Predictor {
        model: model.fold_batchnorm(),
        width,
        height,
        device,
        translation_frame: st.config.translation_frame,
        input_scale: st.config.input_scale,
        frozen_key: crate::predict::frozen_features_key(
            &st.config,
            st.backbone_weights.as_ref().map(|w| w.sha256.as_str()),
            width,
            height,
        ),
    })
}

/// `state.json` of a training folder.
pub fn read_state(dir: &Path) -> Result<TrainState, TrainError> {
    let path = dir.join("state.json");
    serde_json::from_str(&std::fs::read_to_string(&path).map_err(|e| io(&path, e))?)
        .map_err(|e| io(&path, e))
}

/// `metrics.jsonl` of a training folder, one entry per epoch (empty when there is none yet);
/// a line that does not parse is an error naming it.
pub fn read_metrics(dir: &Path) -> Result<Vec<EpochMetrics>, TrainError> {
    let path = dir.join("metrics.jsonl");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| io(&path, format!("line {}: {e}", i + 1)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A value serde cannot write (a map with non-string keys) is an error naming the file, so
    /// no empty `state.json` is ever committed; a good value is written whole.
    #[test]
    fn unserialisable_state_is_an_error_naming_the_file() {
        let bad: std::collections::HashMap<(u8, u8), u8> = [((1, 2), 3)].into_iter().collect();
        let err = json_for(&bad, Path::new("run/state.json"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run/state.json") && err.contains("cannot serialise"),
            "{err}"
        );
        assert_eq!(
            json_for(&[1, 2], Path::new("x")).unwrap(),
            "[\n  1,\n  2\n]"
        );
    }

    /// A run without validation pairs logs NaN medians; serde_json writes them as `null`, and
    /// they must read back (as NaN) so that `--resume` keeps the history.
    #[test]
    fn metrics_with_nan_round_trip() {
        let m = EpochMetrics {
            epoch: 3,
            lr: 1e-3,
            loss: 2.5,
            loss_quaternion: 0.1,
            loss_translation_m: 0.5,
            synthetic_fraction: 0.75,
            usable_fraction: 1.0,
            seconds: 1.0,
            pairs_per_second: 16.0,
            val_median_translation_m: f64::NAN,
            val_median_rotation_deg: f64::NAN,
        };
        let line = serde_json::to_string(&m).unwrap();
        assert!(line.contains("\"val_median_translation_m\":null"), "{line}");
        let back: EpochMetrics = serde_json::from_str(&line).unwrap();
        assert_eq!(back.epoch, 3);
        assert_eq!(back.loss, 2.5);
        assert!(back.val_median_translation_m.is_nan() && back.val_median_rotation_deg.is_nan());
    }
}
