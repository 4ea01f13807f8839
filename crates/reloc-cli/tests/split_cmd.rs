//! `reloc split`: a reloc-layout view of a dataset with a split by frame index; on the real
//! 7-Scenes redkitchen with the Kinect calibration it keeps the depth registration.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::process::Command;

mod common;
use common::reloc;

#[test]
fn split_view_of_a_world_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let view = dir.path().join("view");
    let (w, v) = (world.to_str().unwrap(), view.to_str().unwrap());
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "4,3", "--out", w,
    ]);
    // 16 training + 6 test frames; take frames 0-9 as train, 12 and 14-15 as test.
    reloc(&[
        "split", w, "--train", "0-9", "--test", "12,14-15", "--out", v,
    ]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(view.join("dataset.json")).unwrap()).unwrap();
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 13);
    let test: Vec<&serde_json::Value> = frames.iter().filter(|f| f["split"] == "test").collect();
    assert_eq!(test.len(), 3);
    // Paths point at the source files.
    let img = frames[0]["image"].as_str().unwrap();
    assert!(std::path::Path::new(img).is_absolute() && std::path::Path::new(img).is_file());
    assert_eq!(
        std::fs::read_to_string(view.join("test.txt"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    // The view is a dataset: retrieval-only localisation runs on it.
    let loc = dir.path().join("loc");
    reloc(&[
        "localize",
        "--dataset",
        v,
        "--retrieval",
        "histogram",
        "--short-side",
        "36",
        "--out",
        loc.to_str().unwrap(),
    ]);
    assert!(loc.join("predictions_cambridge.txt").is_file());
    // Overlapping or empty splits are clear errors.
    for (train, test) in [("0-5", "5-6"), ("0-5", "100-200")] {
        let out = Command::new(env!("CARGO_BIN_EXE_reloc"))
            .args(["split", w, "--train", train, "--test", test, "--out", v])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{train} / {test}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("both") || err.contains("non-empty"), "{err}");
    }
}

#[test]
fn split_of_redkitchen_keeps_the_kinect_registration() {
    let scene = reloc_data::real_data_dir().join("7scenes/redkitchen");
    if !scene.is_dir() {
        eprintln!("skipped: {} not found (set RELOC_DATA)", scene.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("view");
    reloc(&[
        "--seven-scenes",
        "kinect",
        "split",
        scene.to_str().unwrap(),
        "--train",
        "0-599",
        "--test",
        "700-999",
        "--out",
        v.to_str().unwrap(),
    ]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(v.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(m["frames"].as_array().unwrap().len(), 900);
    assert_eq!(m["cameras"][0]["fx"], 525.0);
    let f = &m["frames"][0];
    assert_eq!(f["depth_invalid"], serde_json::json!([0, 65535]));
    assert_eq!(f["depth_registration"]["depth_camera"]["fx"], 585.0);
    assert_eq!(m["depth_scale_m"], 0.001);
}
