//! `reloc analyze` on the real Cambridge pose lists must show the paper's claim (Sec. 3.1,
//! Fig. 2): Street's training yaw has four modes roughly 90° apart and about a fifth of its test
//! yaws have no training yaw within 5°; Kings' training yaw is one broad band covering its test
//! set.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::PathBuf;
use std::process::Command;

fn data_dir() -> Option<PathBuf> {
    reloc_testdata::data("", module_path!())
}

fn analyze(dataset: &std::path::Path, out: &std::path::Path) -> serde_json::Value {
    let output = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .arg("analyze")
        .arg(dataset)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

fn wrap(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

#[test]
fn street_has_four_modes_and_uncovered_test_yaws() {
    let Some(data) = data_dir() else { return };
    let out = tempfile::tempdir().unwrap();
    let a = analyze(&data.join("cambridge/Street"), out.path());
    eprintln!(
        "{}",
        serde_json::to_string_pretty(&a["train_yaw_modes_deg"]).unwrap()
    );
    let modes: Vec<f64> = a["train_yaw_modes_deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(modes.len(), 4, "modes {modes:?}");
    // Sorted modes: consecutive gaps (cyclic) roughly 90 deg.
    for i in 0..4 {
        let gap = wrap(modes[(i + 1) % 4] - modes[i]).rem_euclid(360.0);
        assert!((55.0..125.0).contains(&gap), "gap {gap} in {modes:?}");
    }
    let u = a["test_yaw_uncovered_fraction"].as_f64().unwrap();
    assert!((0.12..0.3).contains(&u), "uncovered {u}");
    assert_eq!(a["frames_train"], 3015);
    assert_eq!(a["frames_test"], 2923);
    let up = a["up_world"].as_array().unwrap();
    assert!(up[2].as_f64().unwrap() > 0.97);
    for f in [
        "yaw_hist.png",
        "pitch_hist.png",
        "roll_hist.png",
        "trajectory.png",
        "analysis.json",
    ] {
        assert!(out.path().join(f).metadata().unwrap().len() > 1000, "{f}");
    }
}

#[test]
fn kings_is_one_broad_band_covering_the_test_set() {
    let Some(data) = data_dir() else { return };
    let out = tempfile::tempdir().unwrap();
    let a = analyze(&data.join("cambridge/KingsCollege"), out.path());
    let u = a["test_yaw_uncovered_fraction"].as_f64().unwrap();
    assert!(u < 0.02, "uncovered {u}");
    // One band: the occupied 10-degree bins of the training yaw form a single contiguous arc.
    let h: Vec<u64> = a["train"]["yaw_hist_10deg"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let total: u64 = h.iter().sum();
    let occupied: Vec<bool> = h.iter().map(|c| *c as f64 > 0.005 * total as f64).collect();
    let runs = (0..occupied.len())
        .filter(|&i| occupied[i] && !occupied[(i + occupied.len() - 1) % occupied.len()])
        .count();
    assert_eq!(runs, 1, "histogram {h:?}");
}
