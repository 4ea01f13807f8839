//! `reloc localize --refine pnp --refine-points colmap:DIR` on the real COLMAP model in
//! `../shared/data` (kapture's `maupertuis`: 4 images of a facade): each image in turn is the
//! query, the other three the map, and its pose is solved from the SfM points the map images
//! observe (no depth at all). The answer must agree with COLMAP's own pose of the query: within
//! a quarter of the distance to the nearest map camera (1.8 to 6 model units here; measured
//! 0.02 to 0.38) and 2° (measured 0.13° to 1.33°, ORB on these 17 KB 1919x1079 JPEGs).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use common::reloc;

#[test]
fn each_maupertuis_image_is_found_from_the_other_three_by_their_sfm_points() {
    let Some(data) = reloc_testdata::data("colmap/maupertuis", "refine_points maupertuis") else {
        return;
    };
    let model = data.join("reconstruction");
    let dir = tempfile::tempdir().unwrap();
    let mut worst = (0.0f64, 0.0f64);
    for query in 0..4 {
        let train: Vec<String> = (0..4)
            .filter(|&i| i != query)
            .map(|i| format!("{i}-{i}"))
            .collect();
        let view = dir.path().join(format!("view{query}"));
        reloc(&[
            "split",
            model.to_str().unwrap(),
            "--train",
            &train.join(","),
            "--test",
            &format!("{query}-{query}"),
            "--out",
            view.to_str().unwrap(),
        ]);
        let out = dir.path().join(format!("loc{query}"));
        let o = reloc(&[
            "localize",
            "--dataset",
            view.to_str().unwrap(),
            "--retrieval",
            "histogram",
            "--refine",
            "pnp",
            "--refine-points",
            &format!("colmap:{}", model.display()),
            "--refine-top-k",
            "3",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("1 refined"), "query {query}: {err}");
        let eval = dir.path().join(format!("eval{query}"));
        reloc(&[
            "eval",
            "--pred",
            out.join("predictions.json").to_str().unwrap(),
            "--gt",
            view.to_str().unwrap(),
            "--out",
            eval.to_str().unwrap(),
        ]);
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(eval.join("results.json")).unwrap())
                .unwrap();
        let s = &r["methods"][0]["summary"];
        let t = s["median_translation_m"].as_f64().unwrap();
        let q = s["median_rotation_deg"].as_f64().unwrap();
        // The nearest map camera: what retrieval alone could give at best.
        let scene = reloc_data::open(&view).unwrap();
        let centre = |split| {
            scene
                .split(split)
                .map(|f| f.pose.centre_world)
                .collect::<Vec<_>>()
        };
        let q_centre = centre(reloc_data::Split::Test)[0];
        let nearest = centre(reloc_data::Split::Train)
            .iter()
            .map(|c| (c - q_centre).norm())
            .fold(f64::INFINITY, f64::min);
        println!(
            "query {query}: {t:.3} / {q:.2} deg (model units; nearest map camera {nearest:.2})"
        );
        assert!(
            t < 0.25 * nearest && q < 2.0,
            "query {query}: {t} / {q} deg, nearest map camera {nearest}"
        );
        worst = (worst.0.max(t / nearest), worst.1.max(q));
    }
    println!(
        "worst: {:.3} of the nearest map camera's distance, {:.2} deg",
        worst.0, worst.1
    );
}
