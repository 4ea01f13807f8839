//! Opening datasets with the reader options given on the command line (one place, so every
//! command reads a dataset the same way).

use std::path::Path;
use std::sync::OnceLock;

use anyhow::Context;
use reloc_data::{OpenOptions, Scene};

static OPTIONS: OnceLock<OpenOptions> = OnceLock::new();

/// Set the options once, at start-up (from `--seven-scenes`).
pub fn set_options(options: OpenOptions) {
    let _ = OPTIONS.set(options);
}

/// Open a dataset of any layout with the command line's reader options.
pub fn open(path: &Path) -> anyhow::Result<Scene> {
    reloc_data::open_with(path, OPTIONS.get_or_init(OpenOptions::default))
        .with_context(|| format!("opening {}", path.display()))
}
