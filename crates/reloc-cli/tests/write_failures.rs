//! Write failures end with one clear error naming the path, never a panic (issue 12): the output
//! folder of each writer lies under a regular file, so creating it fails (as a read-only or
//! vanished folder would; the tests run as root here, which ignores permission bits).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::{paths_under, reloc, reloc_any};

#[test]
fn an_output_folder_that_cannot_be_created_is_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    let ws = w.to_str().unwrap().to_string();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "12,6", "--out",
        &ws,
    ]);
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, b"not a folder").unwrap();
    let bad = blocker.join("out");
    let bs = bad.to_str().unwrap().to_string();
    let preds = dir.path().join("preds.txt");
    std::fs::write(&preds, b"").unwrap();
    let cases: Vec<(&str, Vec<&str>)> = vec![
        (
            "world generate",
            vec![
                "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "12,6",
                "--out", &bs,
            ],
        ),
        (
            "depth",
            vec![
                "depth",
                "--dataset",
                &ws,
                "--sparse",
                "simulate",
                "--dense",
                "simulate",
                "--out",
                &bs,
            ],
        ),
        (
            "localize",
            vec![
                "localize",
                "--dataset",
                &ws,
                "--retrieval",
                "histogram",
                "--short-side",
                "36",
                "--out",
                &bs,
            ],
        ),
        ("analyze", vec!["analyze", &ws, "--out", &bs]),
    ];
    for (label, args) in cases {
        let out = reloc_any(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{label}: succeeded writing under a file"
        );
        assert!(!stderr.contains("panicked"), "{label}: {stderr}");
        assert!(
            stderr.contains("a-file"),
            "{label}: the message does not name the path: {stderr}"
        );
        // Nothing was made beside the blocking file.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 3, "{label}: {names:?}");
    }
}

/// A full disk, simulated with a file size limit (`ulimit -f`, SIGXFSZ ignored, so that a write
/// past the limit fails with EFBIG as a write to a full disk fails with ENOSPC: no tmpfs needs
/// mounting): each writer stops with one error naming the file it was writing, non-zero exit,
/// no panic; no temporary file is left, no final manifest is written, and every image it did
/// write is whole. Two limits: one that stops at the first image, one at the manifest.
#[test]
fn a_full_disk_is_one_error_naming_the_file_and_leaves_nothing_partial() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    let ws = w.to_str().unwrap().to_string();
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "96x54", "--frames", "40,6", "--out",
        &ws,
    ]);
    let depth = dir.path().join("depth");
    let ds = depth.to_str().unwrap().to_string();
    reloc(&[
        "depth",
        "--dataset",
        &ws,
        "--sparse",
        "simulate",
        "--dense",
        "simulate",
        "--out",
        &ds,
    ]);
    // (command line with OUT for the output, the file it writes last)
    let cases: Vec<(String, &str)> = vec![
        (
            "world generate --world street --size 96x54 --frames 40,6 --out OUT".into(),
            "dataset.json",
        ),
        (
            format!("depth --dataset {ws} --sparse simulate --dense simulate --out OUT"),
            "depth.json",
        ),
        (
            format!("synth --dataset {ws} --depth {ds} --synth out --per-image 1 --out OUT"),
            "dataset.json",
        ),
        (format!("analyze {ws} --out OUT"), "trajectory.png"),
        (
            format!("index build --dataset {ws} --retrieval histogram --out OUT/index.json"),
            "index.json",
        ),
        (
            format!("localize --dataset {ws} --retrieval histogram --out OUT"),
            "predictions.json",
        ),
    ];
    for blocks in [4, 40] {
        for (k, (line, last)) in cases.iter().enumerate() {
            if blocks == 40 && line.starts_with("localize") {
                continue; // its files are all smaller than 20 KB
            }
            let out = dir.path().join(format!("out-{blocks}-{k}"));
            std::fs::create_dir_all(&out).unwrap();
            let line = line.replace("OUT", out.to_str().unwrap());
            let o = std::process::Command::new("sh")
                .arg("-c")
                .arg(format!(
                    "trap '' XFSZ; ulimit -f {blocks}; exec \"$0\" {line}"
                ))
                .arg(env!("CARGO_BIN_EXE_reloc"))
                .env("RUST_BACKTRACE", "0")
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(
                !o.status.success(),
                "limit {blocks}: reloc {line} succeeded:\n{err}"
            );
            assert!(!err.contains("panicked"), "reloc {line}: {err}");
            assert!(err.contains("File too large"), "reloc {line}: {err}");
            // One error, naming a file under the output folder.
            let error_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("Error:")).collect();
            assert_eq!(error_lines.len(), 1, "reloc {line}: {err}");
            assert!(
                error_lines[0].contains(out.to_str().unwrap()),
                "reloc {line}: the error names no file under {}: {err}",
                out.display()
            );
            let files = paths_under(&out);
            assert!(
                !out.join(last).exists(),
                "limit {blocks}: reloc {line}: wrote {last} though it failed"
            );
            for f in &files {
                let name = f.to_string_lossy();
                assert!(!name.contains("tmp-"), "reloc {line} left {name}");
                if name.ends_with(".png") {
                    assert!(image::open(f).is_ok(), "reloc {line} left a broken {name}");
                }
            }
        }
    }
}
