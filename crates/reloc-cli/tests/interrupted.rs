//! Stages killed at a random moment (SIGKILL) and run again give the same outputs as an
//! uninterrupted run, byte for byte (the stages are deterministic), and a killed stage never
//! leaves a manifest that a later stage would read as good (issue 12): `world generate`, `depth`
//! and `synth` (killed after a share of their files), `index build`, `localize` and `demo`
//! (killed after a share of their running time; every file a kill leaves under its final name is
//! complete). `reloc train`'s resume has its own test (`train_resume.rs`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{paths_under, reloc};

/// Every file under `root` (relative path → bytes).
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    paths_under(root)
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (p.strip_prefix(root).unwrap().to_path_buf(), bytes)
        })
        .collect()
}

/// Starts `reloc args`, polls `stop` until it says to kill (or the process ends), kills it
/// (SIGKILL on Unix) and says whether it was still running then.
fn kill_once(args: &[&str], stop: impl Fn() -> bool) -> bool {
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
        if stop() {
            break true;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let _ = child.kill();
    let _ = child.wait();
    running
}

/// Kills `reloc args` as soon as `out` holds at least `files_written` files (a kill half way
/// through its writing).
fn kill_when(args: &[&str], out: &Path, files_written: usize) -> bool {
    kill_once(args, || paths_under(out).len() >= files_written)
}

/// Kills `reloc args` after `after`.
fn kill_after(args: &[&str], after: Duration) -> bool {
    let start = std::time::Instant::now();
    kill_once(args, || start.elapsed() >= after)
}

/// `args` followed by `out` as owned strings (the last argument is the output folder).
fn with_out(args: &[&str], out: &Path) -> Vec<String> {
    args.iter()
        .map(|s| s.to_string())
        .chain([out.to_str().unwrap().to_string()])
        .collect()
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
        with_out(
            &[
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
            ],
            out,
        )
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
        with_out(
            &[
                "depth",
                "--dataset",
                &ws,
                "--sparse",
                "simulate",
                "--dense",
                "densify",
                "--out",
            ],
            out,
        )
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
        with_out(
            &[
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
            ],
            out,
        )
    });
}

/// Whether two versions of file `p` hold the same: the same bytes, or for a safetensors file
/// the same tensors (names, dtypes, shapes, bytes) — burn writes its header's metadata keys in
/// an order that varies from process to process.
fn same_content(p: &Path, a: &[u8], b: &[u8]) -> bool {
    if a == b {
        return true;
    }
    if !p.to_string_lossy().ends_with(".safetensors") {
        return false;
    }
    let tensors = |bytes: &[u8]| {
        let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
        let mut v: Vec<(String, String, Vec<usize>, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .map(|(n, t)| {
                (
                    n,
                    format!("{:?}", t.dtype()),
                    t.shape().to_vec(),
                    t.data().to_vec(),
                )
            })
            .collect();
        v.sort();
        v
    };
    tensors(a) == tensors(b)
}

/// Files whose content is not deterministic, compared by name only: timings, and training's
/// resume state (burnpack files, whose byte layout varies from process to process; the weights
/// they hold are the `checkpoint.safetensors` beside them, compared byte for byte).
fn timed(p: &Path) -> bool {
    let name = p.to_string_lossy();
    if name.contains("/resume/") {
        return true;
    }
    [
        "throughput.json",
        "stage.json",
        "report.md",
        "report.html",
        "results.json",
        "metrics.jsonl",
        "state.json",
        "timings",
    ]
    .iter()
    .any(|t| name.contains(t))
        || name.ends_with(".png")
}

/// The outputs of `make(out)` run whole equal those of runs killed at `fractions` of the whole
/// run's time and run again (byte for byte, but for the [`timed`] files); every file a kill
/// leaves under a final name holds what the whole run wrote there (no half-written file), the
/// rest are temporary files. Every run writes into the same folder (files may name it), the
/// whole run's output moved aside before the next.
fn killed_in_time_and_rerun_is_identical(
    label: &str,
    fractions: &[f64],
    make: impl Fn(&Path) -> Vec<String>,
) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let args = make(&out);
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let t0 = std::time::Instant::now();
    reloc(&a);
    let took = t0.elapsed();
    let expected = files(&out);
    std::fs::rename(&out, dir.path().join("whole")).unwrap();
    let final_names = |m: &BTreeMap<PathBuf, Vec<u8>>| -> Vec<PathBuf> {
        m.keys()
            .filter(|p| !p.to_string_lossy().contains("tmp-"))
            .cloned()
            .collect()
    };
    let mut interrupted = 0;
    for fraction in fractions {
        if kill_after(&a, took.mul_f64(*fraction)) {
            interrupted += 1;
            let left = if out.exists() {
                files(&out)
            } else {
                BTreeMap::new()
            };
            println!(
                "{label}: killed at {fraction} of {took:?}: {} of {} files there",
                left.len(),
                expected.len()
            );
            for (p, bytes) in &left {
                if p.to_string_lossy().contains("tmp-") || timed(p) {
                    continue;
                }
                // (The `resume/` files are [`timed`]: burn writes them in place, and training
                // trusts an epoch's files only once `state.json`'s rename commits it; a resume
                // removes the others — the rerun below checks the outcome.)
                if p.to_string_lossy().ends_with("checkpoint.safetensors") {
                    // Rewritten after every epoch (a resume starts from it): a whole file of
                    // an earlier epoch, not the last one.
                    assert!(
                        safetensors::SafeTensors::deserialize(bytes).is_ok(),
                        "{label}: a kill at {fraction} of the run left {} half-written",
                        p.display()
                    );
                } else if p.to_string_lossy().ends_with("commands.txt")
                    && String::from_utf8_lossy(bytes).ends_with(
                        "# (the localisation and evaluation commands follow once the results stage has run)\n",
                    )
                {
                    // Written whole at the start of a run and again, with the localisation
                    // lines, once the results stage has run: the first, complete, is fine.
                } else if let Some(want) = expected.get(p) {
                    assert!(
                        want == bytes,
                        "{label}: a kill at {fraction} of the run left {} half-written",
                        p.display()
                    );
                }
            }
        }
        reloc(&a);
        let got = files(&out);
        assert_eq!(
            final_names(&got),
            final_names(&expected),
            "{label}: files after a kill at {fraction} of the run and a rerun"
        );
        for (p, bytes) in &expected {
            if timed(p) {
                continue;
            }
            assert!(
                same_content(p, &got[p], bytes),
                "{label}: {} differs after a kill at {fraction} and a rerun",
                p.display()
            );
        }
        std::fs::remove_dir_all(&out).unwrap();
    }
    assert!(
        interrupted > 0,
        "{label}: every run finished before its kill: the test proved nothing"
    );
}

/// A street with 200 training and 40 test frames at 160x90 (enough work to be killed in).
fn larger_world(dir: &Path) -> String {
    let ws = dir.join("world").to_str().unwrap().to_string();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "160x90", "--frames", "200,40",
        "--out", &ws,
    ]);
    ws
}

#[test]
fn index_build_killed_and_rerun_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let ws = larger_world(dir.path());
    killed_in_time_and_rerun_is_identical("index build", &[0.2, 0.5, 0.8], |out| {
        vec![
            "index".into(),
            "build".into(),
            ws.clone(),
            "--descriptor".into(),
            "thumbnail".into(),
            "--out".into(),
            out.join("index.json").to_str().unwrap().to_string(),
        ]
    });
}

#[test]
fn localize_killed_and_rerun_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let ws = small_world(dir.path());
    killed_in_time_and_rerun_is_identical("localize", &[0.2, 0.5, 0.8], |out| {
        with_out(
            &[
                "localize",
                "--dataset",
                &ws,
                "--retrieval",
                "histogram",
                "--refine",
                "pnp",
                // SIFT: the same on every machine (no weights), and light enough for four runs.
                "--refine-features",
                "sift",
                "--out",
            ],
            out,
        )
    });
}

/// The demo (quick, weight-free: the same on every machine) killed in the middle and resumed
/// gives the predictions of an uninterrupted run, byte for byte: no stage marked done is
/// incomplete, and a stage cut off is redone.
#[test]
fn demo_killed_and_resumed_is_identical() {
    killed_in_time_and_rerun_is_identical("demo", &[0.55], |out| {
        with_out(&["demo", "--quick", "--weight-free", "--out"], out)
    });
}
