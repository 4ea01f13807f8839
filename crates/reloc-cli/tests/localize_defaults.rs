//! `reloc localize` as a new user types it — a dataset, `--refine pnp`, no model, no retrieval
//! flag — runs: the default retrieval is the one that can run (ImageNet GeM when its weights are
//! found, else the colour histogram) and the command says which.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::process::Command;

mod common;
use common::reloc;

#[test]
fn localize_without_a_model_or_retrieval_flag_runs_and_says_which_retrieval() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    reloc(&[
        "world",
        "generate",
        "--preset",
        "room",
        "--size",
        "96x72",
        "--frames",
        "24,6",
        "--out",
        w.to_str().unwrap(),
    ]);
    // No weights anywhere reloc looks: an empty RELOC_WEIGHTS, HOME and caches in the temp dir.
    let empty = dir.path().join("no-weights");
    std::fs::create_dir_all(&empty).unwrap();
    let out = dir.path().join("loc");
    let run = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args([
            "localize",
            "--dataset",
            w.to_str().unwrap(),
            "--refine",
            "pnp",
        ])
        .args(["--out", out.to_str().unwrap()])
        .env("RELOC_WEIGHTS", &empty)
        .env("HOME", &empty)
        .env("XDG_CACHE_HOME", &empty)
        .env("TORCH_HOME", &empty)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(err.contains("retrieval: histogram"), "{err}");
    let hloc = std::fs::read_to_string(out.join("predictions_hloc.txt")).unwrap();
    let n = hloc
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .count();
    // `--frames 24,6`: two test sequences of 6 frames.
    assert_eq!(n, 12, "{hloc}");
    assert!(out.join("refine_config.json").is_file());
}
