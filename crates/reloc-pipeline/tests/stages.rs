//! The pipeline called as a library, stage by stage, on a tiny built-in world: typed options in,
//! typed results out, artefacts where the docs say.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use reloc_pipeline::check::{self, CheckOptions};
use reloc_pipeline::depth::{self, DepthOptions};
use reloc_pipeline::evaluate::{self, EvalOptions};
use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::options::{
    DenseSource, FrameSplit, Retrieval, SparseSource, ViewMode, WorldPreset,
};
use reloc_pipeline::synth::{self, SynthOptions};
use reloc_pipeline::world::{self, WorldOptions};
use reloc_pipeline::{analyze, Silent};

#[test]
fn stages_run_as_a_library() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("world");
    let w = world::generate(
        &WorldOptions {
            preset: WorldPreset::Street,
            seed: 3,
            size: Some((64, 36)),
            frames: Some((12, 10)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    assert!(w.train_frames > 0 && w.test_frames > 0);
    let scene = reloc_data::open(&data).unwrap();

    let (a, angles) = analyze::analyze_scene(&scene, 5.0, None).unwrap();
    assert_eq!(a.frames_train, w.train_frames);
    analyze::write(&dir.path().join("analysis"), &a, &angles).unwrap();
    assert!(dir.path().join("analysis/yaw_hist.png").is_file());

    let d = depth::run(
        &scene,
        &DepthOptions {
            sparse: SparseSource::Simulate,
            dense: DenseSource::Simulate,
            short_side: None,
            split: FrameSplit::Train,
            seed: 0,
            skip_bad: false,
        },
        &dir.path().join("depth"),
        &Silent,
    )
    .unwrap();
    assert_eq!(d.maps, w.train_frames);
    assert!(d.failures.is_empty());
    // Simulated sparse + prior against the exact rendered depth: a few percent.
    assert!(d.mean_median_rel_error < 0.1, "{}", d.mean_median_rel_error);

    let s = synth::write_views(
        &scene,
        &dir.path().join("depth"),
        &SynthOptions {
            mode: ViewMode::Out,
            per_image: 1,
            preset: None,
            seed: 0,
            skip_bad: false,
        },
        &dir.path().join("synth"),
        &Silent,
    )
    .unwrap();
    assert_eq!(s.views, w.train_frames);
    assert_eq!(s.preset, reloc_synth::ScenePreset::Outdoor);
    assert_eq!(
        reloc_data::open(&dir.path().join("synth"))
            .unwrap()
            .frames
            .len(),
        s.views
    );

    let c = check::check(
        &scene,
        &CheckOptions {
            k: vec![1],
            stride: 2,
            short_side: 0,
            splat_radius_px: 0,
        },
        None,
        &Silent,
    )
    .unwrap();
    assert!(c.results[0].pairs > 0);
    // Exact depth: the warp beats copying the source frame.
    assert!(c.results[0].warp_psnr_db > c.results[0].copy_psnr_db);

    let out = dir.path().join("loc");
    let (loc, speed) = localize::run(
        &scene,
        &LocalizeOptions {
            retrieval: Retrieval::Histogram,
            short_side: 36,
            ..LocalizeOptions::default()
        },
        &out,
        &burn::tensor::Device::flex(),
        &reloc_pipeline::Silent,
    )
    .unwrap();
    assert_eq!(loc.len(), w.test_frames);
    assert_eq!(speed.queries, w.test_frames);
    let report = evaluate::evaluate_files(
        &[("histogram".into(), out.join("predictions.json"))],
        &data,
        &EvalOptions::default(),
    )
    .unwrap();
    assert_eq!(report.methods[0].summary.count, w.test_frames);
    assert_eq!(report.methods[0].summary.failed, 0);
}
