//! A built-in world written as kapture, its `reconstruction/` as the sparse depth of `reloc
//! depth` and as the 3-D of `reloc localize --refine-points kapture:DIR`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

mod common;
use common::reloc;

#[test]
fn a_kapture_reconstruction_is_an_sfm_source() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    let ws = w.to_str().unwrap();
    reloc(&[
        "world", "generate", "--world", "room", "--size", "96x72", "--frames", "16,4", "--format",
        "kapture", "--out", ws,
    ]);
    // Read as the kapture (not the reloc layout written beside it).
    std::fs::remove_file(w.join("dataset.json")).unwrap();
    let rec = w.join("mapping/reconstruction");
    let points = std::fs::read_to_string(rec.join("points3d.txt")).unwrap();
    assert!(
        points.lines().filter(|l| !l.starts_with('#')).count() > 100,
        "{points}"
    );
    // The grid points' depth against the frames' own (the rendered depth).
    let depth = dir.path().join("depth");
    let source = format!("kapture:{ws}");
    reloc(&[
        "depth",
        "--dataset",
        ws,
        "--sparse",
        &source,
        "--dense",
        "none",
        "--split",
        "train",
        "--out",
        depth.to_str().unwrap(),
    ]);
    let set: serde_json::Value =
        serde_json::from_slice(&std::fs::read(depth.join("depth.json")).unwrap()).unwrap();
    let frames = set["frames"].as_array().unwrap();
    let records = |part: &str| {
        std::fs::read_to_string(w.join(part).join("sensors/records_camera.txt"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .count()
    };
    assert_eq!(frames.len(), records("mapping"));
    for f in frames {
        let e = &f["report"]["error_vs_dataset_depth"];
        assert!(e["median_rel"].as_f64().unwrap() < 0.01, "{f}");
        assert!(e["coverage"].as_f64().unwrap() > 0.0, "{f}");
    }
    // The refinement lifts map keypoints with the reconstruction's points.
    let loc = dir.path().join("loc");
    reloc(&[
        "localize",
        "--dataset",
        ws,
        "--retrieval",
        "histogram",
        "--refine",
        "pnp",
        "--refine-points",
        &source,
        "--refine-features",
        "orb",
        "--out",
        loc.to_str().unwrap(),
    ]);
    let preds: serde_json::Value =
        serde_json::from_slice(&std::fs::read(loc.join("predictions.json")).unwrap()).unwrap();
    let preds = preds["predictions"].as_array().unwrap();
    assert_eq!(preds.len(), records("query"));
    assert!(
        preds.iter().all(|p| p["refine"]["status"].is_string()),
        "{preds:?}"
    );
}
