//! `reloc run` end to end with the quick sizes: on a built-in world written in the 7-Scenes
//! layout (read by the 7-Scenes reader: RGB-D depth) and in the Cambridge layout (read by the
//! Cambridge reader: sparse depth from its `reconstruction.nvm`), and on the real redkitchen
//! frames; resumable; with `commands.txt`; a training estimate that stops a long run.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::path::{Path, PathBuf};

use common::{reloc, reloc_any};

/// The ImageNet MobileNetV2 of RELOC_WEIGHTS (default ../shared/weights), when it is there.
fn weights() -> Option<PathBuf> {
    let file = reloc_testdata::weights("mobilenet_v2-b0353104.pth", "run_cmd imagenet weights")?;
    file.parent().map(Path::to_path_buf)
}

/// A world written in `format` with only that format's files (reloc's own manifest removed, so
/// the format's reader reads it).
fn world(dir: &Path, preset: &str, format: &str) -> PathBuf {
    let w = dir.join(format!("world-{format}"));
    reloc(&[
        "world",
        "generate",
        "--preset",
        preset,
        "--size",
        "64x48",
        "--frames",
        "24,8",
        "--format",
        format,
        "--out",
        w.to_str().unwrap(),
    ]);
    for f in ["dataset.json", "train.txt", "test.txt"] {
        let _ = std::fs::remove_file(w.join(f));
    }
    w
}

/// `reloc run --quick` on `dataset` into `out`; checks the report, the commands and a rerun.
fn run_quick(dataset: &Path, out: &Path, extra: &[&str]) -> String {
    let preset = if weights().is_some() {
        "cpu"
    } else {
        "cpu-scratch"
    };
    if let Some(w) = weights() {
        std::env::set_var("RELOC_WEIGHTS", w);
    }
    let mut args = vec![
        "run",
        "--dataset",
        dataset.to_str().unwrap(),
        "--quick",
        "--offline",
        "--preset",
        preset,
        "--short-side",
        "48",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let first = reloc(&args);
    let err = String::from_utf8_lossy(&first.stderr).into_owned();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for row in [
        "real only",
        "In-Distribution",
        "Out-of-Distribution",
        "oracle NN, diagnostic",
        "## Query gallery",
        "| best |",
        "| worst |",
    ] {
        assert!(report.contains(row), "report lacks `{row}`:\n{report}");
    }
    for figure in [
        "results/gallery.png",
        "results/predictions_birdseye.png",
        "results/error_curve_translation.png",
        "report.html",
    ] {
        assert!(out.join(figure).is_file(), "no {figure}");
    }
    let commands = std::fs::read_to_string(out.join("commands.txt")).unwrap();
    for c in [
        "reloc ",
        "depth --dataset",
        "train --dataset",
        "localize --dataset",
        "eval --pred",
    ] {
        assert!(
            commands.contains(c),
            "commands.txt lacks `{c}`:\n{commands}"
        );
    }
    assert_eq!(
        commands.matches(" train --dataset ").count(),
        3,
        "{commands}"
    );
    let predictions = std::fs::read_dir(out.join("results"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("predictions_"))
        .count();
    assert!(predictions >= 9, "{predictions} prediction files");
    // Resumable: a rerun does no stage again.
    let again = reloc(&args);
    let again = String::from_utf8_lossy(&again.stderr);
    assert!(
        again.contains("results: done earlier, skipped") && !again.contains("[reloc] depth ..."),
        "{again}"
    );
    err + &report
}

#[test]
fn run_on_a_world_in_the_7scenes_layout() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "room", "7scenes");
    let out = run_quick(&w, &dir.path().join("run"), &[]);
    // RGB-D frames: the dataset's own depth, checked against itself and fused; indoor values.
    assert!(out.contains("depth dataset + densify"), "{out}");
    assert!(
        out.contains("| exact depth |") && out.contains("| fused depth |"),
        "{out}"
    );
    assert!(out.contains("the dataset's own depth"), "{out}");
}

/// A built-in world written as kapture (`mapping/` + `query/`, float32 depth registered to the
/// camera) runs end to end, its depth the dataset's own.
#[test]
fn run_on_a_world_in_the_kapture_layout() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "room", "kapture");
    let out = run_quick(&w, &dir.path().join("run"), &[]);
    assert!(out.contains("depth dataset + densify"), "{out}");
    assert!(
        out.contains("| exact depth |") && out.contains("| fused depth |"),
        "{out}"
    );
}

#[test]
fn run_on_a_world_in_the_cambridge_layout() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "street", "cambridge");
    if !w.join("reconstruction.nvm").is_file() {
        println!("SKIP run_on_a_world_in_the_cambridge_layout: the world writer has no NVM model");
        return;
    }
    // One training image cut short: with --skip-bad the run goes on without it and says so.
    let bad = w.join("seq1/frame00003.png");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let out = run_quick(&w, &dir.path().join("run"), &["--skip-bad"]);
    assert!(
        out.contains("1 frame(s) left out (`--skip-bad`)") && out.contains("seq1/frame00003.png"),
        "{out}"
    );
    let listed = std::fs::read_to_string(dir.path().join("run/skipped.json")).unwrap();
    assert!(listed.contains("seq1/frame00003.png"), "{listed}");
    let commands = std::fs::read_to_string(dir.path().join("run/commands.txt")).unwrap();
    assert!(commands.contains("reloc --skip-bad depth"), "{commands}");
    // No depth in the Cambridge lists: the sparse depth comes from the SfM model beside them.
    assert!(out.contains("reconstruction.nvm"), "{out}");
    assert!(
        !out.contains("| exact depth |") && out.contains("| fused depth |"),
        "{out}"
    );
}

#[test]
fn run_on_real_redkitchen_frames() {
    let Some(data) = reloc_testdata::data("7scenes/redkitchen", "run_on_real_redkitchen_frames")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let split = dir.path().join("split");
    reloc(&[
        "--seven-scenes",
        "kinect",
        "split",
        data.to_str().unwrap(),
        "--train",
        "0-79",
        "--test",
        "700-719",
        "--out",
        split.to_str().unwrap(),
    ]);
    let out = run_quick(&split, &dir.path().join("run"), &["--scene", "indoor"]);
    assert!(out.contains("depth dataset + densify"), "{out}");
}

/// Before training, a short timed probe estimates the time; above the limit the run stops and
/// says how long it would take, unless `--yes`.
#[test]
fn a_long_run_asks_for_yes() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "street", "7scenes");
    let out = dir.path().join("run");
    let o = reloc_any(&[
        "run",
        "--dataset",
        w.to_str().unwrap(),
        "--preset",
        "cpu-scratch",
        "--short-side",
        "36",
        "--confirm-above-hours",
        "0.00001",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("training would take about") && err.contains("--yes"),
        "{err}"
    );
    // The stages before training are done and kept; no model was trained.
    assert!(out.join("synth-check/stage.json").is_file());
    assert!(!out.join("train-real/stage.json").exists());
    assert!(!out.join("probe").exists(), "the probe's folder is removed");
}

/// Without `--preset`, `reloc run` trains the demo's `cpu-xfeat` models when XFeat's weights are
/// found (and says so): XFeat's weights in the training lines of `commands.txt`, the map's fused
/// depth in its localise lines, every row of the table.
#[test]
fn run_trains_cpu_xfeat_by_default_when_xfeat_is_found() {
    let Some(xfeat) = reloc_testdata::weights("xfeat.pt", "run_cmd cpu-xfeat default") else {
        return;
    };
    let Some(w) = weights() else {
        return;
    };
    std::env::set_var("RELOC_WEIGHTS", &w);
    let dir = tempfile::tempdir().unwrap();
    let data = world(dir.path(), "street", "7scenes");
    let out = dir.path().join("run");
    let o = reloc(&[
        "run",
        "--dataset",
        data.to_str().unwrap(),
        "--quick",
        "--offline",
        "--short-side",
        "48",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("preset cpu-xfeat") && err.contains("xfeat.pt found"),
        "{err}"
    );
    let plan = std::fs::read_to_string(out.join("plan.json")).unwrap();
    assert!(plan.contains("\"train_preset\": \"cpu-xfeat\""), "{plan}");
    let commands = std::fs::read_to_string(out.join("commands.txt")).unwrap();
    let xfeat = xfeat.display().to_string();
    for line in commands.lines().filter(|l| l.contains(" train --dataset ")) {
        assert!(
            line.contains("--preset cpu-xfeat") && line.contains(&xfeat),
            "{line}"
        );
    }
    for line in commands
        .lines()
        .filter(|l| l.contains(" localize --dataset ") && l.contains("--model "))
    {
        assert!(line.contains("--depth "), "{line}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("| Out-of-Distribution (GeM NN) |"),
        "{report}"
    );
}
