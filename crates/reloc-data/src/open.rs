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
    /// A kapture (`sensors/`, or `mapping/` and `query/`; formats 1.0 and 1.1).
    Kapture,
}

/// Options of every reader, for [`open_with`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OpenOptions {
    pub cambridge: CambridgeOptions,
    pub seven_scenes: SevenScenesOptions,
    /// Read files a dataset file names outside the dataset folder (refused by default:
    /// `reloc_data::safe_path`).
    #[serde(default)]
    pub allow_outside: bool,
    /// Leave out the entries that cannot be read (a pose that is not a number, a degenerate
    /// rotation) and list them in `LoadReport::bad`, instead of stopping at the first
    /// (`--skip-bad`); applies to every reader, over its own options' `skip_bad`.
    #[serde(default)]
    pub skip_bad: bool,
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
    if crate::kapture::looks_like_kapture(path) {
        return Ok(Layout::Kapture);
    }
    if colmap_model_dir(path).is_some() {
        return Ok(Layout::Colmap);
    }
    Err(DataError::Layout {
        path: path.to_path_buf(),
        message: "unrecognised dataset layout: expected dataset.json (reloc), dataset_train.txt/dataset_test.txt \
                  (Cambridge Landmarks), seq-NN/frame-NNNNNN.pose.txt (7-Scenes), sensors/sensors.txt (kapture) or cameras.txt/.bin (COLMAP)"
            .into(),
    })
}

/// Open a dataset folder of any supported layout with default options.
pub fn open(path: &Path) -> Result<Scene, DataError> {
    open_with(path, &OpenOptions::default())
}

/// Open a dataset folder of any supported layout.
pub fn open_with(path: &Path, options: &OpenOptions) -> Result<Scene, DataError> {
    let cambridge = crate::cambridge::CambridgeOptions {
        skip_bad: options.cambridge.skip_bad || options.skip_bad,
        ..options.cambridge.clone()
    };
    let seven_scenes = crate::sevenscenes::SevenScenesOptions {
        skip_bad: options.seven_scenes.skip_bad || options.skip_bad,
        ..options.seven_scenes.clone()
    };
    match detect_layout(path)? {
        Layout::Reloc => {
            crate::reloc_layout::read_with_options(path, options.allow_outside, options.skip_bad)
        }
        Layout::Cambridge => crate::cambridge::open_scene(path, &cambridge)
            .and_then(|s| inside_or_allowed(s, path, options, "dataset_*.txt")),
        Layout::SevenScenes => crate::sevenscenes::open_scene(path, &seven_scenes),
        Layout::Colmap => {
            let dir = colmap_model_dir(path).unwrap_or_else(|| path.to_path_buf());
            crate::colmap::open_scene(&dir)
                .and_then(|s| inside_or_allowed(s, path, options, "images.txt/.bin"))
        }
        Layout::Kapture => crate::kapture::open_kapture(path, options.skip_bad),
    }
}

/// `scene` unless a frame's name — the image path relative to the dataset as the list or the
/// model names it — could lead out of the dataset folder (`..`, absolute, ...:
/// [`crate::safe_path::name_fault`]) and `options` does not allow that.
fn inside_or_allowed(
    scene: Scene,
    root: &Path,
    options: &OpenOptions,
    list: &str,
) -> Result<Scene, DataError> {
    if options.allow_outside {
        return Ok(scene);
    }
    for f in &scene.frames {
        if let Some(why) = crate::safe_path::name_fault(&f.name) {
            return Err(DataError::Invalid {
                file: root.join(list).display().to_string(),
                message: format!(
                    "frame {:?}: {why}; reloc reads such a file only with --allow-outside-files",
                    f.name
                ),
            });
        }
    }
    Ok(scene)
}
