//! The geometric refinement (`reloc localize --refine pnp`) on a built-in world with known
//! poses (the room): with the exact rendered depth it recovers the test poses to centimetres; a map
//! without depth is an error that says what to pass; predictions say `refined` or `fallback`.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::options::{Retrieval, WorldPreset};
use reloc_pipeline::refine::{MapDepth, RefineOptions};
use reloc_pipeline::world::{self, WorldOptions};
use reloc_pipeline::Silent;
use reloc_refine::{Detector, RefineConfig};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The built-in room (seed 5, 320x240, 120 map and 16 test frames) written into `dir/world`.
fn room(dir: &std::path::Path) -> reloc_data::Scene {
    let data = dir.join("world");
    world::generate(
        &WorldOptions {
            preset: WorldPreset::Room,
            seed: 5,
            size: Some((320, 240)),
            frames: Some((120, 16)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    reloc_data::open(&data).unwrap()
}

#[test]
fn refinement_recovers_world_poses_with_exact_depth() {
    let dir = tempfile::tempdir().unwrap();
    let scene = room(dir.path());
    let truth: std::collections::HashMap<String, reloc_geometry::Pose> = scene
        .split(reloc_data::Split::Test)
        .map(|f| (f.name.clone(), f.pose))
        .collect();
    // XFeat's and LighterGlue's weights: `$RELOC_WEIGHTS` (default ../shared/weights);
    // required under CI.
    let mut detectors = vec![(Detector::Sift, None), (Detector::Orb, None)];
    for (d, file) in [
        (Detector::Xfeat, "xfeat.pt"),
        (Detector::XfeatLighterglue, "xfeat-lighterglue.pt"),
    ] {
        if let Some(w) = reloc_testdata::weights(file, "refine learned-features case") {
            detectors.push((d, Some(w)));
        }
    }
    for (detector, weights) in detectors {
        let out = dir.path().join(format!("loc-{detector:?}"));
        let (loc, speed) = localize::run(
            &scene,
            &LocalizeOptions {
                // The oracle NN: the test is of the refinement, not of retrieval.
                retrieval: Retrieval::Oracle,
                short_side: 90,
                refine: Some(RefineOptions {
                    weights,
                    ..RefineOptions::new(
                        RefineConfig {
                            detector,
                            // The precision of rounds 1 and 2. The retry from the row's pose
                            // (round 3, `a_fallback_is_retried_from_the_rows_own_pose`) refines
                            // harder queries too (an oracle NN facing another part of the room):
                            // with it SIFT's median rotation over the refined queries was 0.61°.
                            retry_from_pose: false,
                            ..RefineConfig::indoor_orb()
                        },
                        MapDepth::Dataset,
                    )
                }),
                ..LocalizeOptions::default()
            },
            &out,
            &burn::tensor::Device::flex(),
            &Silent,
        )
        .unwrap();
        let timing = speed.refine.clone().unwrap();
        assert_eq!(timing.queries, loc.len());
        assert_eq!(timing.refined + timing.fallback, loc.len());
        let refined: Vec<&localize::Localized> = loc
            .iter()
            .filter(|l| l.refine.as_ref().unwrap().refined)
            .collect();
        // The oracle NN of a query may face another part of the room: a third refined at least.
        assert!(
            refined.len() * 3 >= loc.len(),
            "{detector:?}: {} of {} refined",
            refined.len(),
            loc.len()
        );
        // Exact depth, rendered images: the refined poses to a few centimetres (the renderer's
        // anti-aliasing and the 16-bit depth quantisation are the noise).
        let t: Vec<f64> = refined
            .iter()
            .map(|l| reloc_geometry::translation_error_m(&l.pose, &truth[&l.name]))
            .collect();
        let r: Vec<f64> = refined
            .iter()
            .map(|l| reloc_geometry::rotation_error_deg(&l.pose, &truth[&l.name]))
            .collect();
        // ORB's keypoints are located less precisely (pyramid levels, no sub-pixel step).
        // XFeat's keypoints are whole pixels of the full-resolution score map.
        let (max_m, max_deg) = match detector {
            // SIFT's median rotation is at 0.50° (0.5016° with the RANSAC seeded from each
            // query's features): the bound is the noise's, not a tuning target.
            Detector::Sift => (0.05, 0.6),
            Detector::Orb | Detector::Xfeat | Detector::XfeatLighterglue => (0.08, 1.5),
        };
        assert!(
            median(t.clone()) < max_m && median(r.clone()) < max_deg,
            "{detector:?}: median {} m {} deg",
            median(t),
            median(r)
        );
        // Every prediction says what happened to it.
        let text = std::fs::read_to_string(out.join("predictions.json")).unwrap();
        let file: serde_json::Value = serde_json::from_str(&text).unwrap();
        for p in file["predictions"].as_array().unwrap() {
            let status = p["refine"]["status"].as_str().unwrap();
            assert!(status == "refined" || status == "fallback", "{status}");
            if status == "fallback" {
                assert!(p["refine"]["reason"].is_string());
            }
        }
        // `reloc eval` still reads them.
        let set = reloc_eval::read::read_poses(&out.join("predictions.json"), None, None).unwrap();
        assert_eq!(set.entries.len(), loc.len());
    }
}

#[test]
fn a_map_without_depth_is_an_error_that_says_what_to_pass() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("world");
    world::generate(
        &WorldOptions {
            preset: WorldPreset::Street,
            seed: 2,
            size: Some((96, 64)),
            frames: Some((8, 4)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    // The same dataset without its depth images (a photo collection with poses).
    let manifest = data.join("dataset.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    for f in v["frames"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("depth");
    }
    std::fs::write(&manifest, serde_json::to_string(&v).unwrap()).unwrap();
    let scene = reloc_data::open(&data).unwrap();
    let err = reloc_pipeline::refine::default_map_depth(&scene, &data)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--refine-depth"), "{err}");
    let err = localize::run(
        &scene,
        &LocalizeOptions {
            retrieval: Retrieval::Histogram,
            short_side: 36,
            refine: Some(RefineOptions::new(
                RefineConfig::default(),
                MapDepth::Dataset,
            )),
            ..LocalizeOptions::default()
        },
        &dir.path().join("loc"),
        &burn::tensor::Device::flex(),
        &Silent,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("has no depth") && err.contains("--refine-depth"),
        "{err}"
    );
}

/// Issue 35: a query whose retrieved map images show nothing of it (here: the map images facing
/// most away from it) falls back in rounds 1 and 2; the retry from the row's own pose (a
/// "regressed" pose 10 cm off the truth) matches the map images nearest that pose and refines.
/// A query refined before the retry is never touched, and without `retry_from_pose` the answers
/// are the solve's.
#[test]
fn a_fallback_is_retried_from_the_rows_own_pose() {
    let dir = tempfile::tempdir().unwrap();
    let scene = room(dir.path());
    let map: Vec<reloc_geometry::Pose> = scene
        .split(reloc_data::Split::Train)
        .map(|f| f.pose)
        .collect();
    let test: Vec<&reloc_data::Frame> = scene.split(reloc_data::Split::Test).collect();
    // The first half of the queries get the map images facing most away from them; the second
    // half their true nearest (by pose), so that some are refined before the retry.
    let lists: Vec<Vec<usize>> = test
        .iter()
        .enumerate()
        .map(|(i, f)| {
            if i < test.len() / 2 {
                let mut by_rot: Vec<(f64, usize)> = map
                    .iter()
                    .enumerate()
                    .map(|(j, p)| (reloc_geometry::rotation_error_deg(p, &f.pose), j))
                    .collect();
                by_rot.sort_by(|a, b| b.0.total_cmp(&a.0));
                by_rot.iter().take(3).map(|x| x.1).collect()
            } else {
                reloc_refine::pose_neighbours(&f.pose, &map, 3, 30.0)
            }
        })
        .collect();
    let start: Vec<localize::Localized> = test
        .iter()
        .map(|f| {
            let mut pose = f.pose;
            pose.centre_world.x += 0.1;
            localize::Localized {
                name: f.name.clone(),
                nn: String::new(),
                pose,
                refine: None,
            }
        })
        .collect();
    let config = RefineConfig::indoor_orb();
    let refiner = reloc_pipeline::refine::Refiner::new(
        &scene,
        RefineOptions::new(config.clone(), MapDepth::Dataset),
        &Silent,
    )
    .unwrap();
    let mut solved = start.clone();
    let solve_timing = refiner.solve(&scene, &lists, &mut solved, &Silent).unwrap();
    let refined = |l: &localize::Localized| l.refine.as_ref().unwrap().refined;
    let opposite_refined = solved[..test.len() / 2]
        .iter()
        .filter(|l| refined(l))
        .count();
    assert_eq!(
        opposite_refined, 0,
        "a query refined from map images facing away"
    );
    let before: Vec<bool> = solved.iter().map(refined).collect();
    assert!(
        before[test.len() / 2..].iter().filter(|&&r| r).count() >= 2,
        "the near half refined: {before:?}"
    );
    let mut retried = solved.clone();
    let mut timing = solve_timing.clone();
    refiner
        .retry(&scene, &mut retried, &mut timing, &Silent)
        .unwrap();
    assert_eq!(timing.retried, solve_timing.fallback);
    assert_eq!(timing.refined, solve_timing.refined + timing.retry_refined);
    assert_eq!(timing.refined + timing.fallback, test.len());
    // The retry refines half of the first half at least, to centimetres (exact depth).
    let retry_ok: Vec<&localize::Localized> = retried[..test.len() / 2]
        .iter()
        .filter(|l| refined(l))
        .collect();
    assert!(
        retry_ok.len() * 2 >= test.len() / 2,
        "{} of {} refined from their own pose",
        retry_ok.len(),
        test.len() / 2
    );
    let errors_m: Vec<f64> = retry_ok
        .iter()
        .map(|l| {
            let truth = &test.iter().find(|f| f.name == l.name).unwrap().pose;
            reloc_geometry::translation_error_m(&l.pose, truth)
        })
        .collect();
    // ORB's bound in the test above (its keypoints are located less precisely).
    assert!(median(errors_m.clone()) < 0.08, "{errors_m:?}");
    // Refined before: untouched (the same pose to the bit); fallen back: the row's pose.
    for ((s, r), (b, st)) in solved.iter().zip(&retried).zip(before.iter().zip(&start)) {
        if *b {
            assert_eq!(s.pose, r.pose, "{}", s.name);
        } else if !refined(r) {
            assert_eq!(r.pose, st.pose, "{}", r.name);
            assert!(r
                .refine
                .as_ref()
                .unwrap()
                .reason
                .as_deref()
                .unwrap()
                .contains("own pose"));
        }
    }
    // A row whose own pose is wrong (turned 180 degrees about the vertical) but whose NN is the
    // map image nearest the truth: refined from the NN's pose.
    let turned: Vec<localize::Localized> = solved
        .iter()
        .zip(&test)
        .map(|(l, f)| {
            let mut l = l.clone();
            if !refined(&l) {
                l.pose.world_from_cam = nalgebra::UnitQuaternion::from_axis_angle(
                    &nalgebra::Vector3::z_axis(),
                    std::f64::consts::PI,
                ) * f.pose.world_from_cam;
                let near = reloc_refine::pose_neighbours(&f.pose, &map, 1, 30.0)[0];
                l.nn = scene
                    .split(reloc_data::Split::Train)
                    .nth(near)
                    .unwrap()
                    .name
                    .clone();
            }
            l
        })
        .collect();
    let mut from_nn = turned.clone();
    let mut t = solve_timing.clone();
    refiner
        .retry(&scene, &mut from_nn, &mut t, &Silent)
        .unwrap();
    assert!(
        t.retry_refined * 2 >= test.len() / 2,
        "{} refined from their NN's pose",
        t.retry_refined
    );
    // Map features kept across depths: the same answers after `set_depth` as a fresh pass.
    let mut keeping = reloc_pipeline::refine::Refiner::new(
        &scene,
        RefineOptions::new(config.clone(), MapDepth::Dataset),
        &Silent,
    )
    .unwrap();
    keeping.keep_map_features();
    let mut fresh = start.clone();
    refiner.refine(&scene, &lists, &mut fresh, &Silent).unwrap();
    for pass in 0..2 {
        keeping.set_depth(MapDepth::Dataset).unwrap();
        let mut again = start.clone();
        keeping.refine(&scene, &lists, &mut again, &Silent).unwrap();
        for (a, f) in again.iter().zip(&fresh) {
            assert_eq!(a.pose, f.pose, "pass {pass}: {}", a.name);
        }
    }
    // Off: `refine` is the solve.
    let off = reloc_pipeline::refine::Refiner::new(
        &scene,
        RefineOptions::new(
            RefineConfig {
                retry_from_pose: false,
                ..config
            },
            MapDepth::Dataset,
        ),
        &Silent,
    )
    .unwrap();
    let mut plain = start.clone();
    let t = off.refine(&scene, &lists, &mut plain, &Silent).unwrap();
    assert_eq!((t.retried, t.refined), (0, solve_timing.refined));
    for (p, s) in plain.iter().zip(&solved) {
        assert_eq!(p.pose, s.pose, "{}", p.name);
    }
}
