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
