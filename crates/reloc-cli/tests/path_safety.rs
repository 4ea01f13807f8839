//! Names read from data files never write outside the output folder, and files a dataset
//! names outside its folder are not read unless allowed (docs/reliability.md has a row per
//! case). Every case: the command fails with a message naming the dataset file and the frame,
//! and a listing of everything around the output folder is the same before and after; with
//! `--skip-bad` the command goes on and lists what it skipped.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use common::{reloc, reloc_any};

/// Every path under `root` (recursively), except those under `except`.
fn listing(root: &Path, except: &Path) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.starts_with(except) {
                continue;
            }
            if p.is_dir() {
                stack.push(p.clone());
            }
            out.insert(p);
        }
    }
    out
}

/// A small built-in world whose `dataset.json` is edited by `edit`.
fn hostile_world(root: &Path, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let w = root.join("world");
    reloc(&[
        "world",
        "generate",
        "--preset",
        "street",
        "--size",
        "64x36",
        "--frames",
        "6,3",
        "--out",
        w.to_str().unwrap(),
    ]);
    let path = w.join("dataset.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut m);
    std::fs::write(&path, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    w
}

/// One hostile case: its label, the frames renamed (index, new name), the reason expected.
type Case = (&'static str, &'static [(usize, &'static str)], &'static str);

fn rename(m: &mut serde_json::Value, i: usize, name: &str) {
    m["frames"][i]["name"] = serde_json::Value::String(name.into());
}

#[test]
fn depth_refuses_unsafe_and_colliding_frame_names() {
    let cases: &[Case] = &[
        ("parent", &[(0, "../../../x/frame-000000")], "`..`"),
        ("absolute", &[(1, "/tmp/reloc-abs/frame")], "absolute"),
        ("nul", &[(2, "seq1/fr\u{0}ame")], "NUL"),
        ("control", &[(2, "seq1/fr\u{1b}ame")], "control"),
        ("backslash", &[(2, "..\\..\\frame")], "backslash"),
        (
            "collision",
            &[(0, "seqA/f.png"), (1, "seqA/F.jpg")],
            "write the same file",
        ),
    ];
    for (label, renames, why) in cases {
        let dir = tempfile::tempdir().unwrap();
        let w = hostile_world(dir.path(), |m| {
            for (i, n) in renames.iter() {
                rename(m, *i, n);
            }
        });
        // The output three folders down, so that `../../../x` would land inside the temp folder.
        let out = dir.path().join("a/b/c/depth");
        std::fs::create_dir_all(out.parent().unwrap()).unwrap();
        let before = listing(dir.path(), &out);
        let o = reloc_any(&[
            "depth",
            "--dataset",
            w.to_str().unwrap(),
            "--sparse",
            "simulate",
            "--dense",
            "simulate",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{label}: {err}");
        assert!(err.contains(why), "{label}: {err}");
        assert!(
            err.contains("world"),
            "{label}: the message names the dataset: {err}"
        );
        let first = renames[renames.len() - 1].1;
        assert!(
            err.contains(&format!("{first:?}")) || err.contains(&format!("{:?}", renames[0].1)),
            "{label}: the message names the frame: {err}"
        );
        assert_eq!(
            listing(dir.path(), &out),
            before,
            "{label}: wrote outside --out"
        );
        assert!(
            !out.join("maps").exists(),
            "{label}: no map before the names are checked"
        );

        // --skip-bad: the others are made, the bad ones listed, still nothing outside.
        let o = reloc(&[
            "depth",
            "--dataset",
            w.to_str().unwrap(),
            "--sparse",
            "simulate",
            "--dense",
            "simulate",
            "--skip-bad",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("skipped: ") && err.contains(why),
            "{label}: {err}"
        );
        assert_eq!(
            listing(dir.path(), &out),
            before,
            "{label}: wrote outside --out"
        );
    }
}

#[test]
fn synth_says_which_frames_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let w = hostile_world(dir.path(), |m| {
        rename(m, 0, "../../x/frame");
        // Distinct maps (`maps/s/a.png`, `maps/s_a.png`) but one synthetic view name.
        rename(m, 1, "s/a.png");
        rename(m, 2, "s_a.png");
    });
    let ws = w.to_str().unwrap();
    let depth = dir.path().join("depth");
    reloc(&[
        "depth",
        "--dataset",
        ws,
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--skip-bad",
        "--out",
        depth.to_str().unwrap(),
    ]);
    let out = dir.path().join("synth");
    let before = listing(dir.path(), &out);
    let o = reloc_any(&[
        "synth",
        "--dataset",
        ws,
        "--depth",
        depth.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    // Not silent: the frame without a map is counted, the collision names both frames.
    assert!(
        err.contains("1 training frames") && err.contains("no map"),
        "{err}"
    );
    assert!(
        err.contains("\"s/a.png\"") && err.contains("\"s_a.png\""),
        "{err}"
    );
    let o = reloc(&[
        "synth",
        "--dataset",
        ws,
        "--depth",
        depth.to_str().unwrap(),
        "--skip-bad",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("skipped: ") && err.contains("s_a.png"),
        "{err}"
    );
    let listed: BTreeSet<PathBuf> = listing(dir.path(), &out);
    assert_eq!(listed, before, "synth wrote outside --out");
}

#[test]
fn files_outside_the_dataset_are_read_only_when_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let w = hostile_world(dir.path(), |m| {
        m["frames"][0]["image"] = serde_json::Value::String("../../etc/passwd".into());
    });
    let ws = w.to_str().unwrap();
    let o = reloc_any(&[
        "analyze",
        ws,
        "--out",
        dir.path().join("a").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("dataset.json")
            && err.contains("frames[0]")
            && err.contains("outside the dataset folder"),
        "{err}"
    );
    reloc(&[
        "--allow-outside-files",
        "analyze",
        ws,
        "--out",
        dir.path().join("a").to_str().unwrap(),
    ]);
    // A view made by `reloc split` references its source's files and says so: no flag needed.
    let view = dir.path().join("view");
    let clean = dir.path().join("clean");
    reloc(&[
        "world",
        "generate",
        "--preset",
        "street",
        "--size",
        "64x36",
        "--frames",
        "6,3",
        "--out",
        clean.to_str().unwrap(),
    ]);
    reloc(&[
        "split",
        clean.to_str().unwrap(),
        "--train",
        "0-9",
        "--test",
        "10-14",
        "--out",
        view.to_str().unwrap(),
    ]);
    reloc(&[
        "analyze",
        view.to_str().unwrap(),
        "--out",
        dir.path().join("b").to_str().unwrap(),
    ]);
}

/// The writers that do not turn names into paths (`split`, `index build`, `localize`, `eval`,
/// `train`) write only their fixed files under their output on a hostile dataset: frame names
/// with `..`, an absolute name, a control character.
#[test]
fn other_writers_write_only_inside_their_output() {
    let dir = tempfile::tempdir().unwrap();
    let w = hostile_world(dir.path(), |m| {
        rename(m, 0, "../../../x/frame");
        rename(m, 1, "/tmp/reloc-abs/frame");
        rename(m, 25, "../../../y/test-frame");
    });
    let ws = w.to_str().unwrap();
    let work = dir.path().join("a/b/c");
    std::fs::create_dir_all(&work).unwrap();
    let out = |s: &str| work.join(s).to_str().unwrap().to_string();
    let runs: Vec<Vec<String>> = vec![
        vec![
            "split".into(),
            ws.into(),
            "--train".into(),
            "0-19".into(),
            "--test".into(),
            "24-29".into(),
            "--out".into(),
            out("split"),
        ],
        vec![
            "index".into(),
            "build".into(),
            ws.into(),
            "--out".into(),
            out("index.json"),
        ],
        vec![
            "localize".into(),
            "--dataset".into(),
            ws.into(),
            "--retrieval".into(),
            "histogram".into(),
            "--out".into(),
            out("loc"),
        ],
        vec![
            "eval".into(),
            "--pred".into(),
            format!("h={}/predictions.json", out("loc")),
            "--gt".into(),
            ws.into(),
            "--out".into(),
            out("eval"),
        ],
        vec![
            "depth".into(),
            "--dataset".into(),
            ws.into(),
            "--sparse".into(),
            "simulate".into(),
            "--dense".into(),
            "simulate".into(),
            "--skip-bad".into(),
            "--out".into(),
            out("depth"),
        ],
        vec![
            "train".into(),
            "--dataset".into(),
            ws.into(),
            "--depth".into(),
            out("depth"),
            "--preset".into(),
            "cpu-scratch".into(),
            "--epochs".into(),
            "1".into(),
            "--steps".into(),
            "1".into(),
            "--out".into(),
            out("train"),
        ],
    ];
    let before = listing(dir.path(), &work);
    for args in runs {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        reloc(&a);
        assert_eq!(
            listing(dir.path(), &work),
            before,
            "{a:?} wrote outside its output"
        );
    }
}
