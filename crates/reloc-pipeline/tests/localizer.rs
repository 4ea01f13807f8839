//! The map held in memory (`reloc_pipeline::localizer`): a query's answer is the same alone,
//! in a batch, from several threads at once, and as `reloc localize` (`localize::run`) writes
//! it, to 1e-9, with refinement; bad input is an error, not a panic.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

use reloc_pipeline::localize::{self, LocalizeOptions};
use reloc_pipeline::localizer::{Localizer, Query};
use reloc_pipeline::options::{Retrieval, WorldPreset};
use reloc_pipeline::refine::RefineRequest;
use reloc_pipeline::world::{self, WorldOptions};
use reloc_pipeline::Silent;

fn max_diff(a: &reloc_geometry::Pose, b: &reloc_geometry::Pose) -> f64 {
    (a.world_from_cam_matrix() - b.world_from_cam_matrix())
        .abs()
        .max()
}

#[test]
fn one_query_alone_in_a_batch_in_threads_and_from_the_cli_path_agree() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("world");
    world::generate(
        &WorldOptions {
            preset: WorldPreset::Street,
            seed: 0,
            size: Some((128, 72)),
            frames: Some((30, 20)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    let scene = reloc_data::open(&data).unwrap();
    let refine = RefineRequest {
        features: Some("orb".into()),
        ..Default::default()
    }
    .options(&scene, &data)
    .unwrap();
    let options = LocalizeOptions {
        retrieval: Retrieval::Histogram,
        refine: Some(refine),
        ..LocalizeOptions::default()
    };
    let (cli, _) = localize::run(
        &scene,
        &options,
        &dir.path().join("loc"),
        &burn::tensor::Device::flex(),
        &Silent,
    )
    .unwrap();
    let localizer = Localizer::new(
        scene.clone(),
        options,
        &burn::tensor::Device::flex(),
        &Silent,
    )
    .unwrap();
    let queries: Vec<Query> = scene
        .split(reloc_data::Split::Test)
        .map(|f| Query {
            name: f.name.clone(),
            rgb: reloc_data::load_rgb(&f.image_path).unwrap(),
            camera: f.camera,
        })
        .collect();
    // Reversed: a query's answer does not depend on its place in the batch.
    let reversed: Vec<Query> = queries.iter().rev().cloned().collect();
    let (batch, speed) = localizer.localize_many(&reversed, None, &Silent).unwrap();
    assert_eq!(speed.queries, queries.len());
    let refined = batch
        .iter()
        .filter(|a| a.localized.refine.as_ref().is_some_and(|r| r.refined))
        .count();
    assert!(refined > 0, "no query refined");
    let by_name: std::collections::HashMap<&str, &reloc_pipeline::localizer::Answer> = batch
        .iter()
        .map(|a| (a.localized.name.as_str(), a))
        .collect();
    for l in &cli {
        let a = by_name[l.name.as_str()];
        assert!(max_diff(&a.localized.pose, &l.pose) < 1e-9, "{}", l.name);
        assert_eq!(a.localized.nn, l.nn);
        assert_eq!(a.neighbours[0], l.nn);
    }
    // Alone, and from four threads sharing the localizer.
    std::thread::scope(|s| {
        for t in 0..4 {
            let (localizer, queries, by_name) = (&localizer, &queries, &by_name);
            s.spawn(move || {
                for q in queries.iter().skip(t).step_by(4) {
                    let one = localizer.localize(q).unwrap();
                    let b = by_name[q.name.as_str()];
                    assert!(max_diff(&one.localized.pose, &b.localized.pose) < 1e-9);
                }
            });
        }
    });
    // Given NN lists must fit the map and the queries.
    let err = localizer
        .localize_many(&queries[..2], Some(&[vec![0], vec![]]), &Silent)
        .unwrap_err()
        .to_string();
    assert!(err.contains("empty NN list"), "{err}");
    let err = localizer
        .localize_many(&queries[..2], Some(&[vec![0]]), &Silent)
        .unwrap_err()
        .to_string();
    assert!(err.contains("1 NN lists for 2 queries"), "{err}");
    let err = localizer
        .localize_many(&queries[..1], Some(&[vec![100_000]]), &Silent)
        .unwrap_err()
        .to_string();
    assert!(err.contains("beyond the map"), "{err}");
}

/// Issue 35: a `--depth` folder that lacks the map's frames (another map's `reloc depth`
/// output), for a model that reads the NN's depth: one error naming a frame, the folder and
/// `--depth`.
#[test]
fn a_depth_folder_without_a_map_frame_is_an_error_naming_it_and_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("world");
    world::generate(
        &WorldOptions {
            preset: WorldPreset::Street,
            seed: 3,
            size: Some((64, 36)),
            frames: Some((6, 2)),
            format: reloc_world::OutputFormat::Reloc,
            overwrite: false,
        },
        &data,
        &Silent,
    )
    .unwrap();
    let scene = reloc_data::open(&data).unwrap();
    let mut map: Vec<localize::MapImage> = scene
        .split(reloc_data::Split::Train)
        .map(|f| localize::MapImage {
            name: f.name.clone(),
            rgb: image::RgbImage::new(16, 9),
            pose: f.pose,
            depth: None,
        })
        .collect();
    let depth = dir.path().join("other-depth");
    std::fs::create_dir_all(&depth).unwrap();
    let set = reloc_data::depth_set::DepthSet::new(0.001, "simulate", "simulate");
    std::fs::write(
        depth.join(reloc_data::depth_set::MANIFEST),
        serde_json::to_string(&set).unwrap(),
    )
    .unwrap();
    let err = localize::attach_depth(&scene, reloc_data::Split::Train, &mut map, Some(&depth))
        .unwrap_err()
        .to_string();
    assert!(
        map.iter().any(|m| err.contains(&m.name))
            && err.contains(&depth.display().to_string())
            && err.contains("--depth"),
        "{err}"
    );
    // The dataset's own depth (no folder) is read instead.
    localize::attach_depth(&scene, reloc_data::Split::Train, &mut map, None).unwrap();
    assert!(map.iter().all(|m| m.depth.is_some()));
}
