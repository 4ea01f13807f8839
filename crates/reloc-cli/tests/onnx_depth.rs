//! `reloc depth --dense onnx:MODEL`: a tiny ONNX model made by reloc-depth itself runs as the
//! dense prior of every frame, and a file that is not ONNX is refused by name. (The test build
//! has the `onnx` feature: reloc-cli's dev-dependencies turn it on.)

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

mod common;
use common::reloc_any as reloc;

#[test]
fn depth_with_an_onnx_prior() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let w = world.to_str().unwrap();
    let out = reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "2,1", "--out", w,
    ]);
    assert!(out.status.success());
    let depth = dir.path().join("depth");
    let model = dir.path().join("mean.onnx");
    std::fs::write(&model, reloc_depth::onnx::channel_mean_model(36, 64)).unwrap();
    // `reloc depth` on the world with the dense prior `spec`, into `out`.
    let depth_with = |spec: &str, out: &std::path::Path| {
        reloc(&[
            "depth",
            "--dataset",
            w,
            "--sparse",
            "simulate",
            "--dense",
            spec,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let out = depth_with(&format!("onnx:{}:64x36", model.display()), &depth);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(depth.join("depth.json")).unwrap()).unwrap();
    assert_eq!(
        set["frames"].as_array().unwrap().len(),
        8,
        "4 sequences x 2 frames"
    );
    assert!(set["dense"].as_str().unwrap().starts_with("onnx:"));
    // A file that is not ONNX: the error names it.
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"\xff\xfe not protobuf").unwrap();
    let out = depth_with(&format!("onnx:{}", junk.display()), &dir.path().join("d2"));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("junk.onnx"));
}
