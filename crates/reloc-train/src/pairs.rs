//! Training pairs: real pairs from retrieval neighbours (supplementary "Pairs Selection - Real
//! Data") and the In-/Out-of-Distribution mixing (supplementary "In-Distribution",
//! "Out-of-Distribution").

use image::RgbImage;
use rand::Rng;
use rayon::prelude::*;
use reloc_geometry::{quaternion_to_wxyz, relative_pose, translation_to_nn_frame, Pose};
use reloc_retrieval::{Index, WeightFree};
use reloc_synth::homography::rotate_view;
use reloc_synth::sampler::bernoulli;
use reloc_synth::{sample_query_rotation, SynthEngine, TrainingView, WarpBuffers};

use crate::{SynthMode, TrainConfig, TranslationFrame};

/// Real pairs and the validation split.
#[derive(Clone, Debug, PartialEq)]
pub struct PairSet {
    /// `(query, nn)` indices into the training views.
    pub pairs: Vec<(usize, usize)>,
    /// Held-out validation queries with their retrieved NN (never used for training).
    pub val: Vec<(usize, usize)>,
}

/// The weight-free retrieval index of training views (`descriptor`, e.g.
/// [`TrainConfig::pair_retrieval`]).
pub fn pair_index(views: &[TrainingView], descriptor: &WeightFree) -> Index {
    let imgs: Vec<&RgbImage> = views.iter().map(|v| &v.rgb).collect();
    descriptor.index(&imgs)
}

/// Real pairs: each training image with its top-N retrieval neighbours (N = `pairs_top_n`;
/// 0 = all other images, the paper's indoor choice), dropping pairs whose centres differ by
/// more than `max_pair_distance_l1_m` in L1. Every `1/val_fraction`-th image (deterministic) is
/// held out as a validation query with its top-1 neighbour among the rest.
pub fn real_pairs(views: &[TrainingView], index: &Index, cfg: &TrainConfig) -> PairSet {
    let n = views.len();
    let step = if cfg.val_fraction > 0.0 {
        (1.0 / cfg.val_fraction).round().max(2.0) as usize
    } else {
        usize::MAX
    };
    let is_val = |i: usize| step != usize::MAX && i % step == step / 2;
    let l1 = |a: &Pose, b: &Pose| (a.centre_world - b.centre_world).abs().sum();
    let mut pairs = Vec::new();
    let mut val = Vec::new();
    let k = if cfg.pairs_top_n == 0 {
        n
    } else {
        cfg.pairs_top_n + 1 + n / step.max(1)
    };
    // Each image's neighbours, in parallel (an exact scan of the index per image: seconds on
    // one core for the demo's 1,600 views), then the pairs in image order.
    let lists: Vec<Vec<usize>> = (0..n)
        .into_par_iter()
        .map(|i| {
            index
                .top_k(index.row(i), k.min(n))
                .into_iter()
                .map(|(j, _)| j)
                .filter(|&j| j != i && !is_val(j))
                .collect()
        })
        .collect();
    for (i, nn) in lists.into_iter().enumerate() {
        if is_val(i) {
            if let Some(&j) = nn.first() {
                val.push((i, j));
            }
            continue;
        }
        let take = if cfg.pairs_top_n == 0 {
            nn.len()
        } else {
            cfg.pairs_top_n
        };
        for j in nn.into_iter().take(take) {
            if l1(&views[i].pose, &views[j].pose) <= cfg.max_pair_distance_l1_m {
                pairs.push((i, j));
            }
        }
    }
    PairSet { pairs, val }
}

/// Draw `n` real pairs with replacement, each with the seed of its own sample RNG (so that
/// samples can be made in parallel and still be deterministic): what one training batch uses.
pub fn draw_pairs(
    pairs: &[(usize, usize)],
    n: usize,
    rng: &mut impl Rng,
) -> Vec<((usize, usize), u64)> {
    if pairs.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|_| (pairs[rng.gen_range(0..pairs.len())], rng.gen::<u64>()))
        .collect()
}

/// One training sample: two images, their poses and the loss weight.
pub struct Sample {
    pub query: RgbImage,
    pub nn: RgbImage,
    pub query_pose: Pose,
    pub nn_pose: Pose,
    /// 0 when a synthetic view is under `min_fill` (no loss, supplementary).
    pub weight: f32,
    pub synthetic: bool,
}

/// Targets `(t*, q*)` of a pair: Sec. 3.3, `R*_rel = R*ᵀ R_NN` (w, x, y, z), `t*_rel = t* −
/// t_NN` (in `frame`).
pub fn pair_targets(query: &Pose, nn: &Pose, frame: TranslationFrame) -> ([f32; 3], [f32; 4]) {
    let rel = relative_pose(query, nn);
    let q = quaternion_to_wxyz(&rel.rotation);
    let t = match frame {
        TranslationFrame::World => rel.translation_world,
        TranslationFrame::NnCamera => translation_to_nn_frame(nn, &rel.translation_world),
    };
    (
        [t.x as f32, t.y as f32, t.z as f32],
        [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
    )
}

/// Build one sample from a real pair following the supplementary's mixing rules:
/// * the query gets the rotation-only augmentation (α_q = 0.02, homography) with 50%;
/// * `In`: the NN is replaced by its In-Distribution perturbation with 50%;
/// * `Out`/`Auto`: with 25% the real NN is kept; otherwise the NN is an Out-of-Distribution view
///   around the query, and until `swap_until_epoch` (scaled to the run's length: the paper's
///   700 of 1200 epochs) the synthetic view is the query instead with 50%.
#[allow(clippy::too_many_arguments)] // the mixing rules need all of them
pub fn make_sample(
    engine: &SynthEngine,
    pair: (usize, usize),
    mode: SynthMode,
    epoch: usize,
    epochs: usize,
    rng: &mut impl Rng,
    bufs: &mut WarpBuffers,
    fill_holes: bool,
) -> Sample {
    let (i, j) = pair;
    let vq = &engine.views[i];
    let vn = &engine.views[j];
    let (mut query, mut query_pose) = (vq.rgb.clone(), vq.pose);
    if bernoulli(rng, engine.in_dist.query_probability) {
        let p = sample_query_rotation(&vq.pose, &engine.in_dist, rng);
        query = rotate_view(&vq.rgb, &vq.camera, &vq.pose, &p).0;
        query_pose = p;
    }
    let real = |q: RgbImage, qp: Pose| Sample {
        query: q,
        nn: vn.rgb.clone(),
        query_pose: qp,
        nn_pose: vn.pose,
        weight: 1.0,
        synthetic: false,
    };
    match mode {
        SynthMode::None => real(query, query_pose),
        SynthMode::In => {
            if bernoulli(rng, engine.in_dist.nn_probability) {
                let mut s = engine.in_distribution(j, rng, bufs);
                if fill_holes {
                    reloc_synth::fill_holes_nearest(&mut s.view.rgb, &s.view.mask);
                }
                Sample {
                    query,
                    nn: s.view.rgb,
                    query_pose,
                    nn_pose: s.pose,
                    weight: if s.usable { 1.0 } else { 0.0 },
                    synthetic: true,
                }
            } else {
                real(query, query_pose)
            }
        }
        SynthMode::Out | SynthMode::Auto => {
            let ood = engine.ood_config();
            if bernoulli(rng, ood.real_nn_probability) {
                return real(query, query_pose);
            }
            let mut s = engine.out_of_distribution(i, false, rng, bufs);
            if fill_holes {
                reloc_synth::fill_holes_nearest(&mut s.view.rgb, &s.view.mask);
            }
            let weight = if s.usable { 1.0 } else { 0.0 };
            let swap_until = ood.swap_until_epoch * epochs / 1200;
            if epoch < swap_until && bernoulli(rng, 0.5) {
                Sample {
                    query: s.view.rgb,
                    nn: query,
                    query_pose: s.pose,
                    nn_pose: query_pose,
                    weight,
                    synthetic: true,
                }
            } else {
                Sample {
                    query,
                    nn: s.view.rgb,
                    query_pose,
                    nn_pose: s.pose,
                    weight,
                    synthetic: true,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-worked pairs: five views on a line at x = 0, 1, 3, 7, 20 m whose descriptors are
    /// unit vectors at 0.1 rad a metre (so the dot product ranks by distance, without ties),
    /// the top 2 neighbours each, at most 5 m apart (L1), no validation views: 0 → 1, 2;
    /// 1 → 0, 2; 2 → 1, 0; 3 → 2 (1 is 6 m away); 20 m has no neighbour that near.
    #[test]
    fn real_pairs_by_hand() {
        let camera = reloc_geometry::PinholeCamera {
            width: 4,
            height: 3,
            fx: 4.0,
            fy: 4.0,
            cx: 1.5,
            cy: 1.0,
        };
        let xs = [0.0, 1.0, 3.0, 7.0, 20.0];
        let views: Vec<TrainingView> = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let mut pose = Pose::identity();
                pose.centre_world.x = x;
                TrainingView {
                    name: format!("v{i}"),
                    rgb: RgbImage::new(4, 3),
                    depth: reloc_geometry::DepthMap::new(4, 3),
                    camera,
                    pose,
                }
            })
            .collect();
        let mut index = Index::new(2, "line");
        for &x in &xs {
            let a = 0.1 * x as f32;
            index.push(&[a.cos(), a.sin()]).unwrap();
        }
        let cfg = TrainConfig {
            pairs_top_n: 2,
            max_pair_distance_l1_m: 5.0,
            val_fraction: 0.0,
            ..TrainConfig::cpu()
        };
        let set = real_pairs(&views, &index, &cfg);
        assert_eq!(
            set.pairs,
            vec![(0, 1), (0, 2), (1, 0), (1, 2), (2, 1), (2, 0), (3, 2)]
        );
        assert!(set.val.is_empty());
    }
}
