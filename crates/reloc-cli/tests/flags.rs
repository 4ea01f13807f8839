//! Enum-like flags and source specs are checked when the command line is read, before any
//! dataset is opened: the datasets named here do not exist, so an error about the flag (exit
//! status 2, clap's usage error, with the accepted values) shows that no work started.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use std::process::Command;

fn reloc(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(args)
        .output()
        .expect("run reloc");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_flags_fail_before_any_work() {
    let cases: &[(&[&str], &str)] = &[
        (
            &[
                "synth",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--mode",
                "bogus",
            ],
            "in, out, auto",
        ),
        (
            &[
                "synth",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--preset",
                "city",
            ],
            "outdoor, indoor",
        ),
        (
            &[
                "depth",
                "--dataset",
                "/no/such",
                "--out",
                "/no/o",
                "--sparse",
                "mvs",
            ],
            "nvm:PATH, colmap:DIR or kapture:DIR",
        ),
        (
            &[
                "depth",
                "--dataset",
                "/no/such",
                "--out",
                "/no/o",
                "--dense",
                "midas",
            ],
            "onnx:MODEL",
        ),
        (
            &[
                "localize",
                "--dataset",
                "/no/such",
                "--out",
                "/no/o",
                "--take",
                "all",
            ],
            "both, rotation, translation",
        ),
        (
            &[
                "localize",
                "--dataset",
                "/no/such",
                "--out",
                "/no/o",
                "--retrieval",
                "netvlad",
            ],
            "gem, imagenet, histogram, thumbnail, oracle",
        ),
        (
            &[
                "train",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--head",
                "cnn",
            ],
            "transformer, mlp, correlation",
        ),
        (
            &[
                "train",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--token-grid",
                "3",
            ],
            "ROWSxCOLS",
        ),
        (
            &[
                "train",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--preset",
                "gpu-huge",
            ],
            "not a preset",
        ),
        (
            &[
                "train",
                "--dataset",
                "/no/such",
                "--depth",
                "/no/d",
                "--out",
                "/no/o",
                "--freeze-backbone",
                "some",
            ],
            "all, none or a stage count",
        ),
        (
            &[
                "index",
                "build",
                "/no/such",
                "--out",
                "/no/o",
                "--retrieval",
                "sift",
            ],
            "gem, imagenet, histogram, thumbnail, oracle",
        ),
        (
            &["world", "generate", "--out", "/no/o", "--size", "4x4"],
            "at least 8x8",
        ),
        (
            &["world", "generate", "--out", "/no/o", "--format", "hloc"],
            "reloc, cambridge, 7scenes, kapture",
        ),
        (
            &[
                "split", "/no/such", "--train", "5-1", "--test", "6", "--out", "/no/o",
            ],
            "ends before it starts",
        ),
        (
            &["demo", "--preset", "city", "--out", "/no/o"],
            "street, room",
        ),
        (
            &["--seven-scenes", "sensor", "analyze", "/no/such"],
            "file, kinect",
        ),
    ];
    for (args, accepted) in cases {
        let (code, err) = reloc(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(accepted), "{args:?}: {err}");
        assert!(!err.contains("opening"), "{args:?} opened a dataset: {err}");
    }
}

/// Flags that contradict each other are refused by the parser, naming both, instead of one
/// silently winning.
#[test]
fn conflicting_flags_are_refused() {
    let cases: &[&[&str]] = &[
        &["demo", "--quick", "--paper", "--out", "/no/o"],
        &[
            "train",
            "--dataset",
            "/no/such",
            "--out",
            "/no/o",
            "--mlp",
            "--head",
            "correlation",
        ],
        &[
            "localize",
            "--dataset",
            "/no/such",
            "--out",
            "/no/o",
            "--random-nn",
            "--retrieval",
            "histogram",
        ],
        &[
            "localize",
            "--dataset",
            "/no/such",
            "--out",
            "/no/o",
            "--gem-weights",
            "/no/w.pth",
            "--retrieval",
            "imagenet",
        ],
    ];
    for args in cases {
        let (code, err) = reloc(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("cannot be used with"), "{args:?}: {err}");
    }
}

/// Earlier spellings (`analyze DATASET`, `demo --preset`, `synth --mode`, `--scene-preset`)
/// still read, each with a warning that names today's spelling.
#[test]
fn earlier_spellings_warn_and_still_work() {
    let (code, err) = reloc(&["analyze", "/no/such/dataset"]);
    assert_ne!(code, 2, "parsed as before: {err}");
    assert!(
        err.contains("reloc analyze --dataset DATASET") && err.contains("/no/such/dataset"),
        "{err}"
    );
    let (code, err) = reloc(&["demo", "--preset", "city", "--out", "/no/o"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("is now `--world`") && err.contains("street, room"),
        "{err}"
    );
    let (code, err) = reloc(&[
        "synth",
        "--dataset",
        "/no/such",
        "--depth",
        "/no/d",
        "--mode",
        "sideways",
        "--out",
        "/no/o",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("is now `--synth`") && err.contains("sideways"),
        "{err}"
    );
}
