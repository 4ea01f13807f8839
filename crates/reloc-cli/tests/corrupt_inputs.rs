//! Corrupt files in a dataset (issue 12): a truncated PNG or JPEG, a depth map of another
//! shape, a degenerate pose, a pose with NaN in a Cambridge list and in a 7-Scenes pose file,
//! and an image that the split lists but that is missing. Every command that reads the file
//! stops with one error naming it (non-zero exit, no panic, no final artefact); with
//! `--skip-bad` it goes on without that frame and lists it in its `skipped.json`.
//!
//! Each test makes its own corrupt copy of a small built-in world.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::path::{Path, PathBuf};

use common::{reloc, reloc_any};

/// The frame every case corrupts: the third training frame of the built-in street.
const BAD_FRAME: &str = "seq1/frame00003";

/// A 96x54 street with 40 training and 6 test frames in `format`, only that format's files kept
/// (as `run_cmd.rs` does, so that the format's reader reads it).
fn world(dir: &Path, format: &str) -> PathBuf {
    let w = dir.join(format!("world-{format}"));
    reloc(&[
        "world",
        "generate",
        "--preset",
        "street",
        "--size",
        "96x54",
        "--frames",
        "40,6",
        "--format",
        format,
        "--out",
        w.to_str().unwrap(),
    ]);
    if format != "reloc" {
        for f in ["dataset.json", "train.txt", "test.txt"] {
            let _ = std::fs::remove_file(w.join(f));
        }
    }
    w
}

fn truncate(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    std::fs::write(path, &bytes[..bytes.len() / 3]).unwrap();
}

/// Edits `dataset.json` of a reloc-layout world.
fn edit_manifest(w: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let p = w.join("dataset.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    edit(&mut m);
    std::fs::write(&p, serde_json::to_string_pretty(&m).unwrap()).unwrap();
}

fn bad_frame_index(w: &Path) -> usize {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(w.join("dataset.json")).unwrap()).unwrap();
    m["frames"]
        .as_array()
        .unwrap()
        .iter()
        .position(|f| f["name"] == BAD_FRAME)
        .unwrap()
}

/// A command line with `{d}` for the dataset, `{o}` for the output and `{depth}` for the good
/// depth set `good-depth` beside the dataset.
struct Cmd {
    args: &'static str,
    /// The file the command writes last (absent after a failure).
    artefact: &'static str,
    /// The output is a file (`skipped.json` goes beside it as `<stem>.skipped.json`).
    out_is_file: bool,
}

impl Cmd {
    /// The command line for `dataset` and `out`.
    fn line(&self, dataset: &Path, out: &Path) -> String {
        self.args
            .replace("{d}", dataset.to_str().unwrap())
            .replace("{o}", out.to_str().unwrap())
            .replace(
                "{depth}",
                dataset.with_file_name("good-depth").to_str().unwrap(),
            )
    }
}

const ANALYZE: Cmd = Cmd {
    args: "analyze {d} --out {o}",
    artefact: "analysis.json",
    out_is_file: false,
};
const DEPTH: Cmd = Cmd {
    args: "depth --dataset {d} --sparse simulate --dense simulate --out {o}",
    artefact: "depth.json",
    out_is_file: false,
};
const DEPTH_FROM_DATASET: Cmd = Cmd {
    args: "depth --dataset {d} --sparse dataset --dense densify --out {o}",
    artefact: "depth.json",
    out_is_file: false,
};
const INDEX: Cmd = Cmd {
    args: "index build --dataset {d} --retrieval histogram --out {o}",
    artefact: "",
    out_is_file: true,
};
const LOCALIZE: Cmd = Cmd {
    args: "localize --dataset {d} --retrieval histogram --out {o}",
    artefact: "predictions.json",
    out_is_file: false,
};
const LOCALIZE_PNP: Cmd = Cmd {
    args: "localize --dataset {d} --retrieval histogram --refine pnp --out {o}",
    artefact: "predictions.json",
    out_is_file: false,
};
const SYNTH: Cmd = Cmd {
    args: "synth --dataset {d} --depth {depth} --synth out --per-image 1 --out {o}",
    artefact: "dataset.json",
    out_is_file: false,
};
const TRAIN: Cmd = Cmd {
    args: "train --dataset {d} --depth {depth} --no-pretrained --backbone resnet18 --epochs 1 --steps 1 --out {o}",
    artefact: "checkpoint.safetensors",
    out_is_file: false,
};
const SPLIT: Cmd = Cmd {
    args: "split {d} --train 0-30 --test 31-45 --out {o}",
    artefact: "dataset.json",
    out_is_file: false,
};

/// Runs `cmd` on `dataset` without and with `--skip-bad` and checks both outcomes; `bad_file`
/// is a part of the bad file's path that the error and `skipped.json` must name. Returns the
/// output of the run with `--skip-bad`.
fn check(dir: &Path, label: &str, dataset: &Path, cmd: &Cmd, bad_file: &str) -> PathBuf {
    for skip in [false, true] {
        let out = dir.join(format!(
            "{label}-{}{}{}",
            cmd.args.split(' ').next().unwrap(),
            if skip { "-skip" } else { "" },
            if cmd.out_is_file { ".json" } else { "" }
        ));
        let line = cmd.line(dataset, &out);
        let mut args: Vec<&str> = line.split(' ').collect();
        if skip {
            args.insert(0, "--skip-bad");
        }
        let o = reloc_any(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{label}: reloc {line}: {err}");
        let artefact = if cmd.out_is_file {
            out.clone()
        } else {
            out.join(cmd.artefact)
        };
        let listed = if cmd.out_is_file {
            out.with_extension("skipped.json")
        } else {
            out.join("skipped.json")
        };
        if !skip {
            assert!(
                !o.status.success(),
                "{label}: reloc {line} succeeded on a bad file:\n{err}"
            );
            assert!(
                err.contains(bad_file),
                "{label}: reloc {line}: the error does not name {bad_file}:\n{err}"
            );
            assert!(
                !artefact.exists(),
                "{label}: reloc {line} failed but left {}",
                artefact.display()
            );
            continue;
        }
        assert!(
            o.status.success(),
            "{label}: reloc --skip-bad {line} failed:\n{err}"
        );
        assert!(artefact.exists(), "{label}: no {}", artefact.display());
        let skipped: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(&listed).unwrap()).unwrap();
        assert_eq!(skipped.len(), 1, "{label}: {line}: {skipped:?}");
        let entry = skipped[0].to_string();
        assert!(
            entry.contains(bad_file),
            "{label}: {line}: skipped.json does not name {bad_file}: {entry}"
        );
        assert!(err.contains("skipped"), "{label}: {line}: {err}");
        return out;
    }
    unreachable!()
}

/// The frames a depth set made maps for.
fn depth_frames(out: &Path) -> Vec<String> {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("depth.json")).unwrap()).unwrap();
    m["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn a_truncated_png_stops_every_reader_or_is_skipped_and_listed() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "reloc");
    let depth = dir.path().join("good-depth");
    reloc(&[
        "depth",
        "--dataset",
        w.to_str().unwrap(),
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--out",
        depth.to_str().unwrap(),
    ]);
    truncate(&w.join(format!("images/{BAD_FRAME}.png")));
    let bad = "frame00003.png";
    let out = check(dir.path(), "png", &w, &DEPTH, bad);
    assert!(!depth_frames(&out).contains(&BAD_FRAME.to_string()));
    check(dir.path(), "png", &w, &SYNTH, bad);
    let index = check(dir.path(), "png", &w, &INDEX, bad);
    let names = std::fs::read_to_string(&index).unwrap();
    assert!(
        !names.contains(BAD_FRAME),
        "the index lists the skipped frame"
    );
    check(dir.path(), "png", &w, &LOCALIZE, bad);
    check(dir.path(), "png", &w, &TRAIN, bad);
}

#[test]
fn a_truncated_jpeg_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "reloc");
    let png = w.join(format!("images/{BAD_FRAME}.png"));
    let jpg = png.with_extension("jpg");
    image::open(&png).unwrap().to_rgb8().save(&jpg).unwrap();
    truncate(&jpg);
    let i = bad_frame_index(&w);
    edit_manifest(&w, |m| {
        m["frames"][i]["image"] = format!("images/{BAD_FRAME}.jpg").into();
    });
    check(dir.path(), "jpeg", &w, &DEPTH, "frame00003.jpg");
    check(dir.path(), "jpeg", &w, &LOCALIZE, "frame00003.jpg");
}

#[test]
fn a_depth_map_of_another_shape_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "reloc");
    let small =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(10, 10, image::Luma([2000]));
    small
        .save(w.join(format!("depth/{BAD_FRAME}.png")))
        .unwrap();
    let bad = "depth/seq1/frame00003.png";
    let out = check(dir.path(), "depth-shape", &w, &DEPTH, bad);
    assert!(!depth_frames(&out).contains(&BAD_FRAME.to_string()));
    // The refinement reads the depth of the retrieved map frames only (no error unless the bad
    // one is retrieved); with --skip-bad every map frame's depth is checked and the bad one
    // listed.
    let out = dir.path().join("depth-shape-pnp-skip");
    let line = LOCALIZE_PNP.line(&w, &out);
    let mut args: Vec<&str> = line.split(' ').collect();
    args.insert(0, "--skip-bad");
    reloc(&args);
    let listed = std::fs::read_to_string(out.join("skipped.json")).unwrap();
    assert!(listed.contains(bad) && listed.contains("10x10"), "{listed}");
    // A command that does not read depth is not stopped by it.
    reloc(&[
        "localize",
        "--dataset",
        w.to_str().unwrap(),
        "--retrieval",
        "histogram",
        "--out",
        dir.path().join("loc-no-depth").to_str().unwrap(),
    ]);
}

#[test]
fn a_degenerate_pose_in_dataset_json_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "reloc");
    let i = bad_frame_index(&w);
    edit_manifest(&w, |m| {
        for k in [0, 1, 2] {
            m["frames"][i]["world_from_cam"][k] = 0.0.into();
        }
    });
    let bad = "(seq1/frame00003).world_from_cam";
    for cmd in [&ANALYZE, &SPLIT, &DEPTH, &INDEX, &LOCALIZE] {
        check(dir.path(), "pose", &w, cmd, bad);
    }
}

#[test]
fn a_nan_in_a_cambridge_list_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "cambridge");
    let list = w.join("dataset_train.txt");
    let text = std::fs::read_to_string(&list).unwrap();
    let mut line_no = 0;
    let edited: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if l.starts_with(&format!("{BAD_FRAME}.png ")) {
                line_no = k + 1;
                let mut t: Vec<&str> = l.split(' ').collect();
                t[2] = "nan";
                t.join(" ")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(line_no > 0, "no row for {BAD_FRAME}");
    std::fs::write(&list, edited.join("\n") + "\n").unwrap();
    let bad = format!("dataset_train.txt:{line_no}");
    let bad = bad.as_str();
    for cmd in [&ANALYZE, &INDEX, &LOCALIZE] {
        check(dir.path(), "cambridge-nan", &w, cmd, bad);
    }
}

#[test]
fn a_nan_in_a_7scenes_pose_file_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "7scenes");
    let pose = w.join("seq-01/frame-000002.pose.txt");
    let text = std::fs::read_to_string(&pose).unwrap();
    std::fs::write(&pose, text.replacen(|c: char| c.is_ascii_digit(), "nan", 1)).unwrap();
    let bad = "seq-01/frame-000002.pose.txt";
    for cmd in [&ANALYZE, &DEPTH_FROM_DATASET, &LOCALIZE] {
        check(dir.path(), "7scenes-nan", &w, cmd, bad);
    }
}

#[test]
fn a_missing_image_listed_in_the_split_is_refused_or_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let w = world(dir.path(), "reloc");
    std::fs::remove_file(w.join(format!("images/{BAD_FRAME}.png"))).unwrap();
    let bad = "images/seq1/frame00003.png";
    for cmd in [&DEPTH, &INDEX, &LOCALIZE] {
        check(dir.path(), "missing", &w, cmd, bad);
    }
}
