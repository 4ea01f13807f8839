//! A stage that rewrites its output removes its old manifest first: a rerun that stops half
//! way (killed, or failing) never leaves an old `depth.json` beside new, half-written maps for a
//! later stage to read as good.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::{reloc, reloc_any, simulated_depth};

#[test]
fn a_failed_depth_rerun_leaves_no_stale_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    let ws = w.to_str().unwrap();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "6,3", "--out",
        ws,
    ]);
    let depth = dir.path().join("depth");
    let ds = depth.to_str().unwrap();
    simulated_depth(ws, ds, &[]);
    assert!(depth.join("depth.json").is_file());
    // Every image gone: the rerun fails (no map can be made).
    std::fs::remove_dir_all(w.join("images")).unwrap();
    let o = reloc_any(&[
        "depth",
        "--dataset",
        ws,
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--out",
        ds,
    ]);
    assert!(!o.status.success());
    assert!(
        !depth.join("depth.json").exists(),
        "the old manifest must not survive a failed rewrite"
    );
    // A later stage refuses the folder instead of reading old maps as good.
    let o = reloc_any(&[
        "synth",
        "--dataset",
        ws,
        "--depth",
        ds,
        "--out",
        dir.path().join("synth").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("depth.json"));
}
