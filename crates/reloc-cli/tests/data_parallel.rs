//! Data-parallel training (issue 13): `reloc train --devices cpu,cpu` (two replicas in one
//! process, half of every batch each) and two `reloc train --nodes 2` processes on this machine
//! over loopback (burn-collective's orchestrator, `reloc orchestrator`) end where one device
//! with the whole batch ends, within a stated tolerance: the gradients of the two halves are
//! summed (all-reduce) where one device sums the whole batch's, so only floating-point
//! association differs.
//!
//! BatchNorm's per-device statistics are the known difference (each replica normalises with
//! its own half): the runs here freeze BatchNorm from the first step (`lr_step_epochs = 0` with
//! `bn_eval_after_first_drop`), and dropout is off (each device draws its own masks).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};

use common::{reloc, simulated_depth};

/// The checkpoint's tensors as f32 values by name.
fn weights(dir: &Path) -> BTreeMap<String, Vec<f32>> {
    let bytes = std::fs::read(dir.join("checkpoint.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .filter(|(_, t)| t.dtype() == safetensors::Dtype::F32)
        .map(|(n, t)| {
            let v = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (n, v)
        })
        .collect()
}

/// The largest |a − b| over the weights of two checkpoints (printed with its tensor, and the
/// largest root-mean-square difference of a tensor), checking both hold the same tensors.
fn difference(a: &Path, b: &Path) -> f32 {
    let (wa, wb) = (weights(a), weights(b));
    assert_eq!(
        wa.keys().collect::<Vec<_>>(),
        wb.keys().collect::<Vec<_>>(),
        "the same tensors"
    );
    let mut rms = (0f32, String::new());
    let mut abs = (0f32, String::new());
    for (name, va) in &wa {
        let vb = &wb[name];
        assert_eq!(va.len(), vb.len(), "{name}");
        let mut d2 = 0f64;
        for (x, y) in va.iter().zip(vb) {
            assert!(x.is_finite() && y.is_finite(), "{name}");
            d2 += ((x - y) as f64).powi(2);
            if (x - y).abs() > abs.0 {
                abs = ((x - y).abs(), name.clone());
            }
        }
        let r = (d2 / va.len().max(1) as f64).sqrt() as f32;
        if r > rms.0 {
            rms = (r, name.clone());
        }
    }
    println!(
        "  largest weight difference {:.2e} ({}); largest RMS difference of a tensor {:.2e} ({})",
        abs.0, abs.1, rms.0, rms.1
    );
    abs.0
}

/// A port nobody listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Scene {
    _dir: tempfile::TempDir,
    root: std::path::PathBuf,
    config: String,
}

impl Scene {
    fn p(&self, s: &str) -> String {
        self.root.join(s).to_str().unwrap().to_string()
    }

    /// `reloc train` on the scene into `out` with `extra` flags.
    fn train_args(&self, out: &str, extra: &[&str]) -> Vec<String> {
        let mut args: Vec<String> = [
            "train",
            "--dataset",
            &self.p("world"),
            "--depth",
            &self.p("depth"),
            "--preset",
            &self.config,
            "--out",
            out,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        args
    }
}

/// A 64x36 street (16 training views) with simulated fused depth, and the training config:
/// `cpu-scratch` (ResNet-18 at width 0.25 from random weights, fine-tuned end to end, a
/// Transformer head) with 1 epoch of 6 steps at batch 8, BatchNorm frozen and dropout off.
fn scene() -> Scene {
    scene_with(
        "cpu-scratch",
        &[
            ("epochs = 12\n", "epochs = 1\n"),
            ("steps_per_epoch = 40\n", "steps_per_epoch = 6\n"),
            ("batch_size = 16\n", "batch_size = 8\n"),
            ("lr_step_epochs = 8\n", "lr_step_epochs = 0\n"),
            ("dropout = 0.1\n", "dropout = 0.0\n"),
        ],
    )
}

/// The street and `preset`'s config with `edits` (each must apply).
fn scene_with(preset: &str, edits: &[(&str, &str)]) -> Scene {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let p = |s: &str| root.join(s).to_str().unwrap().to_string();
    reloc(&[
        "world",
        "generate",
        "--preset",
        "street",
        "--size",
        "64x36",
        "--frames",
        "16,6",
        "--out",
        &p("world"),
    ]);
    simulated_depth(&p("world"), &p("depth"), &[]);
    let printed = reloc(&[
        "train",
        "--dataset",
        "x",
        "--depth",
        "y",
        "--out",
        "z",
        "--preset",
        preset,
        "--print-config",
    ]);
    let mut toml = String::from_utf8(printed.stdout).unwrap();
    for (from, to) in edits {
        assert!(toml.contains(from), "{preset}'s config has `{from}`");
        toml = toml.replace(from, to);
    }
    let config = p("config.toml");
    std::fs::write(&config, toml).unwrap();
    Scene {
        _dir: dir,
        root,
        config,
    }
}

/// Tolerance on every weight after 6 Adam steps at lr 1e-3 (measured: 3.6e-6; one step:
/// 8e-7). The halves' gradients summed differ from the whole batch's by float association only
/// (~1e-7 relative). Adam divides each gradient by its running RMS, so over more steps, or
/// another draw of batches, a weight whose gradient is nearly zero can take a rounding
/// difference up to the learning rate (seen once: 1.05e-3 on one weight after 2 epochs of 3
/// steps, with the tensors' RMS differences ≤ 5e-5 and the losses equal to 1e-5): the same
/// holds between any two summation orders, PyTorch's DDP included.
const TOLERANCE: f32 = 2e-5;

#[test]
fn two_devices_with_half_the_batch_each_equal_one_device_with_all_of_it() {
    let s = scene();
    let run = |out: &str, extra: &[&str]| {
        let a = s.train_args(out, extra);
        reloc(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>())
    };
    let (one, two) = (s.p("one"), s.p("two"));
    run(&one, &["--device", "cpu"]);
    let out = run(&two, &["--devices", "cpu,cpu"]);
    println!("two devices vs one:");
    let worst = difference(Path::new(&one), Path::new(&two));
    assert!(worst < TOLERANCE, "{worst}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("train (out)"));
    // The metrics agree too (the loss summed over the replicas' shards).
    let metric = |d: &str, key: &str| {
        std::fs::read_to_string(Path::new(d).join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()[key]
                    .as_f64()
                    .unwrap()
            })
            .collect::<Vec<_>>()
    };
    for key in [
        "loss",
        "val_median_translation_m",
        "val_median_rotation_deg",
    ] {
        let (a, b) = (metric(&one, key), metric(&two, key));
        assert_eq!(a.len(), 1);
        assert!(
            (a[0] - b[0]).abs() < 1e-5 * a[0].abs().max(1.0),
            "{key} {a:?} vs {b:?}"
        );
    }
    // The comparison can fail: one more step of one device differs by far more.
    let more = s.p("more");
    run(&more, &["--device", "cpu", "--steps", "7"]);
    println!("one device, one more step:");
    let moved = difference(Path::new(&one), Path::new(&more));
    assert!(moved > 20.0 * TOLERANCE, "{moved}");
    // More peers than samples is an error naming them, not a hang.
    let nine = ["cpu"; 9].join(",");
    let bad = common::reloc_any(
        &s.train_args(&s.p("bad"), &["--devices", &nine])
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
    );
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("9 peers"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    // Two processes on this machine, one device each, over loopback: the orchestrator, and
    // each node's data service on its own port.
    let port = free_port();
    let mut orchestrator = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(["orchestrator", "--port", &port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let nodes: Vec<_> = (0..2)
        .map(|rank| {
            let out = s.p(&format!("node{rank}"));
            let args = s.train_args(
                &out,
                &[
                    "--device",
                    "cpu",
                    "--nodes",
                    "2",
                    "--node-rank",
                    &rank.to_string(),
                    "--orchestrator",
                    &format!("ws://127.0.0.1:{port}"),
                    "--node-address",
                    &format!("ws://127.0.0.1:{}", free_port()),
                ],
            );
            let child = Command::new(env!("CARGO_BIN_EXE_reloc"))
                .args(&args)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            (out, child)
        })
        .collect();
    let mut outs = Vec::new();
    for (out, child) in nodes {
        let o = child.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "node {out}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        outs.push(out);
    }
    let _ = orchestrator.kill();
    let _ = orchestrator.wait();
    for out in &outs {
        println!("two nodes vs one device ({out}):");
        let worst = difference(Path::new(&one), Path::new(out));
        assert!(worst < TOLERANCE, "{worst}");
    }
}

fn epochs_completed(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("state.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["epochs_completed"].as_u64())
        .unwrap_or(0)
}

/// Checkpoints and resume are those of one device: two devices killed (SIGKILL) after a
/// committed epoch and resumed end bit for bit where an uninterrupted two-device run ends.
#[test]
fn two_devices_resume_after_a_kill_exactly() {
    let s = scene();
    let extra = ["--devices", "cpu,cpu", "--epochs", "4", "--steps", "3"];
    let a = s.p("a");
    reloc(
        &s.train_args(&a, &extra)
            .iter()
            .map(|x| x.as_str())
            .collect::<Vec<_>>(),
    );
    let b = s.p("b");
    let mut child = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(s.train_args(&b, &extra))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while epochs_completed(Path::new(&b)) < 1 {
        assert!(t0.elapsed().as_secs() < 600, "no epoch after 600 s");
        assert!(child.try_wait().unwrap().is_none(), "training ended early");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let killed_at = epochs_completed(Path::new(&b));
    assert!(
        killed_at < 4,
        "the run finished before the kill: the test proved nothing"
    );
    let mut resumed = s.train_args(&b, &extra);
    resumed.push("--resume".into());
    reloc(&resumed.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    assert_eq!(epochs_completed(Path::new(&b)), 4);
    println!("two devices, killed after epoch {killed_at} and resumed, vs uninterrupted:");
    assert_eq!(difference(Path::new(&a), Path::new(&b)), 0.0);
    assert_eq!(
        std::fs::read_to_string(Path::new(&a).join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"].clone())
            .collect::<Vec<_>>(),
        std::fs::read_to_string(Path::new(&b).join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"].clone())
            .collect::<Vec<_>>()
    );
}

/// The `cpu` preset's path: the ImageNet MobileNetV2 frozen, the head trained on cached
/// features and a pool of synthetic views' features (the replicas take rows of the cached
/// features instead of images); dropout off.
#[test]
fn frozen_backbone_on_two_devices_equals_one_device() {
    let Some(file) = reloc_testdata::weights(
        "mobilenet_v2-b0353104.pth",
        "frozen_backbone_on_two_devices_equals_one_device",
    ) else {
        return;
    };
    let dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let s = scene_with(
        "cpu",
        &[
            ("epochs = 8\n", "epochs = 1\n"),
            ("steps_per_epoch = 250\n", "steps_per_epoch = 6\n"),
            ("batch_size = 16\n", "batch_size = 8\n"),
            ("dropout = 0.1\n", "dropout = 0.0\n"),
        ],
    );
    let weights = dir.join("mobilenet_v2-b0353104.pth");
    let w = weights.to_str().unwrap();
    let (one, two) = (s.p("one"), s.p("two"));
    for (out, devices) in [(&one, "cpu"), (&two, "cpu,cpu")] {
        let a = s.train_args(out, &["--devices", devices, "--backbone-weights", w]);
        reloc(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    }
    println!("frozen backbone, two devices vs one:");
    let worst = difference(Path::new(&one), Path::new(&two));
    assert!(worst < TOLERANCE, "{worst}");
}
