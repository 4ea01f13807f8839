//! Training with a frozen backbone at the head's speed: the backbone's output for every real
//! training view is computed once, and synthetic views (Out-of-Distribution views, In-Distribution
//! perturbations, rotated queries) once when they are made, into a pool redrawn every
//! `pool_refresh_epochs` epochs. A step then runs only the trainable part (token projection and
//! head) on cached features.
//!
//! What is cached is [`RelativePoseModel::pool_for_head`]: the last feature map pooled to the
//! token (or embedding) grid, `[C, gh, gw]` per image, which is all the head reads. The samples
//! follow [`crate::pairs::make_sample`]'s mixing rules with pool entries in place of freshly
//! synthesised views. Colour jitter is not applied to cached images (it would need a backbone
//! pass per step).

use burn::tensor::{Device, Tensor, TensorData};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use reloc_geometry::Pose;
use reloc_model::RelativePoseModel;
use reloc_synth::homography::rotate_view;
use reloc_synth::sampler::bernoulli;
use reloc_synth::{sample_query_rotation, SynthEngine, SyntheticView, WarpBuffers};

use crate::tensor::{images_to_tensor, to_vec};
use crate::SynthMode;
use reloc_model::correspondence::GEOMETRY_CHANNELS;

/// Pooled features of many images, one `[C, gh, gw]` row each.
#[derive(Clone, Debug, Default)]
pub struct FeatureStore {
    data: Vec<f32>,
    /// `[C, gh, gw]` of a row (zeros while empty).
    pub dims: [usize; 3],
}

impl FeatureStore {
    /// Number of rows.
    pub fn len(&self) -> usize {
        let row = self.dims.iter().product::<usize>();
        self.data.len().checked_div(row).unwrap_or(0)
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends the rows of `other` (of the same row shape).
    pub fn append(&mut self, other: FeatureStore) {
        if other.is_empty() && !self.is_empty() {
            return;
        }
        self.dims = other.dims;
        self.data.extend(other.data);
    }

    fn push(&mut self, t: Tensor<4>) {
        let [_, c, gh, gw] = t.dims();
        self.dims = [c, gh, gw];
        self.data.extend(to_vec(t));
    }

    /// The rows with a cell geometry (`[6, gh, gw]` of [`crate::cells::cell_geometry`] on
    /// the rows' grid, or zeros where `geometry(i)` is `None`) appended after their channels:
    /// rows of `[C + 6, gh, gw]`, what the correspondence head reads from an NN
    /// ([`reloc_model::RelativePoseModel::forward_pooled`]).
    pub fn with_geometry(self, geometry: impl Fn(usize, [usize; 2]) -> Option<Vec<f32>>) -> Self {
        let [c, gh, gw] = self.dims;
        let (row, extra) = (c * gh * gw, GEOMETRY_CHANNELS * gh * gw);
        let mut data = Vec::with_capacity(self.len() * (row + extra));
        for i in 0..self.len() {
            data.extend_from_slice(self.row(i));
            match geometry(i, [gh, gw]) {
                Some(g) if g.len() == extra => data.extend(g),
                _ => data.extend(std::iter::repeat_n(0.0, extra)),
            }
        }
        Self {
            data,
            dims: [c + GEOMETRY_CHANNELS, gh, gw],
        }
    }

    /// Row `i` (`C·gh·gw` values, channel-major).
    pub fn row(&self, i: usize) -> &[f32] {
        let n = self.dims.iter().product::<usize>();
        &self.data[i * n..(i + 1) * n]
    }
}

/// Computes [`RelativePoseModel::pool_for_head`] of `images` (resized to `width x height`,
/// ImageNet-normalised, no jitter) with `model` (an inference snapshot on `device`), in batches
/// (two halves at once: [`crate::parallel::in_halves`]).
pub fn pooled_features(
    model: &RelativePoseModel,
    images: &[&RgbImage],
    width: u32,
    height: u32,
    device: &Device,
) -> FeatureStore {
    let parts = crate::parallel::in_halves(images, 32, |part| {
        let mut store = FeatureStore::default();
        for chunk in part.chunks(32) {
            let x = images_to_tensor(chunk, width, height, None, device); // [B, 3, H, W]
            store.push(model.pool_for_head(model.backbone.features(x))); // [B, C, gh, gw]
        }
        vec![store]
    });
    let mut store = FeatureStore::default();
    for part in parts {
        store.append(part);
    }
    store
}

/// The content digest of a feature cache file: its key (a [`crate::frozen_features_key`]:
/// weights, backbone, grid, input size) and the images' sizes and pixels (sha256), fed one
/// image at a time so that images made in chunks need not all be held.
pub struct ContentDigest {
    hash: sha2::Sha256,
    key: String,
    images: usize,
}

impl ContentDigest {
    pub fn new(key: &str) -> Self {
        use sha2::Digest;
        let mut hash = sha2::Sha256::new();
        hash.update(key.as_bytes());
        Self {
            hash,
            key: key.to_string(),
            images: 0,
        }
    }

    pub fn add(&mut self, image: &RgbImage) {
        use sha2::Digest;
        self.hash.update(image.width().to_le_bytes());
        self.hash.update(image.height().to_le_bytes());
        self.hash.update(image.as_raw());
        self.images += 1;
    }

    /// The cache file of these images in `dir`.
    pub fn file(self, dir: &std::path::Path) -> CacheFile {
        use sha2::Digest;
        let digest: String = self
            .hash
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        CacheFile {
            path: dir.join(format!("features-{}.safetensors", &digest[..32])),
            dir: dir.to_path_buf(),
            digest,
            key: self.key,
            images: self.images,
        }
    }
}

/// One feature cache file (named by a [`ContentDigest`]): read when it is there, written
/// atomically (a temporary file, then a rename) when it was not.
pub struct CacheFile {
    pub path: std::path::PathBuf,
    dir: std::path::PathBuf,
    digest: String,
    key: String,
    images: usize,
}

impl CacheFile {
    fn io(&self, e: &dyn std::fmt::Display) -> crate::TrainError {
        crate::TrainError::Io {
            path: self.path.display().to_string(),
            message: e.to_string(),
        }
    }

    /// The stored features, `None` when there is no file; a file that is unreadable, of other
    /// images (its recorded digest differs) or of another count or shape is an error naming it.
    pub fn read(&self) -> Result<Option<FeatureStore>, crate::TrainError> {
        if !self.path.is_file() {
            return Ok(None);
        }
        let bytes = std::fs::read(&self.path).map_err(|e| self.io(&e))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| {
            self.io(&format!(
                "not a readable feature cache file ({e}); delete it to rebuild"
            ))
        })?;
        let found = meta.metadata().as_ref().and_then(|m| m.get("content"));
        if found.map(String::as_str) != Some(self.digest.as_str()) {
            return Err(self
                .io(&"not the feature cache of these images (content digest differs); delete it"));
        }
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| self.io(&e))?;
        let t = st.tensor("features").map_err(|e| self.io(&e))?;
        let shape = t.shape().to_vec();
        if t.dtype() != safetensors::Dtype::F32 || shape.len() != 4 || shape[0] != self.images {
            return Err(self.io(&format!(
                "`features` is {:?} {shape:?}, expected F32 [{}, C, gh, gw]",
                t.dtype(),
                self.images
            )));
        }
        let data: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok(Some(FeatureStore {
            data,
            dims: [shape[1], shape[2], shape[3]],
        }))
    }

    /// Writes `store` (the features of these images) to the file.
    pub fn write(&self, store: &FeatureStore) -> Result<(), crate::TrainError> {
        std::fs::create_dir_all(&self.dir).map_err(|e| crate::TrainError::Io {
            path: self.dir.display().to_string(),
            message: e.to_string(),
        })?;
        let [c, gh, gw] = store.dims;
        let bytes: Vec<u8> = store.data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = safetensors::tensor::TensorView::new(
            safetensors::Dtype::F32,
            vec![store.len(), c, gh, gw],
            &bytes,
        )
        .map_err(|e| self.io(&e))?;
        let meta = std::collections::HashMap::from([
            ("content".to_string(), self.digest.clone()),
            ("key".to_string(), self.key.clone()),
        ]);
        let out =
            safetensors::serialize([("features", view)], Some(meta)).map_err(|e| self.io(&e))?;
        reloc_data::reloc_layout::write_atomic(&self.path, &out)?;
        Ok(())
    }
}

/// [`pooled_features`] through a disk cache in `dir`: the file for `key` (a
/// [`crate::frozen_features_key`]: weights, backbone, grid, input size) and the images' content
/// ([`ContentDigest`]) is read when it is there, else the features are computed and written.
/// Real training views are the same for every model on one dataset and backbone (the demo's
/// three), so they run through the backbone once. Returns the store and whether it came from
/// disk; an unreadable or foreign cache file is an error naming it.
pub fn pooled_features_cached(
    dir: &std::path::Path,
    key: &str,
    model: &RelativePoseModel,
    images: &[&RgbImage],
    width: u32,
    height: u32,
    device: &Device,
) -> Result<(FeatureStore, bool), crate::TrainError> {
    let mut digest = ContentDigest::new(key);
    for im in images {
        digest.add(im);
    }
    let file = digest.file(dir);
    if let Some(store) = file.read()? {
        return Ok((store, true));
    }
    let store = pooled_features(model, images, width, height, device);
    file.write(&store)?;
    Ok((store, false))
}

/// One synthetic view per training view (per kind the mode needs): poses, usability and
/// features.
#[derive(Clone, Debug, Default)]
pub struct SynthPool {
    /// Rotated query `i` (the rotation-only augmentation): pose and features.
    pub query_rotation: Vec<Pose>,
    pub query_rotation_features: FeatureStore,
    /// An Out-of-Distribution view around view `i`: pose, usable.
    pub ood: Vec<(Pose, bool)>,
    pub ood_features: FeatureStore,
    /// An In-Distribution perturbation of view `j`: pose, usable.
    pub in_dist: Vec<(Pose, bool)>,
    pub in_dist_features: FeatureStore,
}

/// Draws a pool: for every training view a rotated copy, and where `mode` needs them one
/// Out-of-Distribution view around it and/or one In-Distribution perturbation of it, each from
/// its own RNG seeded by `(seed, view)`; synthesised in parallel, embedded by `model` at the
/// network input size `(w, h)`. With `geometry` (a head that reads the NN's depth) every row
/// carries its view's cell geometry ([`FeatureStore::with_geometry`]; rotated copies, never an
/// NN, zeros). With `feature_cache` (a folder and a [`crate::frozen_features_key`]) the rotated
/// copies' features go through the disk cache ([`ContentDigest`]): they depend on the views and
/// the seed only, so the models of one run (the demo's three) embed them once.
#[allow(clippy::too_many_arguments)] // the pool's inputs; one call site
pub fn build_pool(
    engine: &SynthEngine,
    model: &RelativePoseModel,
    mode: SynthMode,
    seed: u64,
    fill_holes: bool,
    (w, h): (u32, u32),
    geometry: bool,
    feature_cache: Option<(&std::path::Path, &str)>,
    device: &Device,
) -> Result<SynthPool, crate::TrainError> {
    let views = &engine.views;
    let n = views.len();
    let view_seed =
        |kind: u64, i: usize| reloc_geometry::seed::mix(seed ^ (kind << 56), i as u64 + 1);
    let chunks: Vec<Vec<usize>> = (0..n)
        .step_by(64)
        .map(|start| (start..(start + 64).min(n)).collect())
        .collect();
    let rotated = |ids: &[usize]| -> Vec<(RgbImage, Pose)> {
        ids.par_iter()
            .map(|&i| {
                let v = &views[i];
                let mut rng = ChaCha8Rng::seed_from_u64(view_seed(1, i));
                let p = sample_query_rotation(&v.pose, &engine.in_dist, &mut rng);
                (rotate_view(&v.rgb, &v.camera, &v.pose, &p).0, p)
            })
            .collect()
    };
    let mut pool = SynthPool::default();
    // The rotated copies: from the cache when it holds these images (made once to be
    // digested: a warp each, cheap beside the backbone), else embedded (and cached).
    let cache_file = match feature_cache {
        Some((dir, key)) => {
            let mut digest = ContentDigest::new(&format!("{key}|rotated copies"));
            let mut poses = Vec::with_capacity(n);
            for ids in &chunks {
                for (im, p) in rotated(ids) {
                    digest.add(&im);
                    poses.push(p);
                }
            }
            let file = digest.file(dir);
            if let Some(store) = file.read()? {
                pool.query_rotation = poses;
                pool.query_rotation_features = store;
                None
            } else {
                Some(file)
            }
        }
        None => None,
    };
    if pool.query_rotation.is_empty() {
        for ids in &chunks {
            let rot = rotated(ids);
            let imgs: Vec<&RgbImage> = rot.iter().map(|r| &r.0).collect();
            pool.query_rotation_features
                .append(pooled_features(model, &imgs, w, h, device));
            pool.query_rotation.extend(rot.iter().map(|r| r.1));
        }
        if let Some(file) = &cache_file {
            file.write(&pool.query_rotation_features)?;
        }
    }
    if geometry {
        pool.query_rotation_features =
            std::mem::take(&mut pool.query_rotation_features).with_geometry(|_, _| None);
    }
    for ids in &chunks {
        // One synthetic view per id from `make`, holes filled if asked, embedded.
        let synthetic = |kind: u64,
                         make: &(dyn Fn(usize, &mut ChaCha8Rng, &mut WarpBuffers) -> SyntheticView
                               + Sync)| {
            let s: Vec<SyntheticView> = ids
                .par_iter()
                .map_init(WarpBuffers::default, |bufs, &i| {
                    let mut rng = ChaCha8Rng::seed_from_u64(view_seed(kind, i));
                    let mut s = make(i, &mut rng, bufs);
                    if fill_holes {
                        reloc_synth::fill_holes_nearest(&mut s.view.rgb, &s.view.mask);
                    }
                    s
                })
                .collect();
            let imgs: Vec<&RgbImage> = s.iter().map(|v| &v.view.rgb).collect();
            let mut f = pooled_features(model, &imgs, w, h, device);
            if geometry {
                f = f.with_geometry(|k, grid| {
                    let v = &s[k];
                    Some(crate::cells::cell_geometry(
                        &v.view.depth,
                        &views[v.anchor].camera,
                        grid,
                    ))
                });
            }
            (s.iter().map(|v| (v.pose, v.usable)).collect::<Vec<_>>(), f)
        };
        if matches!(mode, SynthMode::Out | SynthMode::Auto) {
            let (poses, f) = synthetic(2, &|i, rng, bufs| {
                engine.out_of_distribution(i, false, rng, bufs)
            });
            pool.ood.extend(poses);
            pool.ood_features.append(f);
        }
        if mode == SynthMode::In {
            let (poses, f) = synthetic(3, &|j, rng, bufs| engine.in_distribution(j, rng, bufs));
            pool.in_dist.extend(poses);
            pool.in_dist_features.append(f);
        }
    }
    Ok(pool)
}

/// Where a sample's image features come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The real training view.
    Real(usize),
    /// The pool's rotated copy of view `i`.
    QueryRotation(usize),
    /// The pool's Out-of-Distribution view around view `i`.
    Ood(usize),
    /// The pool's In-Distribution perturbation of view `j`.
    InDist(usize),
}

/// A training sample on cached features.
#[derive(Clone, Debug)]
pub struct CachedSample {
    pub query: Source,
    pub nn: Source,
    pub query_pose: Pose,
    pub nn_pose: Pose,
    pub weight: f32,
    pub synthetic: bool,
}

/// [`crate::pairs::make_sample`] on the pool: the same mixing rules and probabilities. With
/// `nn_needs_depth` (the correspondence head) a swapped Out-of-Distribution pair whose query
/// was the rotated copy takes the real view as its NN instead (a rotated copy has no depth).
#[allow(clippy::too_many_arguments)] // the mixing rule's inputs; one call site
pub fn make_cached_sample(
    engine: &SynthEngine,
    pool: &SynthPool,
    pair: (usize, usize),
    mode: SynthMode,
    epoch: usize,
    epochs: usize,
    nn_needs_depth: bool,
    rng: &mut impl Rng,
) -> CachedSample {
    let (i, j) = pair;
    let (mut query, mut query_pose) = (Source::Real(i), engine.views[i].pose);
    if bernoulli(rng, engine.in_dist.query_probability) {
        query = Source::QueryRotation(i);
        query_pose = pool.query_rotation[i];
    }
    let real = CachedSample {
        query,
        nn: Source::Real(j),
        query_pose,
        nn_pose: engine.views[j].pose,
        weight: 1.0,
        synthetic: false,
    };
    match mode {
        SynthMode::None => real,
        SynthMode::In => {
            if bernoulli(rng, engine.in_dist.nn_probability) {
                let (pose, usable) = pool.in_dist[j];
                CachedSample {
                    nn: Source::InDist(j),
                    nn_pose: pose,
                    weight: if usable { 1.0 } else { 0.0 },
                    synthetic: true,
                    ..real
                }
            } else {
                real
            }
        }
        SynthMode::Out | SynthMode::Auto => {
            let ood = engine.ood_config();
            if bernoulli(rng, ood.real_nn_probability) {
                return real;
            }
            let (pose, usable) = pool.ood[i];
            let weight = if usable { 1.0 } else { 0.0 };
            let swap_until = ood.swap_until_epoch * epochs / 1200;
            if epoch < swap_until && bernoulli(rng, 0.5) {
                let (nn, nn_pose) = match query {
                    Source::QueryRotation(_) if nn_needs_depth => {
                        (Source::Real(i), engine.views[i].pose)
                    }
                    _ => (query, query_pose),
                };
                CachedSample {
                    query: Source::Ood(i),
                    nn,
                    query_pose: pose,
                    nn_pose,
                    weight,
                    synthetic: true,
                }
            } else {
                CachedSample {
                    query,
                    nn: Source::Ood(i),
                    query_pose,
                    nn_pose: pose,
                    weight,
                    synthetic: true,
                }
            }
        }
    }
}

/// Rows stacked into one `[B, C, gh, gw]` tensor on `device` (`dims` = `[C, gh, gw]`).
pub fn stack_rows(rows: &[&[f32]], dims: [usize; 3], device: &Device) -> Tensor<4> {
    let [c, gh, gw] = dims;
    let mut data = Vec::with_capacity(rows.len() * c * gh * gw);
    for r in rows {
        data.extend_from_slice(r);
    }
    Tensor::from_data(TensorData::new(data, [rows.len(), c, gh, gw]), device)
}

/// The feature rows (`[C, gh, gw]` each) of `sources`.
pub fn gather_rows<'a>(
    real: &'a FeatureStore,
    pool: &'a SynthPool,
    sources: &[Source],
) -> Vec<&'a [f32]> {
    sources
        .iter()
        .map(|s| match *s {
            Source::Real(i) => real.row(i),
            Source::QueryRotation(i) => pool.query_rotation_features.row(i),
            Source::Ood(i) => pool.ood_features.row(i),
            Source::InDist(j) => pool.in_dist_features.row(j),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(device: &Device) -> RelativePoseModel {
        let mut cfg = reloc_model::ModelConfig::cpu_correlation();
        cfg.backbone = cfg.backbone.with_width(0.1);
        if let reloc_model::HeadConfig::Correlation(c) = &mut cfg.head {
            c.embed_dim = cfg.backbone.embedding_dim().unwrap();
        }
        cfg.init(device).unwrap()
    }

    fn image(seed: u8) -> RgbImage {
        RgbImage::from_fn(64, 32, |x, y| {
            image::Rgb([(x as u8).wrapping_mul(seed), (y as u8) ^ seed, seed])
        })
    }

    /// An engine of three views of `camera` 1 m apart along x, images from `rgb(i)`, empty
    /// depth, the default synthesis configs.
    fn line_of_views(
        camera: reloc_geometry::PinholeCamera,
        rgb: impl Fn(u8) -> RgbImage,
    ) -> SynthEngine {
        let views: Vec<reloc_synth::TrainingView> = (0..3u8)
            .map(|i| {
                let mut pose = Pose::identity();
                pose.centre_world.x = f64::from(i);
                reloc_synth::TrainingView {
                    name: format!("v{i}"),
                    rgb: rgb(i),
                    depth: reloc_geometry::DepthMap::new(camera.width, camera.height),
                    camera,
                    pose,
                }
            })
            .collect();
        SynthEngine::new(
            views,
            &nalgebra::Vector3::y(),
            reloc_synth::InDistConfig::default(),
            reloc_synth::OodConfig::default(),
            reloc_synth::SynthConfig::default(),
        )
    }

    /// With `nn_needs_depth` a swapped Out-of-Distribution pair never takes the rotated copy (it
    /// has no depth) as its NN but the real view with its pose; without it some do (the
    /// paper's mixing), so the count below can tell the two apart.
    #[test]
    fn swapped_pairs_take_the_real_view_as_nn_when_the_head_reads_depth() {
        use reloc_geometry::PinholeCamera;
        let camera = PinholeCamera {
            width: 8,
            height: 6,
            fx: 8.0,
            fy: 8.0,
            cx: 3.5,
            cy: 2.5,
        };
        let engine = line_of_views(camera, |_| RgbImage::new(8, 6));
        let mut rotated = Pose::identity();
        rotated.centre_world.z = 5.0;
        let pool = SynthPool {
            query_rotation: vec![rotated; 3],
            ood: vec![(Pose::identity(), true); 3],
            ..SynthPool::default()
        };
        let count = |needs_depth: bool| {
            let (mut rotated_nn, mut real_nn_after_swap) = (0, 0);
            for seed in 0..400 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let s = make_cached_sample(
                    &engine,
                    &pool,
                    (0, 1),
                    SynthMode::Out,
                    0,
                    1200,
                    needs_depth,
                    &mut rng,
                );
                match (s.query, s.nn) {
                    (_, Source::QueryRotation(_)) => rotated_nn += 1,
                    (Source::Ood(0), Source::Real(0)) => {
                        assert_eq!(s.nn_pose, engine.views[0].pose);
                        real_nn_after_swap += 1;
                    }
                    _ => {}
                }
            }
            (rotated_nn, real_nn_after_swap)
        };
        let (rotated_nn, _) = count(false);
        assert!(
            rotated_nn > 0,
            "the paper's mixing swaps rotated queries in too"
        );
        let (rotated_nn, real) = count(true);
        assert_eq!(rotated_nn, 0);
        assert!(real > 0);
    }

    /// Geometry appended after each row's channels (hand-built: two rows of [1, 1, 2]); a row
    /// without one, or with one of the wrong size, gets zeros.
    #[test]
    fn geometry_is_appended_after_the_channels() {
        let store = FeatureStore {
            data: vec![1.0, 2.0, 3.0, 4.0],
            dims: [1, 1, 2],
        };
        let g = |i: usize, grid: [usize; 2]| {
            assert_eq!(grid, [1, 2]);
            (i == 0).then(|| (0..12).map(|v| v as f32 + 10.0).collect::<Vec<f32>>())
        };
        let with = store.with_geometry(g);
        assert_eq!(with.dims, [1 + GEOMETRY_CHANNELS, 1, 2]);
        assert_eq!(with.len(), 2);
        let want0: Vec<f32> = [1.0, 2.0]
            .into_iter()
            .chain((10..22).map(|v| v as f32))
            .collect();
        assert_eq!(with.row(0), want0.as_slice());
        let want1: Vec<f32> = [3.0, 4.0].into_iter().chain([0.0; 12]).collect();
        assert_eq!(with.row(1), want1.as_slice());
    }

    /// The disk cache: the first call computes and writes, the second reads the same values
    /// back (bit for bit), other images get another file, and a damaged file is an error
    /// naming it.
    #[test]
    fn feature_cache_round_trip_and_errors() {
        let device = Device::flex();
        let m = model(&device);
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (image(3), image(7));
        let imgs = [&a, &b];
        let (first, hit) =
            pooled_features_cached(dir.path(), "k", &m, &imgs, 64, 32, &device).unwrap();
        assert!(!hit);
        assert_eq!(first.len(), 2);
        assert_eq!(first.dims[1..], [3, 5]);
        let (again, hit) =
            pooled_features_cached(dir.path(), "k", &m, &imgs, 64, 32, &device).unwrap();
        assert!(hit);
        assert_eq!(again.dims, first.dims);
        assert_eq!(again.data, first.data);
        assert_eq!(again.data, pooled_features(&m, &imgs, 64, 32, &device).data);
        let (_, hit) =
            pooled_features_cached(dir.path(), "k", &m, &[&b, &a], 64, 32, &device).unwrap();
        assert!(!hit, "other images (order) are another entry");
        let (_, hit) =
            pooled_features_cached(dir.path(), "other key", &m, &imgs, 64, 32, &device).unwrap();
        assert!(!hit, "another key is another entry");
        let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(files.len(), 3);
        for f in &files {
            std::fs::write(f.path(), b"not a safetensors file").unwrap();
        }
        let err = pooled_features_cached(dir.path(), "k", &m, &imgs, 64, 32, &device)
            .unwrap_err()
            .to_string();
        assert!(err.contains("features-"), "{err}");
    }
    /// The pool's rotated copies through the cache: the first build writes one file, a second
    /// build of the same views and seed reads it (no new file) and gives the same poses and
    /// features as a build without a cache; another seed rotates otherwise, so another file.
    #[test]
    fn rotated_copies_go_through_the_feature_cache() {
        use reloc_geometry::PinholeCamera;
        let device = Device::flex();
        let m = model(&device);
        let camera = PinholeCamera {
            width: 64,
            height: 32,
            fx: 60.0,
            fy: 60.0,
            cx: 31.5,
            cy: 15.5,
        };
        let engine = line_of_views(camera, |i| image(i + 2));
        let dir = tempfile::tempdir().unwrap();
        let build = |seed: u64, cache: bool| {
            build_pool(
                &engine,
                &m,
                SynthMode::None,
                seed,
                false,
                (64, 32),
                true,
                cache.then_some((dir.path(), "k")),
                &device,
            )
            .unwrap()
        };
        let files = || std::fs::read_dir(dir.path()).map_or(0, |d| d.count());
        let plain = build(5, false);
        assert_eq!(files(), 0);
        let first = build(5, true);
        assert_eq!(files(), 1);
        let again = build(5, true);
        assert_eq!(files(), 1, "the second build reads the file");
        for p in [&first, &again] {
            assert_eq!(p.query_rotation, plain.query_rotation);
            assert_eq!(
                p.query_rotation_features.dims,
                plain.query_rotation_features.dims
            );
            assert_eq!(
                p.query_rotation_features.data,
                plain.query_rotation_features.data
            );
        }
        // With the geometry channels (zeros) after the backbone's.
        assert_eq!(
            plain.query_rotation_features.dims[0],
            pooled_features(&m, &[&image(2)], 64, 32, &device).dims[0] + GEOMETRY_CHANNELS
        );
        let other = build(6, true);
        assert_eq!(files(), 2);
        assert_ne!(other.query_rotation, plain.query_rotation);
    }
}
