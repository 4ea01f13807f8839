//! `reloc synth-check` on real 7-Scenes redkitchen: warping frame i into frame i+k with its own
//! depth must beat copying frame i at every k. A wrong pose convention or wrong intrinsics lose.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::process::Command;

#[test]
fn warp_beats_copy_on_redkitchen() {
    let Some(scene) = reloc_testdata::data("7scenes/redkitchen", "warp_beats_copy_on_redkitchen")
    else {
        return;
    };
    let out = Command::new(env!("CARGO_BIN_EXE_reloc"))
        .args([
            "synth-check",
            "--k",
            "5,10,20,40",
            "--stride",
            "40",
            "--short-side",
            "120",
            "--json",
        ])
        .arg(&scene)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for r in v["results"].as_array().unwrap() {
        let (w, c) = (
            r["warp_psnr_db"].as_f64().unwrap(),
            r["copy_psnr_db"].as_f64().unwrap(),
        );
        eprintln!(
            "k={} warp {w:.2} dB, copy {c:.2} dB, filled {:.2}",
            r["k"], r["filled_fraction"]
        );
        assert!(r["pairs"].as_u64().unwrap() >= 20);
        assert!(w > c + 2.0, "k={}: warp {w} vs copy {c}", r["k"]);
    }
}
