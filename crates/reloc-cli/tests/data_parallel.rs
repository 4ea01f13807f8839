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

/// The largest |a − b| over every weight (printed with its tensor), checking both checkpoints
/// hold the same tensors.
fn worst_difference(a: &Path, b: &Path) -> f32 {
    let (wa, wb) = (weights(a), weights(b));
    assert_eq!(
        wa.keys().collect::<Vec<_>>(),
        wb.keys().collect::<Vec<_>>(),
        "the same tensors"
    );
    let mut worst = (0f32, String::new());
    for (name, va) in &wa {
        let vb = &wb[name];
        assert_eq!(va.len(), vb.len(), "{name}");
        for (x, y) in va.iter().zip(vb) {
            assert!(x.is_finite() && y.is_finite(), "{name}");
            if (x - y).abs() > worst.0 {
                worst = ((x - y).abs(), name.clone());
            }
        }
    }
    println!("  worst at {}", worst.1);
    worst.0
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
/// Transformer head) with 2 epochs of 3 steps at batch 8, BatchNorm frozen and dropout off.
fn scene() -> Scene {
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
        "cpu-scratch",
        "--print-config",
    ]);
    let mut toml = String::from_utf8(printed.stdout).unwrap();
    for (from, to) in [
        ("epochs = 12\n", "epochs = 2\n"),
        ("steps_per_epoch = 40\n", "steps_per_epoch = 1\n"),
        ("batch_size = 16\n", "batch_size = 8\n"),
        ("lr_step_epochs = 8\n", "lr_step_epochs = 0\n"),
        ("dropout = 0.1\n", "dropout = 0.0\n"),
    ] {
        assert!(toml.contains(from), "cpu-scratch's config has `{from}`");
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

/// Tolerance on any weight after 6 Adam steps: the halves' gradients summed differ from the
/// whole batch's by float association (~1e-7 relative); Adam divides by the gradients' running
/// RMS, so a difference can reach lr × (relative difference) per step for the smallest
/// gradients. Measured: see the printed values.
const TOLERANCE: f32 = 1e-4;

#[test]
fn two_devices_with_half_the_batch_each_equal_one_device_with_all_of_it() {
    let s = scene();
    let (one, two) = (s.p("one"), s.p("two"));
    let a = s.train_args(&one, &["--device", "cpu"]);
    reloc(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    let b = s.train_args(&two, &["--devices", "cpu,cpu"]);
    reloc(&b.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    let worst = worst_difference(Path::new(&one), Path::new(&two));
    println!("two devices vs one: worst |difference| over the weights {worst:.2e}");
    assert!(worst < TOLERANCE, "{worst}");
    // The metrics agree too (loss summed over the replicas' shards).
    let loss = |d: &str| {
        std::fs::read_to_string(Path::new(d).join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"]
                    .as_f64()
                    .unwrap()
            })
            .collect::<Vec<_>>()
    };
    let (la, lb) = (loss(&one), loss(&two));
    assert_eq!(la.len(), 2);
    for (x, y) in la.iter().zip(&lb) {
        assert!((x - y).abs() < 1e-4 * x.abs().max(1.0), "loss {x} vs {y}");
    }
    // A sanity check that the comparison can fail: one more step of one device differs.
    let c = s.train_args(&s.p("more"), &["--device", "cpu", "--steps", "4"]);
    reloc(&c.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    let moved = worst_difference(Path::new(&one), Path::new(&s.p("more")));
    println!("one more step moves a weight by up to {moved:.2e}");
    assert!(moved > 10.0 * TOLERANCE, "{moved}");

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
                .stdout(Stdio::piped())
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
        let worst = worst_difference(Path::new(&one), Path::new(out));
        println!("two nodes vs one device ({out}): worst |difference| {worst:.2e}");
        assert!(worst < TOLERANCE, "{worst}");
    }
}
