//! Training configuration.

use reloc_model::{Freeze, ModelConfig};
use reloc_retrieval::WeightFree;
use serde::{Deserialize, Serialize};

/// Which synthetic pairs are mixed into training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SynthMode {
    /// Real pairs only.
    None,
    /// In-Distribution: the NN replaced by a small perturbation of itself with 50%.
    In,
    /// Out-of-Distribution with the paper's spreads.
    Out,
    /// Out-of-Distribution with spreads estimated from the training poses.
    Auto,
}

impl SynthMode {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "none" | "real" => Some(Self::None),
            "in" => Some(Self::In),
            "out" => Some(Self::Out),
            "auto" => Some(Self::Auto),
            _ => None,
        }
    }
}

/// The frame the regressed relative translation is expressed in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TranslationFrame {
    /// The paper's: `t*_rel = t* − t_NN` in world coordinates (Sec. 3.3).
    #[default]
    World,
    /// Beyond the paper: the same vector in the NN camera's frame, `R_NNᵀ (t* − t_NN)`
    /// ([`reloc_geometry::translation_to_nn_frame`]); what the images show does not depend on
    /// where the world's axes point, so this generalises across viewing directions.
    NnCamera,
}

/// `(width, height)` scaled by `scale`, rounded, at least 1 pixel.
pub fn scale_size((width, height): (u32, u32), scale: f64) -> (u32, u32) {
    let s = |v: u32| ((v as f64 * scale).round() as u32).max(1);
    (s(width), s(height))
}

/// Everything that defines a training run. Saved next to every checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub model: ModelConfig,
    /// Images are resized so their short side is this many pixels (paper: 180).
    pub short_side: u32,
    pub epochs: usize,
    pub batch_size: usize,
    /// Optimiser steps per epoch; `0` = one pass over all real pairs (the paper's epoch). CPU
    /// presets cap it.
    pub steps_per_epoch: usize,
    /// Adam learning rate (paper: 1e-4).
    pub learning_rate: f64,
    /// Multiply the learning rate by `lr_gamma` every `lr_step_epochs` (paper: ×0.1 every 500).
    pub lr_step_epochs: usize,
    pub lr_gamma: f64,
    /// Loss weights of Eq. 3: `‖q − q*‖₁ e^β + ‖t − t*‖₁ e^γ`. Paper: (3, 0) outdoor, (0, 0) indoor.
    pub beta: f64,
    pub gamma: f64,
    /// Switch BatchNorm (and dropout) to evaluation mode after the first learning-rate drop
    /// (paper: yes, "due to issues with batch normalisation").
    pub bn_eval_after_first_drop: bool,
    /// Real pairs: each training image with its top-N retrieval neighbours (paper: 20 outdoor).
    pub pairs_top_n: usize,
    /// The descriptor that mines those neighbours (the paper uses GeM; reloc uses a weight-free
    /// one so that training needs no pre-trained weights). Default: the spatial colour
    /// histogram, the same default as `reloc localize --retrieval histogram`. A config or
    /// `state.json` without this field (written before it existed) means the thumbnail, which
    /// is what such runs mined their pairs with.
    #[serde(default = "thumbnail_for_old_configs")]
    pub pair_retrieval: WeightFree,
    /// Drop pairs whose camera centres differ by more than this L1 distance, metres (paper: 20 m
    /// for Street).
    pub max_pair_distance_l1_m: f64,
    /// Fraction of training images held out as validation queries (their real pairs).
    pub val_fraction: f64,
    /// Colour jitter: brightness and contrast factors drawn from `[1 − j, 1 + j]`.
    pub colour_jitter: f64,
    pub seed: u64,
    /// Start the backbone from torchvision's ImageNet weights of
    /// `model.backbone.torchvision_name()` (the paper: "a ResNet-34 pretrained in ImageNet").
    /// The file is found by `reloc train` (`--backbone-weights`, `$RELOC_WEIGHTS`, torch's hub
    /// cache); its name and sha256 are recorded in `state.json`.
    #[serde(default)]
    pub pretrained: bool,
    /// Backbone layers kept fixed ([`Freeze`]; the paper fine-tunes everything).
    #[serde(default)]
    pub freeze_backbone: Freeze,
    /// Frame of the regressed translation ([`TranslationFrame`]).
    #[serde(default)]
    pub translation_frame: TranslationFrame,
    /// With the whole backbone frozen, real views are embedded once and synthetic views once
    /// when made, into a pool redrawn every this many epochs (`crate::cached`); steps then run
    /// the head alone.
    #[serde(default = "one_epoch")]
    pub pool_refresh_epochs: usize,
    /// Beyond the paper: fill the holes of synthetic views with the nearest projected pixel of
    /// their row ([`reloc_synth::fill_holes_nearest`]) instead of leaving them white.
    #[serde(default)]
    pub fill_holes: bool,
    /// Beyond the paper: the network sees the training views resized by this factor (e.g. 2:
    /// the 160x90 demo views at 320x180, where MobileNetV2's last feature map is 6x10 instead
    /// of 3x5). 1 = the views' own size.
    #[serde(default = "unit_scale")]
    pub input_scale: f64,
}

fn unit_scale() -> f64 {
    1.0
}

fn one_epoch() -> usize {
    1
}

fn thumbnail_for_old_configs() -> WeightFree {
    WeightFree::Thumbnail(Default::default())
}

impl TrainConfig {
    /// The paper's setup (Sec. 4.1, supplementary): ResNet-34 ImageNet-initialised and
    /// fine-tuned end to end + 6-layer Transformer, 180 px, 1200 epochs, batch 16, Adam 1e-4
    /// ×0.1 every 500 epochs, BatchNorm to eval after 500.
    pub fn paper() -> Self {
        Self {
            model: ModelConfig::paper(),
            short_side: 180,
            epochs: 1200,
            batch_size: 16,
            steps_per_epoch: 0,
            learning_rate: 1e-4,
            lr_step_epochs: 500,
            lr_gamma: 0.1,
            beta: 3.0,
            gamma: 0.0,
            bn_eval_after_first_drop: true,
            pairs_top_n: 20,
            pair_retrieval: WeightFree::default(),
            max_pair_distance_l1_m: 20.0,
            val_fraction: 0.05,
            colour_jitter: 0.2,
            seed: 0,
            pretrained: true,
            freeze_backbone: Freeze::None,
            translation_frame: TranslationFrame::World,
            pool_refresh_epochs: 1,
            fill_holes: false,
            input_scale: 1.0,
        }
    }

    /// Sized for 2 CPU cores: torchvision's MobileNetV2 with its ImageNet weights, frozen (its
    /// BatchNorm statistics kept), the correlation-volume head on its 3x5 feature map
    /// ([`ModelConfig::cpu_correlation`]), translation in the NN camera's frame, 8 epochs of 250
    /// steps at batch 16 (a step on cached features takes ~0.03 s), Adam 1e-3 ×0.1 at epoch 6,
    /// synthetic views made anew every 4 epochs. Chosen by measurement (docs/experiments/retrieval-and-regressor.md: the
    /// spatial-token Transformer of [`ModelConfig::cpu_imagenet`] did not move the rotation off
    /// its NN's; the correlation head does).
    pub fn cpu() -> Self {
        Self {
            model: ModelConfig::cpu_correlation(),
            epochs: 8,
            steps_per_epoch: 250,
            lr_step_epochs: 6,
            pool_refresh_epochs: 4,
            pretrained: true,
            freeze_backbone: Freeze::All,
            translation_frame: TranslationFrame::NnCamera,
            ..Self::cpu_scratch()
        }
    }

    /// Beyond the paper: the pose read from correspondences (issue 35). XFeat's network, frozen
    /// (`xfeat.pt`), gives dense descriptors of the views at twice their size (the demo's
    /// 160x90 at 320x180, read by XFeat at 320x192: 40x24 cells, pooled to 20x12), and the
    /// correspondence head ([`ModelConfig::cpu_xfeat`]) solves the pose from their soft matches
    /// and the NN's metric depth; it learns the matching's projection, temperature and the
    /// correspondence weights through the solver, at Adam 1e-4 (the paper's rate; 1e-3 moved
    /// the projection off XFeat's matching and cost 0.09 m on the demo). Otherwise the `cpu`
    /// preset's schedule.
    pub fn cpu_xfeat() -> Self {
        Self {
            model: ModelConfig::cpu_xfeat(),
            input_scale: 2.0,
            learning_rate: 1e-4,
            ..Self::cpu()
        }
    }

    /// The `cpu` preset before the correlation head: the frozen ImageNet MobileNetV2's map as a
    /// 3x5 grid of 128-d spatial tokens into the small 2-layer Transformer
    /// ([`ModelConfig::cpu_imagenet`]), 12 epochs of 40 steps, Adam 1e-3 ×0.1 at epoch 8, a new
    /// pool of synthetic views every epoch. Measured better than the correlation head on real
    /// redkitchen, worse on the street (docs/experiments/redkitchen.md).
    pub fn cpu_tokens() -> Self {
        Self {
            model: ModelConfig::cpu_imagenet(),
            pretrained: true,
            freeze_backbone: Freeze::All,
            translation_frame: TranslationFrame::NnCamera,
            ..Self::cpu_scratch()
        }
    }

    /// The earlier CPU preset, needing no weights: ResNet-18 at width 0.25 from random weights,
    /// pooled embeddings, the small Transformer, world-frame translation, 72 px short side, 12
    /// epochs of 40 steps at batch 16, Adam 1e-3 ×0.1 at epoch 8.
    pub fn cpu_scratch() -> Self {
        Self {
            model: ModelConfig::cpu(),
            short_side: 72,
            epochs: 12,
            batch_size: 16,
            steps_per_epoch: 40,
            learning_rate: 1e-3,
            lr_step_epochs: 8,
            pretrained: false,
            ..Self::paper()
        }
    }

    /// The named presets.
    pub const PRESETS: [&'static str; 5] =
        ["cpu", "cpu-xfeat", "cpu-tokens", "cpu-scratch", "paper"];

    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "cpu" => Some(Self::cpu()),
            "cpu-xfeat" => Some(Self::cpu_xfeat()),
            "cpu-tokens" => Some(Self::cpu_tokens()),
            "cpu-scratch" => Some(Self::cpu_scratch()),
            _ => None,
        }
    }

    /// The network input size for training views of `(width, height)` ([`Self::input_scale`]).
    pub fn input_size(&self, size: (u32, u32)) -> (u32, u32) {
        scale_size(size, self.input_scale)
    }

    /// Steps in one epoch for a number of real pairs.
    pub fn steps_for(&self, pairs: usize) -> usize {
        let all = pairs.div_ceil(self.batch_size.max(1)).max(1);
        if self.steps_per_epoch == 0 {
            all
        } else {
            self.steps_per_epoch
        }
    }

    /// Learning rate at an epoch (step decay).
    pub fn lr_at(&self, epoch: usize) -> f64 {
        self.learning_rate
            * self
                .lr_gamma
                .powi((epoch / self.lr_step_epochs.max(1)) as i32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The preset files under `configs/` are the presets (regenerate with
    /// `reloc train --preset cpu|paper --print-config --dataset x --depth y --out z`).
    #[test]
    fn config_files_match_presets() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for (file, preset) in [
            ("cpu.toml", TrainConfig::cpu()),
            ("cpu-xfeat.toml", TrainConfig::cpu_xfeat()),
            ("cpu-tokens.toml", TrainConfig::cpu_tokens()),
            ("cpu-scratch.toml", TrainConfig::cpu_scratch()),
            ("paper.toml", TrainConfig::paper()),
        ] {
            let text = std::fs::read_to_string(dir.join(file)).unwrap();
            let parsed: TrainConfig = toml::from_str(&text).unwrap();
            assert_eq!(parsed, preset, "{file}");
        }
        // A config from before `pair_retrieval` existed means the thumbnail it was mined with.
        let old = std::fs::read_to_string(dir.join("cpu-scratch.toml"))
            .unwrap()
            .split("[pair_retrieval]")
            .next()
            .unwrap()
            .to_string();
        let parsed: TrainConfig = toml::from_str(&old).unwrap();
        assert_eq!(
            parsed.pair_retrieval,
            WeightFree::Thumbnail(Default::default())
        );
        assert_eq!(TrainConfig::paper().steps_for(100), 7);
        assert_eq!(TrainConfig::cpu().steps_for(100), 250);
        assert_eq!(TrainConfig::cpu_scratch().steps_for(100), 40);
        assert!((TrainConfig::paper().lr_at(500) - 1e-5).abs() < 1e-12);
    }
}
