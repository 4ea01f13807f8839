//! `reloc world generate` → `reloc index build` → `reloc index query` on a tiny built-in world.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::process::Command;

mod common;
use common::reloc;

#[test]
fn index_build_and_query_on_a_tiny_world() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let index = dir.path().join("index.json");
    let w = world.to_str().unwrap();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "8,6", "--out", w,
    ]);
    reloc(&[
        "index",
        "build",
        w,
        "--short-side",
        "36",
        "--out",
        index.to_str().unwrap(),
    ]);
    let out = reloc(&[
        "index",
        "query",
        w,
        "--index",
        index.to_str().unwrap(),
        "--k",
        "3",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let lists = v.as_array().unwrap();
    assert_eq!(lists.len(), 12, "2 test walks x 6 frames");
    for l in lists {
        let n = l["neighbours"].as_array().unwrap();
        assert_eq!(n.len(), 3);
        // Best first.
        assert!(n[0]["score"].as_f64().unwrap() >= n[2]["score"].as_f64().unwrap());
    }
    // An index whose names do not match its rows (a hand-edited file) is an error naming the
    // field, not a panic on the first out-of-range name.
    let mut saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&index).unwrap()).unwrap();
    saved["names"].as_array_mut().unwrap().truncate(2);
    std::fs::write(&index, serde_json::to_vec(&saved).unwrap()).unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(["index", "query", w, "--index", index.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("index.descriptors") && err.contains("2 names"),
        "{err}"
    );
    // A corrupt index is a clear error, not a panic.
    std::fs::write(&index, "{not json").unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(["index", "query", w, "--index", index.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a reloc index"));
}

/// `reloc index query --pairs` writes hloc retrieval pairs; `reloc localize --pairs` takes each
/// query's NN from such a file (as from NetVLAD's): every answer is its first pair's map image.
#[test]
fn hloc_pairs_out_of_index_query_and_into_localize() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let index = dir.path().join("index.json");
    let pairs = dir.path().join("pairs.txt");
    let w = world.to_str().unwrap();
    reloc(&[
        "world", "generate", "--world", "street", "--size", "64x36", "--frames", "8,6", "--out", w,
    ]);
    reloc(&[
        "index",
        "build",
        "--dataset",
        w,
        "--retrieval",
        "thumbnail",
        "--short-side",
        "36",
        "--out",
        index.to_str().unwrap(),
    ]);
    reloc(&[
        "index",
        "query",
        "--dataset",
        w,
        "--index",
        index.to_str().unwrap(),
        "--k",
        "2",
        "--pairs",
        pairs.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&pairs).unwrap();
    let lines: Vec<(&str, &str)> = text.lines().map(|l| l.split_once(' ').unwrap()).collect();
    assert_eq!(lines.len(), 24, "12 queries x 2 neighbours:\n{text}");
    let out = dir.path().join("loc");
    reloc(&[
        "localize",
        "--dataset",
        w,
        "--pairs",
        pairs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let preds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("predictions.json")).unwrap()).unwrap();
    let preds = preds["predictions"]
        .as_array()
        .unwrap_or_else(|| preds.as_array().unwrap());
    assert_eq!(preds.len(), 12);
    for p in preds {
        let q = p["name"].as_str().unwrap();
        let first = lines.iter().find(|(lq, _)| *lq == q).unwrap().1;
        assert_eq!(p["nn"].as_str().unwrap(), first, "{q}");
    }
    // The answers as a kapture trajectories.txt too (the world is not a kapture: the query's
    // index as timestamp, device `camera`).
    let traj = std::fs::read_to_string(out.join("predictions_kapture_trajectories.txt")).unwrap();
    let rows: Vec<&str> = traj.lines().filter(|l| !l.starts_with('#')).collect();
    assert!(traj.starts_with("# kapture format: 1.1\n"), "{traj}");
    assert_eq!(rows.len(), 12, "{traj}");
    assert!(
        rows[0].starts_with("0, camera, ") && rows[0].split(',').count() == 9,
        "{traj}"
    );
    // A pair naming an image the map does not hold: an error naming the file and line.
    std::fs::write(&pairs, format!("{} no/such.png\n", lines[0].0)).unwrap();
    let bad = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args([
            "localize",
            "--dataset",
            w,
            "--pairs",
            pairs.to_str().unwrap(),
            "--out",
        ])
        .arg(dir.path().join("loc2"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("pairs.txt:1: field `db`") && err.contains("no/such.png"),
        "{err}"
    );
}
