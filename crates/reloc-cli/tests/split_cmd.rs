//! `reloc split`: a reloc-layout view of a dataset with a split by frame index; on the real
//! 7-Scenes redkitchen with the Kinect calibration it keeps the depth registration.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::process::Command;

mod common;
use common::reloc;

#[test]
fn split_view_of_a_world_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let view = dir.path().join("view");
    let (w, v) = (world.to_str().unwrap(), view.to_str().unwrap());
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "4,3", "--out", w,
    ]);
    // 16 training + 6 test frames; take frames 0-9 as train, 12 and 14-15 as test.
    reloc(&[
        "split", w, "--train", "0-9", "--test", "12,14-15", "--out", v,
    ]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(view.join("dataset.json")).unwrap()).unwrap();
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 13);
    let test: Vec<&serde_json::Value> = frames.iter().filter(|f| f["split"] == "test").collect();
    assert_eq!(test.len(), 3);
    // Paths point at the source files.
    let img = frames[0]["image"].as_str().unwrap();
    assert!(std::path::Path::new(img).is_absolute() && std::path::Path::new(img).is_file());
    assert_eq!(
        std::fs::read_to_string(view.join("test.txt"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    // The view is a dataset: retrieval-only localisation runs on it.
    let loc = dir.path().join("loc");
    reloc(&[
        "localize",
        "--dataset",
        v,
        "--retrieval",
        "histogram",
        "--short-side",
        "36",
        "--out",
        loc.to_str().unwrap(),
    ]);
    assert!(loc.join("predictions_cambridge.txt").is_file());
    // Overlapping or empty splits are clear errors.
    for (train, test) in [("0-5", "5-6"), ("0-5", "100-200")] {
        let out = Command::new(env!("CARGO_BIN_EXE_reloc"))
            .args(["split", w, "--train", train, "--test", test, "--out", v])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{train} / {test}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("both") || err.contains("non-empty"), "{err}");
    }
}

#[test]
fn split_of_redkitchen_keeps_the_kinect_registration() {
    let Some(scene) = reloc_testdata::data(
        "7scenes/redkitchen",
        "split_of_redkitchen_keeps_the_kinect_registration",
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("view");
    reloc(&[
        "--seven-scenes",
        "kinect",
        "split",
        scene.to_str().unwrap(),
        "--train",
        "0-599",
        "--test",
        "700-999",
        "--out",
        v.to_str().unwrap(),
    ]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(v.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(m["frames"].as_array().unwrap().len(), 900);
    assert_eq!(m["cameras"][0]["fx"], 525.0);
    let f = &m["frames"][0];
    assert_eq!(f["depth_invalid"], serde_json::json!([0, 65535]));
    assert_eq!(f["depth_registration"]["depth_camera"]["fx"], 585.0);
    assert_eq!(m["depth_scale_m"], 0.001);
}

/// `reloc split --poses FILE`: the view's poses come from a pose file (hloc rows, a trailing
/// focal length ignored, names matched without the image extension); a name the dataset lacks,
/// a duplicate name and a non-unit quaternion are errors naming the line, which `--skip-bad`
/// turns into rows left out and listed in `poses.json`.
#[test]
fn split_with_poses_from_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let (w, v) = (world.to_str().unwrap(), dir.path().join("view"));
    reloc(&[
        "world", "generate", "--preset", "street", "--size", "64x36", "--frames", "4,3", "--out", w,
    ]);
    let names: Vec<String> = reloc_eval::read::read_poses(&world, None, None)
        .unwrap()
        .entries
        .iter()
        .map(|e| e.name.clone())
        .collect();
    assert_eq!(names.len(), 22);
    // Pose i: rotation about z by 10·i degrees, cam_from_world translation (i, 0, 1); names
    // written with `.jpg` where the world's are `.png`.
    let row = |i: usize, name: &str| {
        let half = (10.0 * i as f64).to_radians() / 2.0;
        format!(
            "{} {} 0 0 {} {i} 0 1 525.5\n",
            name.replace(".png", ".jpg"),
            half.cos(),
            half.sin()
        )
    };
    let good: String = names.iter().enumerate().map(|(i, n)| row(i, n)).collect();
    let file = dir.path().join("poses.txt");
    std::fs::write(&file, &good).unwrap();
    let f = file.to_str().unwrap();
    let vs = v.to_str().unwrap();
    reloc(&[
        "split", w, "--train", "0-15", "--test", "16-21", "--poses", f, "--out", vs,
    ]);
    let got = reloc_eval::read::read_poses(&v, None, None).unwrap();
    assert_eq!(got.entries.len(), 22);
    for e in &got.entries {
        let i = names.iter().position(|n| *n == e.name).unwrap();
        let (_, t) = e.pose.cam_from_world();
        assert!(
            (t - nalgebra::Vector3::new(i as f64, 0.0, 1.0)).norm() < 1e-9,
            "{}",
            e.name
        );
        let angle = e.pose.world_from_cam.angle().to_degrees();
        let want = (10.0 * i as f64).min(360.0 - 10.0 * i as f64);
        assert!((angle - want).abs() < 1e-6, "{i}: {angle}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(v.join("poses.json")).unwrap()).unwrap();
    assert_eq!(report["replaced"], 22);
    // Bad rows: an unknown name (line 23), a duplicate (line 24), a non-unit quaternion (line
    // 3, the third frame's row made 2x long).
    let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
    let third: Vec<&str> = lines[2].split_whitespace().collect();
    lines[2] = format!("{} 2 0 0 0 0 0 1", third[0]);
    lines.push("img_nowhere/none.png 1 0 0 0 0 0 0".into());
    lines.push(lines[0].clone());
    let bad = dir.path().join("bad.txt");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let b = bad.to_str().unwrap();
    let out = common::reloc_any(&[
        "split", w, "--train", "0-15", "--test", "16-21", "--poses", b, "--out", vs,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.txt") && err.contains("line"), "{err}");
    let out = common::reloc_any(&[
        "--skip-bad",
        "split",
        w,
        "--train",
        "0-15",
        "--test",
        "16-21",
        "--poses",
        b,
        "--out",
        vs,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(v.join("poses.json")).unwrap()).unwrap();
    let skipped: Vec<String> = report["skipped_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    assert_eq!(skipped.len(), 3, "{skipped:?}");
    assert!(
        skipped
            .iter()
            .any(|s| s.contains("line 3") && s.contains("quaternion")),
        "{skipped:?}"
    );
    assert!(
        skipped
            .iter()
            .any(|s| s.contains("line 23") && s.contains("no such frame")),
        "{skipped:?}"
    );
    assert!(
        skipped
            .iter()
            .any(|s| s.contains(":24") && s.contains("again")),
        "{skipped:?}"
    );
    // The frame whose row was bad has no pose: dropped from the view and listed.
    assert_eq!(report["frames_without_pose"].as_array().unwrap().len(), 1);
    assert_eq!(report["replaced"], 21);
}

/// The real redkitchen split with the SfM pseudo ground truth (`7scenes/pgt`): every one of the
/// 900 frames gets its pGT pose, whose centre differs from the D-SLAM pose of the dataset by
/// centimetres (not metres: the same world frame).
#[test]
fn split_of_redkitchen_with_the_sfm_pseudo_ground_truth() {
    let test = "split_of_redkitchen_with_the_sfm_pseudo_ground_truth";
    let (Some(scene), Some(pgt)) = (
        reloc_testdata::data("7scenes/redkitchen", test),
        reloc_testdata::data("7scenes/pgt/redkitchen_seq-01_sfm.txt", test),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (plain, with) = (dir.path().join("plain"), dir.path().join("sfm"));
    for (out, poses) in [(&plain, None), (&with, Some(pgt.to_str().unwrap()))] {
        let mut args = vec![
            "--seven-scenes",
            "kinect",
            "split",
            scene.to_str().unwrap(),
            "--train",
            "0-599",
            "--test",
            "700-999",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(p) = poses {
            args.extend(["--poses", p]);
        }
        reloc(&args);
    }
    let a = reloc_eval::read::read_poses(&plain, None, None).unwrap();
    let b = reloc_eval::read::read_poses(&with, None, None).unwrap();
    assert_eq!((a.entries.len(), b.entries.len()), (900, 900));
    let mut d: Vec<f64> = a
        .entries
        .iter()
        .zip(&b.entries)
        .map(|(x, y)| {
            assert_eq!(x.name, y.name);
            (x.pose.centre_world - y.pose.centre_world).norm()
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let median = d[d.len() / 2];
    assert!(
        median > 1e-3 && median < 0.3,
        "median centre difference {median} m"
    );
}
