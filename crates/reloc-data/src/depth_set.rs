//! A folder of fused depth maps written by `reloc depth` (documented in `docs/formats.md`):
//!
//! ```text
//! DIR/depth.json        {format: "reloc-depth", version: 1, depth_scale_m, sparse, dense, frames: [...]}
//! DIR/maps/<stem>.png   16-bit depth, metres = value × depth_scale_m, 0 = invalid
//! ```
//! Each frame record names the dataset frame, its map file (relative), the map size and the
//! intrinsics at that size, and the per-image fusion report (free-form JSON).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use reloc_geometry::PinholeCamera;
use serde::{Deserialize, Serialize};

use crate::{load_depth_png, DataError, DepthMap};

pub const FORMAT: &str = "reloc-depth";
pub const MANIFEST: &str = "depth.json";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthSetFrame {
    pub name: String,
    pub file: String,
    pub camera: PinholeCamera,
    #[serde(default)]
    pub report: serde_json::Value,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthSet {
    pub format: String,
    pub version: u32,
    pub depth_scale_m: f64,
    pub sparse: String,
    pub dense: String,
    pub frames: Vec<DepthSetFrame>,
}

impl DepthSet {
    pub fn new(depth_scale_m: f64, sparse: impl Into<String>, dense: impl Into<String>) -> Self {
        Self {
            format: FORMAT.into(),
            version: 1,
            depth_scale_m,
            sparse: sparse.into(),
            dense: dense.into(),
            frames: Vec::new(),
        }
    }

    /// Map file name for a frame name: extension dropped, `.png` added, sub-folders kept.
    pub fn file_for(name: &str) -> String {
        format!("maps/{}.png", crate::name_stem(name))
    }

    pub fn by_name(&self) -> HashMap<&str, &DepthSetFrame> {
        self.frames.iter().map(|f| (f.name.as_str(), f)).collect()
    }
}

/// Read `DIR/depth.json`.
pub fn read(dir: &Path) -> Result<DepthSet, DataError> {
    let path = dir.join(MANIFEST);
    let text = crate::text::read_text(&path)?;
    let set: DepthSet = serde_json::from_str(&text).map_err(|e| {
        DataError::parse(
            path.display().to_string(),
            e.line(),
            "depth.json",
            e.to_string(),
        )
    })?;
    if set.format != FORMAT {
        return Err(DataError::parse(
            path.display().to_string(),
            1,
            "format",
            format!("expected `{FORMAT}`"),
        ));
    }
    Ok(set)
}

/// Load one map of a depth set.
pub fn load_map(dir: &Path, set: &DepthSet, frame: &DepthSetFrame) -> Result<DepthMap, DataError> {
    let path: PathBuf = dir.join(&frame.file);
    load_depth_png(&path, set.depth_scale_m, &[0])
}

/// Write `DIR/depth.json` atomically.
pub fn write(dir: &Path, set: &DepthSet) -> Result<(), DataError> {
    let json = serde_json::to_string_pretty(set).map_err(|e| DataError::Invalid {
        file: dir.join(MANIFEST).display().to_string(),
        message: e.to_string(),
    })?;
    crate::reloc_layout::write_atomic(&dir.join(MANIFEST), json.as_bytes())
}
