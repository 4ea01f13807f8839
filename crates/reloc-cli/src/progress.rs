//! The pipeline's progress on the terminal: one indicatif bar per piece of work, messages on
//! stderr above it.

use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use reloc_pipeline::Progress;

/// Bars and lines on stderr.
#[derive(Default)]
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    fn with(&self, f: impl FnOnce(&ProgressBar)) {
        if let Ok(guard) = self.bar.lock() {
            if let Some(b) = guard.as_ref() {
                f(b);
            }
        }
    }
}

impl Progress for Bars {
    fn start(&self, what: &str, total: u64) {
        let bar = ProgressBar::new(total).with_message(what.to_string());
        bar.set_style(
            ProgressStyle::with_template(
                "{msg} {bar:30} {pos}/{len} [{elapsed} < {eta}, {per_sec}] {prefix}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        if let Ok(mut guard) = self.bar.lock() {
            if let Some(old) = guard.replace(bar) {
                old.finish_and_clear();
            }
        }
    }
    fn set_total(&self, total: u64) {
        self.with(|b| b.set_length(total));
    }
    fn set(&self, done: u64) {
        self.with(|b| b.set_position(done));
    }
    fn inc(&self) {
        self.with(|b| b.inc(1));
    }
    fn status(&self, text: &str) {
        self.with(|b| b.set_prefix(text.to_string()));
    }
    fn finish(&self) {
        if let Ok(mut guard) = self.bar.lock() {
            if let Some(b) = guard.take() {
                b.finish_and_clear();
            }
        }
    }
    fn message(&self, text: &str) {
        match self.bar.lock().ok().as_deref().and_then(|b| b.clone()) {
            Some(b) => b.println(text),
            None => eprintln!("{text}"),
        }
    }
}
