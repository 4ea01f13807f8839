//! `reloc depth --split`: the frames of the split asked for, no others (a test split used to
//! process the training frames silently).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

mod common;
use common::{reloc, reloc_any};

fn maps(dir: &std::path::Path) -> usize {
    walk(&dir.join("maps"))
}

fn walk(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| {
                    let p = e.path();
                    if p.is_dir() {
                        walk(&p)
                    } else {
                        usize::from(p.extension().is_some_and(|x| x == "png"))
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}

#[test]
fn depth_processes_the_split_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let w = world.to_str().unwrap();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "12,4", "--out",
        w,
    ]);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(world.join("dataset.json")).unwrap()).unwrap();
    let count = |s: &str| {
        manifest["frames"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["split"] == s)
            .count()
    };
    let (train, test) = (count("train"), count("test"));
    assert!(train > 0 && test > 0 && train != test);
    for (split, want) in [("train", train), ("test", test), ("all", train + test)] {
        let out = dir.path().join(format!("depth-{split}"));
        common::simulated_depth(w, out.to_str().unwrap(), &["--split", split]);
        assert_eq!(maps(&out), want, "--split {split}");
    }
    let bad = reloc_any(&[
        "depth",
        "--dataset",
        w,
        "--split",
        "val",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("train") && err.contains("test"), "{err}");
}
