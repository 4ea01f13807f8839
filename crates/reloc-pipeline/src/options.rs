//! The stages' options as types, parsed and checked before any work starts: enum-like flags are
//! enums (`clap::ValueEnum` with the `clap` feature), source specs (`nvm:P`,
//! `onnx:MODEL[:WxH][:depth]`) are parsed into variants, sizes and grids into numbers.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use reloc_data::Split;
use reloc_depth::dense::DenseKind;
use serde::{Deserialize, Serialize};

use crate::error::{PipelineError, Result};

/// Which frames of a dataset a stage reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum FrameSplit {
    Train,
    Test,
    All,
}

impl FrameSplit {
    /// Whether a frame of `split` is read.
    pub fn admits(self, split: Split) -> bool {
        match self {
            Self::All => true,
            Self::Train => split == Split::Train,
            Self::Test => split == Split::Test,
        }
    }
    /// The dataset split (`None` = all frames).
    pub fn split(self) -> Option<Split> {
        match self {
            Self::Train => Some(Split::Train),
            Self::Test => Some(Split::Test),
            Self::All => None,
        }
    }
}

/// How 7-Scenes datasets are read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SevenScenesReading {
    /// `camera-intrinsics.txt` when present, else f = 585; raw depth, not registered to colour.
    #[default]
    File,
    /// Colour f = 525 and the depth registered into the colour camera with the Kinect
    /// calibration (`reloc_data::DepthRegistration::kinect_7scenes`).
    Kinect,
}

impl SevenScenesReading {
    /// The dataset reader's options.
    pub fn open_options(self) -> reloc_data::OpenOptions {
        reloc_data::OpenOptions {
            seven_scenes: match self {
                Self::File => Default::default(),
                Self::Kinect => reloc_data::sevenscenes::SevenScenesOptions::kinect(),
            },
            ..Default::default()
        }
    }
}

/// Sparse metric depth of `reloc depth`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SparseSource {
    /// The frames' own depth (RGB-D, COLMAP dense maps, exact rendered depth).
    Dataset,
    /// MVS-like sparsification of the frames' exact depth.
    Simulate,
    /// SfM points of an NVM_V3 file observed by each image.
    Nvm(PathBuf),
    /// SfM points of a COLMAP model folder observed by each image.
    Colmap(PathBuf),
    /// The points of a kapture's `reconstruction/` observed by each image.
    Kapture(PathBuf),
}

impl FromStr for SparseSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dataset" => Ok(Self::Dataset),
            "simulate" => Ok(Self::Simulate),
            _ => match (s.strip_prefix("nvm:"), s.strip_prefix("colmap:")) {
                (Some(p), _) if !p.is_empty() => Ok(Self::Nvm(p.into())),
                (_, Some(p)) if !p.is_empty() => Ok(Self::Colmap(p.into())),
                _ => match s.strip_prefix("kapture:") {
                    Some(p) if !p.is_empty() => Ok(Self::Kapture(p.into())),
                    _ => Err(format!(
                        "`{s}`: expected dataset, simulate, nvm:PATH, colmap:DIR or kapture:DIR"
                    )),
                },
            },
        }
    }
}

impl fmt::Display for SparseSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Dataset => write!(f, "dataset"),
            Self::Simulate => write!(f, "simulate"),
            Self::Nvm(p) => write!(f, "nvm:{}", p.display()),
            Self::Colmap(p) => write!(f, "colmap:{}", p.display()),
            Self::Kapture(p) => write!(f, "kapture:{}", p.display()),
        }
    }
}

/// Dense relative depth prior of `reloc depth`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DenseSource {
    /// The built-in edge-aware densification of the sparse depth.
    Densify,
    /// An affine map of the exact inverse depth, blurred and noisy (built-in worlds).
    Simulate,
    /// MiDaS/DPT outputs in a folder (inverse depth unless `:depth`).
    Files { dir: PathBuf, kind: DenseKind },
    /// A user-supplied ONNX depth network run in-process (`onnx` feature); input `size`
    /// (default 384x384), inverse depth unless `:depth`.
    Onnx {
        model: PathBuf,
        size: Option<(u32, u32)>,
        kind: DenseKind,
    },
    /// Sparse depth only.
    None,
}

impl FromStr for DenseSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let kind_of = |rest: &str| match rest.strip_suffix(":depth") {
            Some(d) => (d.to_string(), DenseKind::Depth),
            None => (rest.to_string(), DenseKind::InverseDepth),
        };
        match s {
            "densify" => return Ok(Self::Densify),
            "simulate" => return Ok(Self::Simulate),
            "none" => return Ok(Self::None),
            _ => {}
        }
        if let Some(rest) = s.strip_prefix("files:").filter(|r| !r.is_empty()) {
            let (dir, kind) = kind_of(rest);
            return Ok(Self::Files {
                dir: dir.into(),
                kind,
            });
        }
        if let Some(rest) = s.strip_prefix("onnx:").filter(|r| !r.is_empty()) {
            let (rest, kind) = kind_of(rest);
            let mut parts: Vec<&str> = rest.split(':').collect();
            let size = match parts.last().and_then(|p| parse_size(p).ok()) {
                Some(size) if parts.len() > 1 => {
                    parts.pop();
                    Some(size)
                }
                _ => None,
            };
            return Ok(Self::Onnx {
                model: parts.join(":").into(),
                size,
                kind,
            });
        }
        Err(format!(
            "`{s}`: expected densify, simulate, files:DIR[:depth], onnx:MODEL[:WxH][:depth] or none"
        ))
    }
}

impl fmt::Display for DenseSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let suffix = |k: &DenseKind| if *k == DenseKind::Depth { ":depth" } else { "" };
        match self {
            Self::Densify => write!(f, "densify"),
            Self::Simulate => write!(f, "simulate"),
            Self::None => write!(f, "none"),
            Self::Files { dir, kind } => write!(f, "files:{}{}", dir.display(), suffix(kind)),
            Self::Onnx { model, size, kind } => {
                write!(f, "onnx:{}", model.display())?;
                if let Some((w, h)) = size {
                    write!(f, ":{w}x{h}")?;
                }
                write!(f, "{}", suffix(kind))
            }
        }
    }
}

/// The synthetic views of `reloc synth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ViewMode {
    /// In-Distribution: small perturbations of the training poses.
    In,
    /// Out-of-Distribution with the paper's spreads.
    Out,
    /// Out-of-Distribution with spreads estimated from the training poses.
    Auto,
}

impl ViewMode {
    pub fn name(self) -> &'static str {
        match self {
            Self::In => "in",
            Self::Out => "out",
            Self::Auto => "auto",
        }
    }
}

/// How `reloc localize` finds each query's nearest map image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Retrieval {
    /// GeM on the trained backbone of the model.
    Gem,
    /// GeM on torchvision's ImageNet MobileNetV2.
    Imagenet,
    /// The weight-free spatial colour histogram.
    Histogram,
    /// The weight-free tiny-image thumbnail.
    Thumbnail,
    /// Diagnostic: the NN chosen from the test ground truth.
    Oracle,
}

/// The regression head of `reloc train --head`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum HeadKind {
    /// The paper's Transformer encoder.
    Transformer,
    /// The ablation's MLP (paper Table 3).
    Mlp,
    /// Beyond the paper: an MLP on the correlation volume of the two feature maps.
    Correlation,
}

/// A torchvision backbone of `reloc train --backbone`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum BackboneName {
    #[cfg_attr(feature = "clap", value(name = "mobilenet_v2"))]
    #[serde(rename = "mobilenet_v2")]
    MobilenetV2,
    #[cfg_attr(feature = "clap", value(name = "resnet18"))]
    #[serde(rename = "resnet18")]
    Resnet18,
    #[cfg_attr(feature = "clap", value(name = "resnet34"))]
    #[serde(rename = "resnet34")]
    Resnet34,
    #[cfg_attr(feature = "clap", value(name = "resnet50"))]
    #[serde(rename = "resnet50")]
    Resnet50,
}

impl BackboneName {
    /// The backbone's configuration.
    pub fn config(self) -> reloc_model::BackboneConfig {
        match self {
            Self::MobilenetV2 => reloc_model::BackboneConfig::mobilenet_v2(),
            Self::Resnet18 => reloc_model::BackboneConfig::resnet(18),
            Self::Resnet34 => reloc_model::BackboneConfig::resnet(34),
            Self::Resnet50 => reloc_model::BackboneConfig::resnet(50),
        }
    }
}

/// A built-in world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum WorldPreset {
    /// The Cambridge Street bias: a street walked in four directions.
    Street,
    /// A 7-Scenes-like room.
    Room,
}

impl WorldPreset {
    pub fn name(self) -> &'static str {
        match self {
            Self::Street => "street",
            Self::Room => "room",
        }
    }
}

/// A training config: a named preset (`cpu`, `cpu-tokens`, `cpu-scratch`, `paper`) or a
/// TOML/JSON file with a full `TrainConfig`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TrainPreset {
    Named(String),
    File(PathBuf),
}

impl FromStr for TrainPreset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if reloc_train::TrainConfig::PRESETS.contains(&s) {
            return Ok(Self::Named(s.to_string()));
        }
        let p = PathBuf::from(s);
        if p.is_file() {
            Ok(Self::File(p))
        } else {
            Err(format!(
                "`{s}`: not a preset ({}) and not a readable file",
                reloc_train::TrainConfig::PRESETS.join(", ")
            ))
        }
    }
}

impl TrainPreset {
    /// The config it names or holds.
    pub fn load(&self) -> Result<reloc_train::TrainConfig> {
        match self {
            Self::Named(n) => reloc_train::TrainConfig::preset(n)
                .ok_or_else(|| PipelineError::invalid(format!("unknown training preset `{n}`"))),
            Self::File(p) => {
                let text = crate::error::fs::read_to_string(p)?;
                let parsed = if p.extension().is_some_and(|e| e == "json") {
                    serde_json::from_str(&text).map_err(|e| e.to_string())
                } else {
                    toml::from_str(&text).map_err(|e| e.to_string())
                };
                parsed.map_err(|message| PipelineError::Format {
                    path: p.clone(),
                    message,
                })
            }
        }
    }
}

/// `WxH` (at least 8x8), e.g. `320x180`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: expected WxH, e.g. 320x180"))?;
    let num = |v: &str| v.trim().parse::<u32>().map_err(|e| format!("`{s}`: {e}"));
    let (w, h) = (num(w)?, num(h)?);
    if w < 8 || h < 8 {
        return Err(format!("`{s}`: at least 8x8"));
    }
    Ok((w, h))
}

/// `ROWSxCOLS` of a token or correlation grid, both positive, e.g. `3x5`.
pub fn parse_grid(s: &str) -> Result<[usize; 2], String> {
    s.split_once('x')
        .and_then(|(h, w)| Some([h.parse().ok()?, w.parse().ok()?]))
        .filter(|g: &[usize; 2]| g[0] > 0 && g[1] > 0)
        .ok_or_else(|| format!("`{s}`: ROWSxCOLS, e.g. 3x5"))
}

/// `TRAIN,TEST` frames per sequence, e.g. `60,90`.
pub fn parse_frame_counts(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected TRAIN,TEST"))?;
    let num = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("`{s}`: {e}"));
    Ok((num(a)?, num(b)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_parse_and_print_back() {
        for s in ["dataset", "simulate", "nvm:a/b.nvm", "colmap:sparse/0"] {
            assert_eq!(s.parse::<SparseSource>().unwrap().to_string(), s);
        }
        assert!("nvm:".parse::<SparseSource>().is_err());
        assert!("mvs".parse::<SparseSource>().is_err());
        for s in [
            "densify",
            "simulate",
            "none",
            "files:d",
            "files:d:depth",
            "onnx:m.onnx",
            "onnx:m.onnx:256x192",
            "onnx:m.onnx:256x192:depth",
        ] {
            assert_eq!(s.parse::<DenseSource>().unwrap().to_string(), s);
        }
        assert_eq!(
            "onnx:c:/m.onnx:256x192".parse::<DenseSource>().unwrap(),
            DenseSource::Onnx {
                model: "c:/m.onnx".into(),
                size: Some((256, 192)),
                kind: DenseKind::InverseDepth
            }
        );
        assert!("midas".parse::<DenseSource>().is_err());
    }

    #[test]
    fn sizes_grids_and_counts() {
        assert_eq!(parse_size("320x180"), Ok((320, 180)));
        assert_eq!(parse_size("64X48"), Ok((64, 48)));
        assert!(parse_size("4x4").is_err());
        assert!(parse_size("320").is_err());
        assert_eq!(parse_grid("3x5"), Ok([3, 5]));
        assert!(parse_grid("0x5").is_err());
        assert_eq!(parse_frame_counts("60, 90"), Ok((60, 90)));
        assert!(parse_frame_counts("60").is_err());
    }

    #[test]
    fn frame_split_admits() {
        assert!(FrameSplit::Test.admits(Split::Test) && !FrameSplit::Test.admits(Split::Train));
        assert!(FrameSplit::All.admits(Split::Train) && FrameSplit::All.split().is_none());
    }
}

/// serde as the command line's text (`nvm:PATH`, `onnx:MODEL:WxH`, ...).
macro_rules! serde_as_text {
    ($t:ty) => {
        impl Serialize for $t {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(&self.to_string())
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                String::deserialize(d)?
                    .parse()
                    .map_err(serde::de::Error::custom)
            }
        }
    };
}

serde_as_text!(SparseSource);
serde_as_text!(DenseSource);
