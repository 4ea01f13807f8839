//! One entry point for every dataset layout.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cambridge::CambridgeOptions;
use crate::sevenscenes::SevenScenesOptions;
use crate::{DataError, Scene};

/// The dataset layouts reloc reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// reloc's own layout (`dataset.json`), written by `reloc world generate` and later stages.
    Reloc,
    /// Cambridge Landmarks (`dataset_train.txt` / `dataset_test.txt`).
    Cambridge,
    /// Microsoft 7-Scenes (`seq-NN/frame-NNNNNN.*`).
    SevenScenes,
    /// A COLMAP model (`cameras`, `images`, `points3D` as `.txt` or `.bin`).
    Colmap,
}

/// Options of every reader, for [`open_with`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenOptions {
    pub cambridge: CambridgeOptions,
    pub seven_scenes: SevenScenesOptions,
}

fn colmap_model_dir(dir: &Path) -> Option<PathBuf> {
    [
        dir.to_path_buf(),
        dir.join("sparse").join("0"),
        dir.join("sparse"),
    ]
    .into_iter()
    .find(|d| d.join("cameras.txt").is_file() || d.join("cameras.bin").is_file())
}

/// Detect the layout of a dataset folder from the files it holds.
pub fn detect_layout(path: &Path) -> Result<Layout, DataError> {
    if !path.is_dir() {
        return Err(DataError::Layout {
            path: path.to_path_buf(),
            message: if path.exists() {
                "is not a folder; pass the dataset folder".into()
            } else {
                "does not exist".into()
            },
        });
    }
    if path.join(crate::reloc_layout::MANIFEST).is_file() {
        return Ok(Layout::Reloc);
    }
    if path.join("dataset_train.txt").is_file() || path.join("dataset_test.txt").is_file() {
        return Ok(Layout::Cambridge);
    }
    if crate::sevenscenes::looks_like_scene(path) {
        return Ok(Layout::SevenScenes);
    }
    if colmap_model_dir(path).is_some() {
        return Ok(Layout::Colmap);
    }
    Err(DataError::Layout {
        path: path.to_path_buf(),
        message: "unrecognised dataset layout: expected dataset.json (reloc), dataset_train.txt/dataset_test.txt \
                  (Cambridge Landmarks), seq-NN/frame-NNNNNN.pose.txt (7-Scenes) or cameras.txt/.bin (COLMAP)"
            .into(),
    })
}

/// Open a dataset folder of any supported layout with default options.
pub fn open(path: &Path) -> Result<Scene, DataError> {
    open_with(path, &OpenOptions::default())
}

/// Open a dataset folder of any supported layout.
pub fn open_with(path: &Path, options: &OpenOptions) -> Result<Scene, DataError> {
    match detect_layout(path)? {
        Layout::Reloc => crate::reloc_layout::read(path),
        Layout::Cambridge => crate::cambridge::open_scene(path, &options.cambridge),
        Layout::SevenScenes => crate::sevenscenes::open_scene(path, &options.seven_scenes),
        Layout::Colmap => {
            let dir = colmap_model_dir(path).unwrap_or_else(|| path.to_path_buf());
            crate::colmap::open_scene(&dir)
        }
    }
}
