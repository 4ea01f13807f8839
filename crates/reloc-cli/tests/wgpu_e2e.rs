//! `reloc train --device wgpu` and `reloc localize --device wgpu` end to end on a tiny built-in
//! world (issue 13), on whatever adapter wgpu finds (Mesa's lavapipe on these machines;
//! `.ci/run` installs it): training runs and saves a model, and localising with it on wgpu
//! gives the CPU backend's predictions. The test build's `reloc` has the wgpu backend
//! (reloc-cli's dev-dependencies); the test needs an adapter, so it is ignored by default:
//! `cargo test --workspace -- --ignored wgpu`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::reloc;

fn poses(path: &std::path::Path) -> Vec<(String, Vec<f64>)> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["predictions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_string(),
                p["world_from_cam"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect(),
            )
        })
        .collect()
}

#[test]
#[ignore = "needs a GPU adapter (Vulkan, Metal, DX12; Mesa's lavapipe will do): cargo test --workspace -- --ignored wgpu"]
fn train_and_localize_on_wgpu_match_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let p = |s: &str| dir.path().join(s).to_str().unwrap().to_string();
    let (world, depth, model) = (p("world"), p("depth"), p("model"));
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "16,6", "--out",
        &world,
    ]);
    reloc(&[
        "depth",
        "--dataset",
        &world,
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--out",
        &depth,
    ]);
    reloc(&[
        "train",
        "--dataset",
        &world,
        "--depth",
        &depth,
        "--no-pretrained",
        "--backbone",
        "resnet18",
        "--epochs",
        "1",
        "--steps",
        "2",
        "--device",
        "wgpu",
        "--out",
        &model,
    ]);
    assert!(dir.path().join("model/checkpoint.safetensors").is_file());
    let mut runs = Vec::new();
    for device in ["cpu", "wgpu"] {
        let out = p(&format!("loc-{device}"));
        reloc(&[
            "localize",
            "--dataset",
            &world,
            "--model",
            &model,
            "--retrieval",
            "histogram",
            "--device",
            device,
            "--out",
            &out,
        ]);
        runs.push(poses(
            &dir.path().join(format!("loc-{device}/predictions.json")),
        ));
    }
    assert!(!runs[0].is_empty() && runs[0].len() == runs[1].len());
    let mut worst = 0.0f64;
    for ((n_cpu, m_cpu), (n_gpu, m_gpu)) in runs[0].iter().zip(&runs[1]) {
        assert_eq!(n_cpu, n_gpu);
        for (a, b) in m_cpu.iter().zip(m_gpu) {
            worst = worst.max((a - b).abs());
        }
    }
    println!("worst |wgpu - cpu| over the predicted poses' entries: {worst:.2e}");
    assert!(worst < 1e-3, "wgpu and cpu predictions differ by {worst}");
}
