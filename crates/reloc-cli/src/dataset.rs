//! Opening datasets with the reader options given on the command line (one place, so every
//! command reads a dataset the same way), and `--skip-bad`'s screening and `skipped.json`.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::Context;
use reloc_data::{OpenOptions, Scene, Skipped};
use reloc_pipeline::screen::{self, Needs};

static OPTIONS: OnceLock<OpenOptions> = OnceLock::new();

/// Set the options once, at start-up (from `--seven-scenes`, `--allow-outside-files`,
/// `--skip-bad`).
pub fn set_options(options: OpenOptions) {
    let _ = OPTIONS.set(options);
}

fn options() -> &'static OpenOptions {
    OPTIONS.get_or_init(OpenOptions::default)
}

/// Whether `--skip-bad` was given.
pub fn skip_bad() -> bool {
    options().skip_bad
}

/// Open a dataset of any layout with the command line's reader options.
pub fn open(path: &Path) -> anyhow::Result<Scene> {
    reloc_data::open_with(path, options()).with_context(|| format!("opening {}", path.display()))
}

/// A dataset opened for a stage that reads the files `needs` names; with `--skip-bad`, the
/// frames with a file that cannot be read are left out (and printed), and [`Opened::finish`]
/// writes the list.
pub struct Opened {
    pub scene: Scene,
    /// `None` without `--skip-bad`.
    pub skipped: Option<Vec<Skipped>>,
}

/// [`open`], then, with `--skip-bad`, [`screen::screen`] for `needs`.
pub fn open_for(path: &Path, needs: Needs) -> anyhow::Result<Opened> {
    let scene = open(path)?;
    if !skip_bad() {
        return Ok(Opened {
            scene,
            skipped: None,
        });
    }
    let s = screen::screen(&scene, needs, &crate::progress::Bars::default());
    for k in &s.skipped {
        eprintln!("skipped (--skip-bad): {}", k.reason);
    }
    if !s.skipped.is_empty() {
        eprintln!(
            "{} frame(s) of {} skipped (--skip-bad); listed in {}",
            s.skipped.len(),
            path.display(),
            screen::SKIPPED_FILE
        );
    }
    Ok(Opened {
        scene: s.scene,
        skipped: Some(s.skipped),
    })
}

impl Opened {
    /// With `--skip-bad`: write the list of what was skipped beside the stage's output `out`
    /// (`out/skipped.json`, or `<stem>.skipped.json` beside a file output), with `extra`
    /// entries the stage itself skipped.
    pub fn finish(&self, out: &Path, out_is_file: bool, extra: &[Skipped]) -> anyhow::Result<()> {
        if let Some(list) = &self.skipped {
            let all: Vec<Skipped> = list.iter().chain(extra).cloned().collect();
            screen::write_skipped(&screen::skipped_path(out, out_is_file), &all)?;
        }
        Ok(())
    }
}

/// What a stage itself skipped (messages naming the file and frame) as list entries.
pub fn stage_skipped(dataset: &Path, messages: &[String]) -> Vec<Skipped> {
    messages
        .iter()
        .map(|m| Skipped::new(dataset.display().to_string(), None, m))
        .collect()
}
