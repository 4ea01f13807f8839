//! Opening datasets with the reader options given on the command line (one place, so every
//! command reads a dataset the same way).

use std::path::Path;
use std::sync::OnceLock;

use reloc_data::{DataError, OpenOptions, Scene};

static OPTIONS: OnceLock<OpenOptions> = OnceLock::new();

/// Parse `--seven-scenes`: `file` (the reader's default: `camera-intrinsics.txt` when present,
/// else f = 585; raw, unregistered depth) or `kinect` (colour f = 525 and the depth registered
/// into the colour camera, see `reloc_data::DepthRegistration::kinect_7scenes`).
pub fn options_from_args(seven_scenes: &str) -> anyhow::Result<OpenOptions> {
    let seven_scenes = match seven_scenes {
        "file" => Default::default(),
        "kinect" => reloc_data::sevenscenes::SevenScenesOptions::kinect(),
        other => anyhow::bail!("--seven-scenes `{other}`: expected file or kinect"),
    };
    Ok(OpenOptions {
        seven_scenes,
        ..Default::default()
    })
}

/// Set the options once, at start-up.
pub fn set_options(options: OpenOptions) {
    let _ = OPTIONS.set(options);
}

/// Open a dataset of any layout with the command line's reader options.
pub fn open(path: &Path) -> Result<Scene, DataError> {
    reloc_data::open_with(path, OPTIONS.get_or_init(OpenOptions::default))
}
