//! Write failures end with one clear error naming the path, never a panic (issue 12): the output
//! folder of each writer lies under a regular file, so creating it fails (as a read-only or
//! vanished folder would; the tests run as root here, which ignores permission bits).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::{reloc, reloc_any};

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
