use std::path::PathBuf;

use reloc_geometry::{PinholeCamera, Pose};
use serde::{Deserialize, Serialize};

/// Which split a frame belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

impl Split {
    pub fn as_str(&self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// Where the metric depth of a frame can be read from, if anywhere.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DepthSource {
    /// A 16-bit PNG: depth in metres = value × `scale_m`; the listed values are invalid.
    Png16 {
        path: PathBuf,
        scale_m: f64,
        invalid: Vec<u16>,
        /// Whether the depth is registered to the colour image (false for 7-Scenes' raw depth).
        registered: bool,
        /// Applied on loading when present: the depth is re-projected into the colour camera
        /// (then `registered` is true).
        #[serde(default)]
        registration: Option<Box<crate::registration::DepthRegistration>>,
    },
    /// A COLMAP dense depth map (`*.geometric.bin` / `*.photometric.bin`), metres.
    ColmapBin { path: PathBuf },
    /// A kapture depth map: `width × height` little-endian float32, metres
    /// ([`crate::kapture::read_raw_depth`]), reprojected into the colour camera on loading when
    /// `registration` is given.
    RawF32 {
        path: PathBuf,
        width: u32,
        height: u32,
        #[serde(default)]
        registration: Option<Box<crate::registration::DepthRegistration>>,
    },
}

/// One posed image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// The image name as the dataset writes it (e.g. `seq1/frame00001.png`); used to match
    /// predictions with ground truth.
    pub name: String,
    /// Path of the colour image (may not exist for pose-only datasets such as the bare Cambridge
    /// lists).
    pub image_path: PathBuf,
    pub pose: Pose,
    pub camera: PinholeCamera,
    pub depth: Option<DepthSource>,
    pub split: Split,
    /// Sequence the frame belongs to, where the dataset says.
    pub sequence: Option<String>,
}

/// What a reader noticed and repaired or skipped while loading: the quirks of real files.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LoadReport {
    /// Human-readable warnings, each naming the file and line.
    pub warnings: Vec<String>,
    /// Quaternions far from unit norm (see each reader; Cambridge: |q| off by more than 1e-2).
    /// All quaternions are normalised.
    pub non_unit_quaternions: usize,
    /// Entries (lines, images) skipped because they were corrupt.
    pub skipped: usize,
    /// Whether intrinsics were not in the files and defaults were used.
    pub default_intrinsics: bool,
    /// Entries that could not be read and were left out because the reader was asked to skip
    /// bad entries (`OpenOptions::skip_bad`, `--skip-bad`); without it they are errors.
    #[serde(default)]
    pub bad: Vec<Skipped>,
}

/// A frame or file left out under `--skip-bad`, and why: what a command lists in its
/// `skipped.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Skipped {
    /// The file that could not be read (a pose list with its line, an image, a depth map).
    pub file: String,
    /// The frame it belonged to, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    /// The error, as it would have been reported without `--skip-bad`.
    pub reason: String,
}

impl Skipped {
    /// One entry from an error (`file` names the file; the error's text is the reason).
    pub fn new(
        file: impl Into<String>,
        frame: Option<&str>,
        reason: impl std::fmt::Display,
    ) -> Self {
        Self {
            file: file.into(),
            frame: frame.map(str::to_string),
            reason: reason.to_string(),
        }
    }
}

impl LoadReport {
    pub fn merge(&mut self, other: LoadReport) {
        self.warnings.extend(other.warnings);
        self.non_unit_quaternions += other.non_unit_quaternions;
        self.skipped += other.skipped;
        self.default_intrinsics |= other.default_intrinsics;
        self.bad.extend(other.bad);
    }
}

/// A dataset: frames with poses, intrinsics, optional depth and a split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    pub name: String,
    pub root: PathBuf,
    pub frames: Vec<Frame>,
    pub report: LoadReport,
}

impl Scene {
    pub fn split(&self, split: Split) -> impl Iterator<Item = &Frame> {
        self.frames.iter().filter(move |f| f.split == split)
    }

    pub fn count(&self, split: Split) -> usize {
        self.split(split).count()
    }

    /// Whether there are training frames and every one has its own depth (RGB-D, rendered
    /// worlds, COLMAP dense maps).
    pub fn train_frames_have_depth(&self) -> bool {
        self.count(Split::Train) > 0 && self.split(Split::Train).all(|f| f.depth.is_some())
    }
}
