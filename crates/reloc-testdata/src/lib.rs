//! Test support for reloc's real-data tests: where the shared real data and weights are, and one
//! rule for what happens when they are absent.
//!
//! On a developer's machine a test whose data is missing prints `SKIP <test>: <why>` and passes.
//! Under CI it must not: when `RELOC_REQUIRE_DATA=1` (set by `.ci/run`), or when `CI` is set and
//! `RELOC_DATA` / `RELOC_WEIGHTS` name a folder, a missing file is a failure that names it — a CI
//! that lost its data would otherwise stay green. Every test that found its data appends its name
//! to the file `$RELOC_REAL_LOG` (when set), from which `.ci/run` prints how many tests ran on
//! real data.

use std::io::Write;
use std::path::{Path, PathBuf};

/// `$RELOC_DATA`, else `../shared/data` beside the repository (the project's layout).
pub fn data_dir() -> PathBuf {
    dir_from("RELOC_DATA", "data")
}

/// `$RELOC_WEIGHTS`, else `../shared/weights` beside the repository.
pub fn weights_dir() -> PathBuf {
    dir_from("RELOC_WEIGHTS", "weights")
}

fn dir_from(var: &str, shared: &str) -> PathBuf {
    std::env::var_os(var).map(PathBuf::from).unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared")
            .join(shared)
    })
}

/// Whether a missing real file fails the test instead of skipping it (see the crate docs).
pub fn required() -> bool {
    let set = |v: &str| std::env::var_os(v).is_some_and(|s| !s.is_empty());
    std::env::var("RELOC_REQUIRE_DATA").is_ok_and(|v| v == "1")
        || (set("CI") && (set("RELOC_DATA") || set("RELOC_WEIGHTS")))
}

/// `rel` under [`data_dir`] when it exists (file or folder); else `None` after printing why, or a
/// panic under CI ([`required`]).
pub fn data(rel: &str, test: &str) -> Option<PathBuf> {
    require(data_dir().join(rel), test, "RELOC_DATA")
}

/// `rel` under [`weights_dir`], as [`data`].
pub fn weights(rel: &str, test: &str) -> Option<PathBuf> {
    require(weights_dir().join(rel), test, "RELOC_WEIGHTS")
}

/// `path` when it exists; else `None` after printing `SKIP test: path not found (set var)`, or
/// a panic saying so under CI ([`required`]).
pub fn require(path: PathBuf, test: &str, var: &str) -> Option<PathBuf> {
    if path.exists() {
        record(test);
        return Some(path);
    }
    let why = format!("{test}: {} not found (set {var})", path.display());
    if required() {
        panic!("{why}: real data is required here (RELOC_REQUIRE_DATA=1 or CI with {var} set)");
    }
    println!("SKIP {why}");
    None
}

fn record(test: &str) {
    if let Some(log) = std::env::var_os("RELOC_REAL_LOG") {
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
        {
            // One write per line: tests on several threads append to the same file.
            let _ = f.write_all(format!("{test}\n").as_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_path_is_returned() {
        let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        assert_eq!(
            require(here.clone(), "reloc-testdata self-test", "X"),
            Some(here)
        );
    }

    #[test]
    fn a_missing_path_skips_or_fails_by_the_rule() {
        let missing = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("no-such-file");
        let got = std::panic::catch_unwind(|| require(missing, "reloc-testdata self-test", "X"));
        if required() {
            assert!(got.is_err(), "under CI a missing file must fail");
        } else {
            assert_eq!(got.ok(), Some(None));
        }
    }
}
