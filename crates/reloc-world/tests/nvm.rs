//! The Cambridge output's `reconstruction.nvm`: it reads with `reloc_data::nvm::read_nvm`, has
//! one camera per frame named as in the lists, its points reproject onto their measurements and
//! lie at the rendered depth, and the sparse depth made from it (as for a real Cambridge scene)
//! agrees with the depth files.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reloc_data::cambridge::{open_scene, read_list, CambridgeOptions};
use reloc_data::nvm::read_nvm;
use reloc_data::Split;
use reloc_depth::sparse::{depth_from_points, nvm_points_for_image};
use reloc_geometry::Vector2;
use reloc_world::write::{nvm_grid_step, NVM_GRID_POINTS_PER_FRAME};
use reloc_world::{
    generate, plan_frames, render_with_light, OutputFormat, Scene, WorldConfig, WriteOptions,
};

#[test]
fn grid_step_follows_the_image_size() {
    assert_eq!(nvm_grid_step(320, 180), 30);
    assert_eq!(nvm_grid_step(64, 36), 8);
    assert_eq!(nvm_grid_step(48, 32), 8);
    assert_eq!(nvm_grid_step(640, 480), 69);
    // About NVM_GRID_POINTS_PER_FRAME grid pixels at the default size.
    let step = nvm_grid_step(320, 180);
    let n = (320 - step / 2).div_ceil(step) * (180 - step / 2).div_ceil(step);
    assert_eq!(n, 66);
    assert!(n.abs_diff(NVM_GRID_POINTS_PER_FRAME) < 8);
}

#[test]
fn cambridge_reconstruction_nvm_matches_the_rendered_depth() {
    let cfg = WorldConfig::preset("street")
        .unwrap()
        .with_size(64, 36)
        .with_frames_per_sequence(3, 2)
        .with_seed(3);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("street-cam");
    let opts = WriteOptions {
        format: OutputFormat::Cambridge,
        overwrite: false,
    };
    generate(&cfg, &dir, &opts, &|_, _| {}).unwrap();
    let path = dir.join("reconstruction.nvm");
    let model = read_nvm(&path).unwrap();
    assert!(
        model.report.warnings.is_empty(),
        "{:?}",
        model.report.warnings
    );
    assert_eq!(model.report.non_unit_quaternions, 0);
    assert_eq!(model.fixed_calibration, None);

    // One camera per frame, train then test as planned, named exactly as in the lists.
    let cam = cfg.camera();
    let planned = plan_frames(&cfg);
    assert_eq!(model.cameras.len(), planned.len());
    let opts = CambridgeOptions::default();
    let train = read_list(&dir.join("dataset_train.txt"), Split::Train, &opts).unwrap();
    let test = read_list(&dir.join("dataset_test.txt"), Split::Test, &opts).unwrap();
    let listed: Vec<_> = train.entries.iter().chain(&test.entries).collect();
    assert_eq!(listed.len(), planned.len());
    for ((c, f), e) in model.cameras.iter().zip(&planned).zip(&listed) {
        assert_eq!(c.name, e.name);
        assert_eq!(c.name, format!("{}.png", f.name));
        assert_eq!(c.focal_px, cam.fx);
        assert_eq!(c.radial_distortion, 0.0);
        assert!((c.pose.centre_world - f.pose.centre_world).norm() < 1e-9);
        assert!(c.pose.world_from_cam.angle_to(&f.pose.world_from_cam) < 1e-9);
        // The list row (9 decimals) gives the same pose.
        assert!((c.pose.centre_world - e.pose.centre_world).norm() < 1e-6);
        assert!(c.pose.world_from_cam.angle_to(&e.pose.world_from_cam) < 1e-9);
    }

    // The depth files, through the reloc manifest (frames in plan order).
    let scene = reloc_data::open(&dir).unwrap();
    let depth: Vec<_> = scene
        .frames
        .iter()
        .map(|f| reloc_data::load_depth(f.depth.as_ref().unwrap()).unwrap())
        .collect();

    // Every point: one measurement in a training frame, reprojecting onto the measured pixel
    // (relative to the image centre = principal point) and lying at that pixel's depth.
    let mut features: Vec<Vec<u32>> = vec![Vec::new(); planned.len()];
    let (mut max_reproj_px, mut max_rel_depth) = (0.0f64, 0.0f64);
    for p in &model.points {
        assert_eq!(p.measurements.len(), 1);
        let m = p.measurements[0];
        assert_eq!(planned[m.image_index].split, Split::Train);
        let pose = &model.cameras[m.image_index].pose;
        let pc = pose.cam_from_world_point(&p.xyz);
        let px = cam.project(&pc).unwrap();
        let measured = Vector2::new(m.x + cam.cx, m.y + cam.cy);
        max_reproj_px = max_reproj_px.max((px - measured).norm());
        // Grid pixels are integer pixel centres.
        let (u, v) = (measured.x.round(), measured.y.round());
        assert!((measured.x - u).abs() < 1e-9 && (measured.y - v).abs() < 1e-9);
        let d = depth[m.image_index].get(u as u32, v as u32) as f64;
        assert!(d > 0.0, "point at a pixel without depth");
        max_rel_depth = max_rel_depth.max((pc.z - d).abs() / d);
        features[m.image_index].push(m.feature_index);
    }
    eprintln!(
        "reconstruction.nvm: {} cameras, {} points, {} bytes; max reprojection error {:.3e} px, \
         max relative depth error vs the depth PNG {:.3e}",
        model.cameras.len(),
        model.points.len(),
        std::fs::metadata(&path).unwrap().len(),
        max_reproj_px,
        max_rel_depth
    );
    assert!(max_reproj_px < 0.5, "{max_reproj_px}");
    assert!(max_rel_depth < 0.01, "{max_rel_depth}");
    // Feature indices are running numbers per frame; test frames observe nothing; every
    // training frame has points, at most one per grid pixel.
    let step = nvm_grid_step(cam.width, cam.height);
    let grid = (cam.width - step / 2).div_ceil(step) * (cam.height - step / 2).div_ceil(step);
    for (f, ids) in planned.iter().zip(&features) {
        match f.split {
            Split::Train => {
                assert!(!ids.is_empty() && ids.len() <= grid as usize, "{}", f.name);
                assert!(ids.iter().copied().eq(0..ids.len() as u32), "{}", f.name);
            }
            Split::Test => assert!(ids.is_empty(), "{}", f.name),
        }
    }

    // Sparse depth as for a real Cambridge scene: exact at the grid pixels, empty for queries.
    let world = Scene::build(&cfg);
    let mut max_rel_exact = 0.0f64;
    for (i, f) in planned.iter().enumerate() {
        let points = nvm_points_for_image(&model, i);
        assert_eq!(points.len(), features[i].len());
        let sparse = depth_from_points(&points, &cam, &model.cameras[i].pose);
        let valid = sparse.depth_m.iter().filter(|d| **d > 0.0).count();
        assert_eq!(valid, points.len(), "{}: one point per grid pixel", f.name);
        if points.is_empty() {
            continue;
        }
        let (_, exact) = render_with_light(&world, &cam, &f.pose, &f.light);
        for (k, s) in sparse.depth_m.iter().enumerate() {
            if *s > 0.0 {
                let (png, exact) = (depth[i].depth_m[k] as f64, exact.depth_m[k] as f64);
                assert!((*s as f64 - png).abs() / png < 0.01, "{}", f.name);
                max_rel_exact = max_rel_exact.max((*s as f64 - exact).abs() / exact);
            }
        }
    }
    eprintln!(
        "sparse depth from the NVM vs the rendered float depth: max relative {max_rel_exact:.3e}"
    );
    assert!(max_rel_exact < 1e-6, "{max_rel_exact}");

    // The Cambridge reader proper takes every image's focal length from the NVM.
    let cambridge = open_scene(&dir, &CambridgeOptions::default()).unwrap();
    assert!(!cambridge.report.default_intrinsics);
    assert!(
        cambridge.report.warnings.is_empty(),
        "{:?}",
        cambridge.report.warnings
    );
    assert_eq!(cambridge.frames.len(), planned.len());
    assert!(cambridge.frames.iter().all(|f| f.camera.fx == cam.fx));
    // The model was made at the stored image size (its measurements lie inside the images), so
    // the camera is the stored images' own: the world's camera exactly, not the 1920x1080
    // default of the original Cambridge frames.
    for f in &cambridge.frames {
        assert_eq!((f.camera.width, f.camera.height), (cam.width, cam.height));
        assert!((f.camera.cx - cam.cx).abs() < 1e-9 && (f.camera.cy - cam.cy).abs() < 1e-9);
    }
}
