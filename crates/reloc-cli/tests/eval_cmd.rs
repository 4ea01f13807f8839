//! `reloc eval` on small files in every prediction format, against hand-computed medians.
//!
//! Ground-truth cameras have the identity rotation; a prediction `(dx, θ)` sits `dx` metres
//! along world x from its ground truth, rotated θ about the optical axis, so its errors are
//! exactly `dx` m and `θ`°. The pose lines are written here from the formulas of each format,
//! not with reloc's writers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::Path;
use std::process::{Command, Output};

fn reloc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args(args)
        .output()
        .unwrap()
}

fn eval_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["eval"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = reloc(&all);
    assert!(
        out.status.success(),
        "reloc {all:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `(w, x, y, z)` of the world-to-camera rotation of a camera rotated `deg` about its z axis
/// (world_from_cam = Rz(θ), so cam_from_world = Rz(−θ)).
fn cam_from_world_q(deg: f64) -> [f64; 4] {
    let h = deg.to_radians() / 2.0;
    [h.cos(), 0.0, 0.0, -h.sin()]
}

/// hloc line: `name qw qx qy qz tx ty tz` with t = −R_cw c for the centre c = (cx, 0, 0).
fn hloc_line(name: &str, cx: f64, deg: f64) -> String {
    let q = cam_from_world_q(deg);
    let (s, c) = deg.to_radians().sin_cos();
    // R_cw (cx, 0, 0) = Rz(−θ)(cx, 0, 0) = (cx cos θ, −cx sin θ, 0).
    let t = [-cx * c, cx * s, 0.0];
    format!(
        "{name} {} {} {} {} {} {} {}",
        q[0], q[1], q[2], q[3], t[0], t[1], t[2]
    )
}

/// Cambridge row: `name X Y Z W P Q R` (centre, world-to-camera quaternion).
fn cambridge_line(name: &str, cx: f64, deg: f64) -> String {
    let q = cam_from_world_q(deg);
    format!("{name} {cx} 0 0 {} {} {} {}", q[0], q[1], q[2], q[3])
}

/// 4x4 world_from_cam row-major: Rz(θ) and the centre (cx, 0, 0).
fn world_from_cam(cx: f64, deg: f64) -> [f64; 16] {
    let (s, c) = deg.to_radians().sin_cos();
    [
        c, -s, 0.0, cx, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ]
}

fn pose_txt(cx: f64, deg: f64) -> String {
    let m = world_from_cam(cx, deg);
    m.chunks(4)
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:.12}"))
                .collect::<Vec<_>>()
                .join("\t")
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn close(v: &serde_json::Value, want: f64) -> bool {
    (v.as_f64().unwrap_or(f64::NAN) - want).abs() < 1e-6
}

fn method<'a>(r: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    r["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == name)
        .unwrap_or_else(|| panic!("no method {name} in {r}"))
}

/// A Cambridge scene `Kings` with five test frames at x = 0, 10, 20, 30, 40 (identity
/// rotation) and one training frame.
fn cambridge_scene(root: &Path) -> std::path::PathBuf {
    let dir = root.join("Kings");
    std::fs::create_dir_all(&dir).unwrap();
    let mut test =
        String::from("Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n");
    for i in 1..=5 {
        test.push_str(&format!(
            "seq1/frame0000{i}.png {} 0 0 1 0 0 0\n",
            10.0 * (i - 1) as f64
        ));
    }
    std::fs::write(dir.join("dataset_test.txt"), test).unwrap();
    std::fs::write(
        dir.join("dataset_train.txt"),
        "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n\
         seq2/frame00001.png 5 0 0 1 0 0 0\n",
    )
    .unwrap();
    dir
}

#[test]
fn cambridge_gt_with_hloc_json_and_list_predictions() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = cambridge_scene(tmp.path());
    let x = |i: usize| 10.0 * (i - 1) as f64;

    // A (hloc): errors (0.1, 1), (0.2, 1.5), (0.4, 3), (3, 12); frame 5 missing. (No error sits
    // on a threshold: 10.05 - 10 is not 0.05 in floating point.)
    let a: Vec<(f64, f64)> = vec![(0.1, 1.0), (0.2, 1.5), (0.4, 3.0), (3.0, 12.0)];
    let mut hloc = String::from("# hloc localisation results\n\n");
    for (i, (dx, deg)) in a.iter().enumerate() {
        let n = i + 1;
        hloc.push_str(&hloc_line(
            &format!("seq1/frame0000{n}.png"),
            x(n) + dx,
            *deg,
        ));
        hloc.push('\n');
    }
    let a_path = tmp.path().join("a_results.txt");
    std::fs::write(&a_path, hloc).unwrap();

    // B (reloc JSON, `.jpg` names, matched through normalisation): (0.04, 0.5) (0.04, 0.5)
    // (0.1, 1) (0.2, 2) (1, 4), plus an extra prediction matching nothing.
    let b: Vec<(f64, f64)> = vec![(0.04, 0.5), (0.04, 0.5), (0.1, 1.0), (0.2, 2.0), (1.0, 4.0)];
    let mut preds: Vec<serde_json::Value> = b
        .iter()
        .enumerate()
        .map(|(i, (dx, deg))| {
            let n = i + 1;
            serde_json::json!({
                "name": format!("./seq1/frame0000{n}.jpg"),
                "world_from_cam": world_from_cam(x(n) + dx, *deg).to_vec(),
                "nn": "seq2/frame00001.png",
            })
        })
        .collect();
    preds.push(serde_json::json!({
        "name": "seq9/unknown.png",
        "world_from_cam": world_from_cam(0.0, 0.0).to_vec(),
    }));
    let b_path = tmp.path().join("b.json");
    std::fs::write(
        &b_path,
        serde_json::to_string_pretty(&serde_json::json!({
            "format": "reloc-predictions", "version": 1, "predictions": preds
        }))
        .unwrap(),
    )
    .unwrap();

    // C (Cambridge list without header): (0.3, 3) (0.1, 1) (0.2, 2) (0.4, 4); frame 5 missing.
    let c: Vec<(f64, f64)> = vec![(0.3, 3.0), (0.1, 1.0), (0.2, 2.0), (0.4, 4.0)];
    let list: String = c
        .iter()
        .enumerate()
        .map(|(i, (dx, deg))| {
            let n = i + 1;
            cambridge_line(&format!("seq1/frame0000{n}.png"), x(n) + dx, *deg) + "\n"
        })
        .collect();
    let c_path = tmp.path().join("c_list.txt");
    std::fs::write(&c_path, list).unwrap();

    let out = tmp.path().join("out");
    let a_spec = format!("A={}", p(&a_path));
    let c_spec = format!("C={}", p(&c_path));
    let r = eval_json(&[
        "--gt",
        p(&gt),
        "--pred",
        &a_spec,
        "--pred",
        p(&b_path),
        "--pred",
        &c_spec,
        "--out",
        p(&out),
    ]);
    assert_eq!(r["scene"], "Kings");
    assert_eq!(r["ground_truth"]["count"], 5, "test split only");
    assert_eq!(r["ground_truth"]["split"], "test");

    // A: t 0.1 0.2 0.4 3 inf -> 0.4; r 1 1.5 3 12 180 -> 3.
    let ma = method(&r, "A");
    assert_eq!(ma["predictions"]["format"], "hloc");
    let s = &ma["summary"];
    assert!(close(&s["median_translation_m"], 0.4), "{s}");
    assert!(close(&s["median_rotation_deg"], 3.0), "{s}");
    assert!(close(&s["mean_translation_m"], 0.925), "{s}");
    assert!(close(&s["mean_rotation_deg"], 4.375), "{s}");
    assert_eq!(s["count"], 5);
    assert_eq!(s["failed"], 1);
    let fr: Vec<f64> = s["within"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w[2].as_f64().unwrap())
        .collect();
    // 5cm/5°: none; 25cm/2°: 1, 2; 50cm/5°: 1, 2, 3; 5m/10°: 1, 2, 3 (4 has 12°).
    assert_eq!(fr, vec![0.0, 0.4, 0.6, 0.6]);
    assert_eq!(ma["missing"][0], "seq1/frame00005.png");
    let failed = &ma["errors"][4];
    assert_eq!(failed["translation_m"], "inf");
    assert!(close(&failed["rotation_deg"], 180.0));
    assert!(failed["prediction"].is_null());

    // B: t 0.04 0.04 0.1 0.2 1 -> 0.1; r 0.5 0.5 1 2 4 -> 1; all five within 5m/10°.
    let mb = method(&r, "b");
    assert_eq!(mb["predictions"]["format"], "reloc-json");
    assert_eq!(mb["matched_normalised"], 5);
    assert_eq!(mb["unmatched_predictions"][0], "seq9/unknown.png");
    let s = &mb["summary"];
    assert!(close(&s["median_translation_m"], 0.1), "{s}");
    assert!(close(&s["median_rotation_deg"], 1.0), "{s}");
    assert!(close(&s["within"][0][2], 0.4), "{s}"); // 5cm/5°: frames 1, 2
    assert!(close(&s["within"][3][2], 1.0), "{s}");
    assert_eq!(s["failed"], 0);

    // C: t 0.3 0.1 0.2 0.4 inf -> 0.3; r 3 1 2 4 180 -> 3 (six-decimal list values).
    let mc = method(&r, "C");
    assert_eq!(mc["predictions"]["format"], "cambridge");
    let s = &mc["summary"];
    assert!(
        (s["median_translation_m"].as_f64().unwrap() - 0.3).abs() < 1e-5,
        "{s}"
    );
    assert!(
        (s["median_rotation_deg"].as_f64().unwrap() - 3.0).abs() < 1e-3,
        "{s}"
    );

    // The table row and cell, and the files.
    assert_eq!(r["table"]["scenes"][0], "Kings");
    assert_eq!(r["table"]["rows"].as_array().unwrap().len(), 3);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("| Method | Kings | Average |"), "{md}");
    assert!(md.contains("| A | 0.40/3.00 | 0.40/3.00 |"), "{md}");
    assert!(md.contains("| b | 0.10/1.00 |"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json, r);
    let png = image::open(out.join("error_curves.png")).unwrap();
    assert!(png.width() > 1000 && png.height() > 300);

    // Without --json: the table is printed.
    let a_spec = format!("A={}", p(&a_path));
    let text = reloc(&["eval", "--gt", p(&gt), "--pred", &a_spec, "--out", p(&out)]);
    assert!(text.status.success());
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.contains("| A | 0.40/3.00 | 0.40/3.00 |"), "{stdout}");
    assert!(stdout.contains("1 failed"), "{stdout}");

    // The test list as a file gives the same queries; the scene is named after its folder.
    let r2 = eval_json(&[
        "--gt",
        p(&gt.join("dataset_test.txt")),
        "--pred",
        p(&a_path),
        "--out",
        p(&out),
    ]);
    assert_eq!(r2["scene"], "Kings");
    assert_eq!(r2["ground_truth"]["format"], "cambridge");
    assert!(close(
        &method(&r2, "a_results")["summary"]["median_translation_m"],
        0.4
    ));
}

#[test]
fn seven_scenes_folder_even_count_and_pose_folder_predictions() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = tmp.path().join("chess");
    for (seq, frames) in [("seq-01", 1), ("seq-02", 4)] {
        std::fs::create_dir_all(gt.join(seq)).unwrap();
        for k in 0..frames {
            std::fs::write(
                gt.join(seq).join(format!("frame-00000{k}.pose.txt")),
                pose_txt(k as f64, 0.0),
            )
            .unwrap();
        }
    }
    std::fs::write(gt.join("TrainSplit.txt"), "sequence1\r\n").unwrap();
    std::fs::write(gt.join("TestSplit.txt"), "sequence2\r\n").unwrap();

    // Predictions as a 7-Scenes pose folder: (0.02, 1) (0.04, 2) (0.08, 3); frame 3 missing.
    let errs = [(0.02, 1.0), (0.04, 2.0), (0.08, 3.0)];
    let pred = tmp.path().join("pred7");
    std::fs::create_dir_all(pred.join("seq-02")).unwrap();
    let mut hloc = String::new();
    for (k, (dx, deg)) in errs.iter().enumerate() {
        std::fs::write(
            pred.join("seq-02").join(format!("frame-00000{k}.pose.txt")),
            pose_txt(k as f64 + dx, *deg),
        )
        .unwrap();
        hloc.push_str(&hloc_line(
            &format!("seq-02/frame-00000{k}.color.png"),
            k as f64 + dx,
            *deg,
        ));
        hloc.push('\n');
    }
    let hloc_path = tmp.path().join("hloc.txt");
    std::fs::write(&hloc_path, hloc).unwrap();

    let out = tmp.path().join("out");
    let spec = format!("folder={}", p(&pred));
    let r = eval_json(&[
        "--gt",
        p(&gt),
        "--pred",
        &spec,
        "--pred",
        p(&hloc_path),
        "--out",
        p(&out),
    ]);
    assert_eq!(r["scene"], "chess");
    assert_eq!(r["ground_truth"]["count"], 4);
    for name in ["folder", "hloc"] {
        // Even count: t 0.02 0.04 0.08 inf -> (0.04 + 0.08) / 2; r 1 2 3 180 -> 2.5.
        let s = &method(&r, name)["summary"];
        assert!(
            (s["median_translation_m"].as_f64().unwrap() - 0.06).abs() < 1e-9,
            "{name} {s}"
        );
        assert!(
            (s["median_rotation_deg"].as_f64().unwrap() - 2.5).abs() < 1e-6,
            "{name} {s}"
        );
        assert_eq!(s["failed"], 1);
        assert!(close(&s["within"][0][2], 0.5), "{name} {s}"); // 5cm/5°: frames 0, 1
    }
    assert_eq!(method(&r, "folder")["predictions"]["format"], "dataset");
    assert_eq!(method(&r, "folder")["matched_exact"], 3);

    // One pose file as ground truth: a single query, named after its sequence.
    let single = eval_json(&[
        "--gt",
        p(&gt.join("seq-02/frame-000001.pose.txt")),
        "--pred",
        p(&hloc_path),
        "--out",
        p(&out),
    ]);
    assert_eq!(single["scene"], "chess");
    assert_eq!(single["ground_truth"]["count"], 1);
    assert!(close(
        &method(&single, "hloc")["summary"]["median_translation_m"],
        0.04
    ));

    // --split all takes the training sequence too: 5 queries, 2 failed.
    let all = eval_json(&[
        "--gt",
        p(&gt),
        "--pred",
        p(&hloc_path),
        "--split",
        "all",
        "--out",
        p(&out),
    ]);
    assert_eq!(all["ground_truth"]["count"], 5);
    assert_eq!(method(&all, "hloc")["summary"]["failed"], 2);
}

#[test]
fn ambiguous_rows_need_format_and_errors_name_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let gt = cambridge_scene(tmp.path());
    // Identity rotation, t = (1, 0, 0): both `1 0 0 0` and `0 1 0 0` are unit quaternions.
    let ambiguous = tmp.path().join("amb.txt");
    std::fs::write(&ambiguous, "seq1/frame00001.png 1 0 0 0 1 0 0\n").unwrap();
    let out = tmp.path().join("out");
    let o = reloc(&[
        "eval",
        "--gt",
        p(&gt),
        "--pred",
        p(&ambiguous),
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("amb.txt") && err.contains("explicitly"),
        "{err}"
    );

    // As hloc: centre −t = (−1, 0, 0), 1 m from the ground truth at the origin; 4 failed.
    let r = eval_json(&[
        "--gt",
        p(&gt),
        "--pred",
        p(&ambiguous),
        "--format",
        "hloc",
        "--out",
        p(&out),
    ]);
    let s = &method(&r, "amb")["summary"];
    assert!(
        close(&r["methods"][0]["errors"][0]["translation_m"], 1.0),
        "{r}"
    );
    assert_eq!(s["failed"], 4);
    assert_eq!(s["median_translation_m"], "inf");
    assert!(close(&s["median_rotation_deg"], 180.0));
    // As Cambridge: centre (1, 0, 0), quaternion (0, 1, 0, 0) = 180° about x.
    let r = eval_json(&[
        "--gt",
        p(&gt),
        "--pred",
        p(&ambiguous),
        "--format",
        "cambridge",
        "--out",
        p(&out),
    ]);
    assert!(
        close(&r["methods"][0]["errors"][0]["rotation_deg"], 180.0),
        "{r}"
    );

    let bad = tmp.path().join("bad.txt");
    std::fs::write(
        &bad,
        format!(
            "{}\nseq1/frame00002.png 1 0 0 0 x 0 0\n",
            hloc_line("seq1/frame00001.png", 0.0, 10.0)
        ),
    )
    .unwrap();
    let o = reloc(&[
        "eval",
        "--gt",
        p(&gt),
        "--pred",
        p(&bad),
        "--format",
        "hloc",
        "--out",
        p(&out),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.txt:2") && err.contains("`tx`"), "{err}");
}
