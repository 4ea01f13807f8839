//! `reloc train` on a tiny built-in world: the outputs of a run, localisation with it (top-1,
//! top-K fusion, oracle NN, retrieval alone) and `--resume` after SIGKILL
//! ending bit-identical to an uninterrupted run of the same seed (weights and every logged
//! loss; the optimiser state comes back from the resume files).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::reloc;

fn train_args<'a>(world: &'a str, depth: &'a str, out: &'a str, preset: &'a str) -> Vec<&'a str> {
    vec![
        "train",
        "--dataset",
        world,
        "--depth",
        depth,
        "--synth",
        "out",
        "--preset",
        preset,
        "--epochs",
        "4",
        "--steps",
        "3",
        "--seed",
        "7",
        "--out",
        out,
    ]
}

fn epochs_completed(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("state.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| v["epochs_completed"].as_u64())
        .unwrap_or(0) as usize
}

/// The losses and validation errors of every epoch (timings left out).
fn logged(dir: &Path) -> Vec<(u64, f64, f64, f64)> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["epoch"].as_u64().unwrap(),
                v["loss"].as_f64().unwrap(),
                v["loss_quaternion"].as_f64().unwrap(),
                v["val_median_translation_m"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// The weight-free preset: the whole network trains on images (colour jitter, synthesis per
/// step).
#[test]
fn train_writes_its_outputs_and_resume_after_sigkill_is_exact() {
    train_and_resume("cpu-scratch");
}

/// The `cpu` preset: torchvision's ImageNet MobileNetV2 frozen, training on cached features and
/// a pool of synthetic views redrawn every epoch; the same outputs and the same exact resume.
/// Skips with a message when the weights are not on this machine.
#[test]
fn imagenet_frozen_training_resumes_exactly() {
    let Some(file) = reloc_testdata::weights(
        "mobilenet_v2-b0353104.pth",
        "imagenet_frozen_training_resumes_exactly",
    ) else {
        return;
    };
    let dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
    std::env::set_var("RELOC_WEIGHTS", &dir);
    train_and_resume("cpu");
}

fn train_and_resume(preset: &str) {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let depth = dir.path().join("depth");
    let (w, d) = (world.to_str().unwrap(), depth.to_str().unwrap());
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "30,6", "--out",
        w,
    ]);
    common::simulated_depth(w, d, &[]);

    // The data pipeline benchmark runs on the same data and is deterministic in parallel.
    let bench = reloc(&[
        "bench",
        "pipeline",
        "--dataset",
        w,
        "--depth",
        d,
        "--samples",
        "8",
        "--json",
    ]);
    let b: serde_json::Value = serde_json::from_slice(&bench.stdout).unwrap();
    assert_eq!(b["sampling"].as_array().unwrap().len(), 3);
    assert!(b["load_images_per_s"].as_f64().unwrap() > 0.0);
    assert!(b["sampling"][2]["samples_per_s_parallel"].as_f64().unwrap() > 0.0);

    // Uninterrupted run.
    let a = dir.path().join("a");
    reloc(&train_args(w, d, a.to_str().unwrap(), preset));
    assert_eq!(epochs_completed(&a), 4);
    let log_a = logged(&a);
    assert_eq!(log_a.len(), 4);
    assert!(
        log_a.iter().all(|l| l.1.is_finite() && l.1 > 0.0),
        "{log_a:?}"
    );
    for f in [
        "checkpoint.safetensors",
        "config.json",
        "loss_curve.png",
        "val_curve.png",
        "resume/model-4.bpk",
        "resume/optim-4.bpk",
    ] {
        assert!(a.join(f).is_file(), "missing {f}");
    }
    // Only the last epoch's resume files are kept.
    assert!(!a.join("resume/model-3.bpk").exists());

    // Localisation with the trained model: top-1, top-3 fusion, the oracle NN, and retrieval
    // alone (no model); every query gets a prediction in every format; eval reads them.
    let a_str = a.to_str().unwrap();
    let mut evals = Vec::new();
    for (tag, extra) in [
        ("top1", vec!["--model", a_str, "--retrieval", "histogram"]),
        (
            "top3",
            vec!["--model", a_str, "--retrieval", "histogram", "--top-k", "3"],
        ),
        ("oracle", vec!["--model", a_str, "--retrieval", "oracle"]),
        (
            "retrieval",
            vec!["--retrieval", "histogram", "--short-side", "36"],
        ),
    ] {
        let out = dir.path().join(format!("loc-{tag}"));
        let mut args = vec!["localize", "--dataset", w, "--out", out.to_str().unwrap()];
        args.extend(extra);
        reloc(&args);
        let preds: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("predictions.json")).unwrap())
                .unwrap();
        let n = preds["predictions"]
            .as_array()
            .map(|a| a.len())
            .unwrap_or(0);
        assert_eq!(n, 12, "{tag}: 2 test walks x 6 frames");
        let hloc = std::fs::read_to_string(out.join("predictions_hloc.txt")).unwrap();
        assert_eq!(
            hloc.lines().filter(|l| !l.starts_with('#')).count(),
            12,
            "{tag}"
        );
        evals.push(format!("{tag}={}", out.join("predictions.json").display()));
    }
    let eval_out = dir.path().join("eval");
    let mut eval_args = vec![
        "eval",
        "--gt",
        w,
        "--json",
        "--out",
        eval_out.to_str().unwrap(),
    ];
    for e in &evals {
        eval_args.extend(["--pred", e.as_str()]);
    }
    let ev = reloc(&eval_args);
    let v: serde_json::Value = serde_json::from_slice(&ev.stdout).unwrap();
    let text = v.to_string();
    for tag in ["top1", "top3", "oracle", "retrieval"] {
        assert!(text.contains(tag), "eval output lacks {tag}: {text}");
    }
    // Without a model, `--retrieval gem` has no backbone: a clear error.
    let bad = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(["localize", "--dataset", w, "--retrieval", "gem", "--out"])
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--model"));

    // The same run, killed with SIGKILL after its first committed epoch, then resumed.
    let b = dir.path().join("b");
    let mut child = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(train_args(w, d, b.to_str().unwrap(), preset))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while epochs_completed(&b) < 1 {
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no epoch after 600 s"
        );
        assert!(child.try_wait().unwrap().is_none(), "training ended early");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let killed_at = epochs_completed(&b);
    assert!(
        killed_at < 4,
        "the run finished before the kill ({killed_at} epochs): the test proved nothing"
    );
    let mut resumed = train_args(w, d, b.to_str().unwrap(), preset);
    resumed.push("--resume");
    reloc(&resumed);
    assert_eq!(epochs_completed(&b), 4);
    assert_eq!(
        logged(&b),
        log_a,
        "metrics after kill at epoch {killed_at} + resume"
    );
    // The weights (and BatchNorm statistics) are bit-identical. The resume files themselves
    // hold run-specific parameter ids, so they are not compared byte for byte; a wrong Adam
    // state after the resume would show in the weights and losses of the later epochs.
    let (fa, fb) = (
        std::fs::read(a.join("checkpoint.safetensors")).unwrap(),
        std::fs::read(b.join("checkpoint.safetensors")).unwrap(),
    );
    let (ta, tb) = (
        safetensors::SafeTensors::deserialize(&fa).unwrap(),
        safetensors::SafeTensors::deserialize(&fb).unwrap(),
    );
    let mut names = ta.names();
    names.sort();
    let mut names_b = tb.names();
    names_b.sort();
    assert_eq!(names, names_b);
    assert!(names.len() > 10, "{} tensors", names.len());
    for n in names {
        let (x, y) = (ta.tensor(n).unwrap(), tb.tensor(n).unwrap());
        assert_eq!(x.shape(), y.shape(), "{n}");
        assert!(
            x.data() == y.data(),
            "tensor {n} differs after kill at epoch {killed_at} + resume"
        );
    }
}
