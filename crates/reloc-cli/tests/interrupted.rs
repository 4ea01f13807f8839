//! Stages killed at a random moment (SIGKILL) and run again give the same outputs as an
//! uninterrupted run, byte for byte (the stages are deterministic), and a killed stage never
//! leaves a manifest that a later stage would read as good (issue 12): `world generate`, `depth`
//! and `synth`. `reloc train`'s resume
//! has its own test (`train_resume.rs`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::reloc;

/// Every file under `root` (relative path → bytes).
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// Starts `reloc args`, kills it as soon as `out` holds at least `files_written` files, and
/// says whether it was still running then (a kill half way through its writing).
fn kill_when(args: &[&str], out: &Path, files_written: usize) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let running = loop {
        if child.try_wait().unwrap().is_some() {
            break false;
        }
        if out.is_dir() && count_files(out) >= files_written {
            break true;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let _ = child.kill(); // SIGKILL on Unix
    let _ = child.wait();
    running
}

fn count_files(root: &Path) -> usize {
    let mut n = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                n += 1;
            }
        }
    }
    n
}

/// The outputs of `make(out)` run whole equal those of a run killed at several moments and
/// run again; the manifest `manifest` never survives a kill half way.
fn killed_and_rerun_is_identical(label: &str, manifest: &str, make: impl Fn(&Path) -> Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let args = make(&whole);
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    reloc(&a);
    let expected = files(&whole);
    let mut interrupted = 0;
    for (k, fraction) in [0.2, 0.5, 0.8].into_iter().enumerate() {
        let out = dir.path().join(format!("killed{k}"));
        let args = make(&out);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let at = ((expected.len() as f64 * fraction) as usize).max(1);
        if kill_when(&a, &out, at) {
            interrupted += 1;
            assert!(
                !out.join(manifest).exists() || files(&out).len() == expected.len(),
                "{label}: a kill at {fraction} left {manifest} beside incomplete output"
            );
        }
        reloc(&a);
        let got = files(&out);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            expected.keys().collect::<Vec<_>>(),
            "{label}: files after a kill at {fraction} and a rerun"
        );
        for (p, bytes) in &expected {
            assert!(
                got[p] == *bytes,
                "{label}: {} differs after a kill and a rerun",
                p.display()
            );
        }
    }
    assert!(
        interrupted > 0,
        "{label}: every run finished before its kill: the test proved nothing"
    );
}

#[test]
fn world_generate_killed_and_rerun_is_identical() {
    killed_and_rerun_is_identical("world generate", "dataset.json", |out| {
        [
            "world",
            "generate",
            "--preset",
            "street",
            "--size",
            "96x54",
            "--frames",
            "40,20",
            "--overwrite",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.to_str().unwrap().to_string()])
        .collect()
    });
}

/// A 96x54 street with 40 training and 6 test frames in `dir/world`; its path.
fn small_world(dir: &Path) -> String {
    let ws = dir.join("world").to_str().unwrap().to_string();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "96x54", "--frames", "40,6", "--out",
        &ws,
    ]);
    ws
}

#[test]
fn depth_killed_and_rerun_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let ws = small_world(dir.path());
    killed_and_rerun_is_identical("depth", "depth.json", |out| {
        [
            "depth",
            "--dataset",
            &ws,
            "--sparse",
            "simulate",
            "--dense",
            "densify",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.to_str().unwrap().to_string()])
        .collect()
    });
}

#[test]
fn synth_killed_and_rerun_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let ws = small_world(dir.path());
    let ds = dir.path().join("depth").to_str().unwrap().to_string();
    reloc(&[
        "depth",
        "--dataset",
        &ws,
        "--sparse",
        "simulate",
        "--dense",
        "densify",
        "--out",
        &ds,
    ]);
    killed_and_rerun_is_identical("synth", "dataset.json", |out| {
        [
            "synth",
            "--dataset",
            &ws,
            "--depth",
            &ds,
            "--mode",
            "out",
            "--per-image",
            "2",
            "--seed",
            "3",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.to_str().unwrap().to_string()])
        .collect()
    });
}
