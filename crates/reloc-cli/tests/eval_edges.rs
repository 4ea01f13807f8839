//! `reloc eval` on imperfect files says what it did (issue 12): duplicates, a byte-order mark
//! with CRLF line ends, unmatched names, extra trailing columns, empty and binary files, and
//! centimetres for an indoor-sized scene.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::path::Path;

use common::reloc_any;

const HEADER: &str = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n";

/// A Cambridge list of `rows` (`name x y z`, identity rotation) in `dir/name`.
fn list(dir: &Path, name: &str, rows: &[(&str, f64, f64, f64)]) -> String {
    let mut s = String::from(HEADER);
    for (n, x, y, z) in rows {
        s.push_str(&format!("{n} {x} {y} {z} 1 0 0 0\n"));
    }
    let p = dir.join(name);
    std::fs::write(&p, s).unwrap();
    p.to_str().unwrap().to_string()
}

fn eval(gt: &str, pred: &str, extra: &[&str]) -> (bool, String, String) {
    let out = tempfile::tempdir().unwrap();
    let mut args = vec![
        "eval",
        "--pred",
        pred,
        "--gt",
        gt,
        "--out",
        out.path().to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = reloc_any(&args);
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn eval_says_what_it_did_with_imperfect_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A room-sized ground truth (2 m across): centimetres.
    let gt = list(
        d,
        "gt.txt",
        &[
            ("a.png", 0.0, 0.0, 0.0),
            ("b.png", 1.0, 0.0, 0.0),
            ("c.png", 2.0, 0.0, 0.0),
            ("d.png", 0.0, 1.0, 0.0),
        ],
    );
    let good = list(
        d,
        "good.txt",
        &[
            ("a.png", 0.01, 0.0, 0.0),
            ("b.png", 1.0, 0.02, 0.0),
            ("c.png", 2.0, 0.0, 0.0),
            ("d.png", 0.0, 1.0, 0.03),
        ],
    );
    let (ok, stdout, err) = eval(&gt, &good, &[]);
    assert!(ok, "{err}");
    assert!(stdout.contains("Median translation (cm)"), "{stdout}");
    // Medians 1.5 cm: shown as centimetres, not as `0.01`/`0.02` metres.
    assert!(stdout.contains("1.50/"), "{stdout}");
    let (_, stdout, _) = eval(&gt, &good, &["--units", "m"]);
    assert!(stdout.contains("Median translation (m)"), "{stdout}");

    // Duplicate prediction names: an error naming both lines; with the flag, a warning.
    let dup = list(
        d,
        "dup.txt",
        &[
            ("a.png", 0.0, 0.0, 0.0),
            ("b.png", 1.0, 0.0, 0.0),
            ("a.png", 0.5, 0.0, 0.0),
        ],
    );
    let (ok, _, err) = eval(&gt, &dup, &[]);
    assert!(
        !ok && err.contains("dup.txt:4") && err.contains("dup.txt:6"),
        "{err}"
    );
    let (ok, _, err) = eval(&gt, &dup, &["--allow-duplicates"]);
    assert!(
        ok && err.contains("duplicate") && err.contains("differ"),
        "{err}"
    );

    // A byte-order mark and CRLF: the first row is not lost.
    let bom = d.join("bom.txt");
    let text = format!("\u{feff}{}", std::fs::read_to_string(&good).unwrap()).replace('\n', "\r\n");
    std::fs::write(&bom, text).unwrap();
    let (ok, stdout, err) = eval(&gt, bom.to_str().unwrap(), &[]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("4 predictions") && stdout.contains("4 matched"),
        "{stdout}"
    );

    // Half of the names unmatched: a console warning with counts and names.
    let half = list(
        d,
        "half.txt",
        &[
            ("a.png", 0.0, 0.0, 0.0),
            ("b.png", 1.0, 0.0, 0.0),
            ("x.png", 0.0, 0.0, 0.0),
            ("y.png", 0.0, 0.0, 0.0),
        ],
    );
    let (ok, _, err) = eval(&gt, &half, &[]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("x.png") && err.contains("c.png"),
        "{err}"
    );

    // Extra trailing numeric columns (a focal length): accepted with a note.
    let extra = d.join("extra.txt");
    let mut s = String::from(HEADER);
    for (n, x) in [
        ("a.png", 0.0),
        ("b.png", 1.0),
        ("c.png", 2.0),
        ("d.png", 0.0),
    ] {
        s.push_str(&format!("{n} {x} 0 0 1 0 0 0 1670.5\n"));
    }
    std::fs::write(&extra, s).unwrap();
    let (ok, _, err) = eval(&gt, extra.to_str().unwrap(), &[]);
    assert!(ok, "{err}");
    assert!(err.contains("extra") && err.contains("ignored"), "{err}");

    // An empty file and a binary file: clear messages.
    let empty = d.join("empty.txt");
    std::fs::write(&empty, "").unwrap();
    let (ok, _, err) = eval(&gt, empty.to_str().unwrap(), &[]);
    assert!(!ok && err.contains("empty"), "{err}");
    let binary = d.join("bin.txt");
    std::fs::write(&binary, b"a.png 0 0 0 1 0 0 0\n\xff\xfe\x00garbage").unwrap();
    let (ok, _, err) = eval(&gt, binary.to_str().unwrap(), &[]);
    assert!(!ok && err.contains("byte offset 20"), "{err}");
    assert_eq!(err.matches("UTF-8").count(), 1, "{err}");
}
