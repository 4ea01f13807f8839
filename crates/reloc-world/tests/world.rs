//! Integration tests of the built-in worlds: exact depth, determinism, read-back through
//! reloc-data, the Street yaw bias, and that retrieval has something to work with.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::collections::BTreeMap;
use std::path::Path;

use reloc_data::{DepthMap, DepthPng, Split};
use reloc_geometry::{yaw_pitch_roll, PinholeCamera, Pose, Vector3};
use reloc_world::{
    generate, plan_frames, render_with_light, OutputFormat, PlannedFrame, Scene, WorldConfig,
    WriteOptions,
};

fn angle_diff_deg(a: f64, b: f64) -> f64 {
    ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs()
}

#[derive(Debug, Default)]
struct PairStats {
    projected: usize,
    agree: usize,
    occluded: usize,
    behind: usize,
    max_rel_err: f64,
    max_abs_err: f64,
}

/// Back-project pixels of A with A's depth, move them into B, project, and compare with B's depth
/// interpolated in inverse depth (exact for planar surfaces) where B's four neighbours lie on one
/// plane. A sample "agrees" when within `window` (relative) of B's surface; its error is then
/// recorded. B's surface nearer by more than the window = occluded; farther = "behind" (thin
/// objects between B's pixel rays, silhouettes).
#[allow(clippy::too_many_arguments)]
fn check_pair(
    cam: &PinholeCamera,
    a: &Pose,
    da: &DepthMap,
    b: &Pose,
    db: &DepthMap,
    window: f64,
    quantum_m: f64,
) -> PairStats {
    let mut s = PairStats::default();
    let (w, h) = (cam.width as usize, cam.height as usize);
    for v in (0..h).step_by(2) {
        for u in (0..w).step_by(2) {
            let d = da.depth_m[v * w + u] as f64;
            if d <= 0.0 {
                continue;
            }
            let pw = a.world_from_cam_point(&cam.unproject(u as f64, v as f64, d));
            let pb = b.cam_from_world_point(&pw);
            let Some(q) = cam.project(&pb) else { continue };
            if !(q.x >= 0.0 && q.y >= 0.0 && q.x < (w - 1) as f64 && q.y < (h - 1) as f64) {
                continue;
            }
            let (i, j) = (q.x.floor() as usize, q.y.floor() as usize);
            let (fx, fy) = (q.x - i as f64, q.y - j as f64);
            // The 4x4 block around the 2x2 cell must lie on one plane: 1/z affine in pixel
            // coordinates, i.e. all second differences vanish (this rejects depth edges).
            if i < 1 || j < 1 || i + 2 >= w || j + 2 >= h {
                continue;
            }
            let inv_at = |x: usize, y: usize| {
                let z = db.depth_m[y * w + x] as f64;
                if z > 0.0 {
                    1.0 / z
                } else {
                    f64::NAN
                }
            };
            let mut block = [[0.0; 4]; 4];
            for (dy, row) in block.iter_mut().enumerate() {
                for (dx, val) in row.iter_mut().enumerate() {
                    *val = inv_at(i + dx - 1, j + dy - 1);
                }
            }
            let scale = block[1][1];
            // Allowed second difference: rounding, plus the depth quantisation (d(1/z) = dz/z^2).
            let thr = 1e-5 * scale + 3.0 * quantum_m * scale * scale;
            let mut planar = scale.is_finite();
            for k in 0..4 {
                for m in 0..2 {
                    let row = block[k][m] - 2.0 * block[k][m + 1] + block[k][m + 2];
                    let col = block[m][k] - 2.0 * block[m + 1][k] + block[m + 2][k];
                    planar &= row.abs() < thr && col.abs() < thr;
                }
            }
            if !planar {
                continue;
            }
            let z = [
                db.depth_m[j * w + i] as f64,
                db.depth_m[j * w + i + 1] as f64,
                db.depth_m[(j + 1) * w + i] as f64,
                db.depth_m[(j + 1) * w + i + 1] as f64,
            ];
            let inv = z.map(|z| 1.0 / z);
            // On one plane, 1/z is affine in pixel coordinates.
            if (inv[0] + inv[3] - inv[1] - inv[2]).abs() > 1e-4 * inv[0] {
                continue;
            }
            s.projected += 1;
            let top = inv[0] + (inv[1] - inv[0]) * fx;
            let bot = inv[2] + (inv[3] - inv[2]) * fx;
            let zb = 1.0 / (top + (bot - top) * fy);
            let rel = (pb.z - zb) / pb.z;
            if rel > window {
                s.occluded += 1;
            } else if rel < -window {
                s.behind += 1;
            } else {
                s.agree += 1;
                s.max_rel_err = s.max_rel_err.max(rel.abs());
                s.max_abs_err = s.max_abs_err.max((pb.z - zb).abs());
            }
        }
    }
    s
}

fn frame<'a>(frames: &'a [PlannedFrame], name: &str) -> &'a PlannedFrame {
    frames.iter().find(|f| f.name == name).unwrap()
}

fn quantised(d: &DepthMap, scale: f64) -> DepthMap {
    let q = d.to_u16(scale);
    DepthMap {
        width: d.width,
        height: d.height,
        depth_m: q
            .as_raw()
            .iter()
            .map(|v| (*v as f64 * scale) as f32)
            .collect(),
    }
}

fn depth_pairs(preset: &str, w: u32, h: u32, pairs: &[(&str, &str)]) {
    let cfg = WorldConfig::preset(preset).unwrap().with_size(w, h);
    let scene = Scene::build(&cfg);
    let cam = cfg.camera();
    let frames = plan_frames(&cfg);
    for (na, nb) in pairs {
        let (fa, fb) = (frame(&frames, na), frame(&frames, nb));
        let (_, da) = render_with_light(&scene, &cam, &fa.pose, &fa.light);
        let (_, db) = render_with_light(&scene, &cam, &fb.pose, &fb.light);
        // Float depth: agreeing samples must match to 1e-6 relative (f32 storage gives ~1e-7);
        // the classification window is 1e4 times wider, so a real error could not hide in it.
        let s = check_pair(&cam, &fa.pose, &da, &fb.pose, &db, 1e-2, 0.0);
        eprintln!("{preset} {na} -> {nb} float: {s:?}");
        assert!(s.projected > 100, "{s:?}");
        assert!(s.agree as f64 > 0.6 * s.projected as f64, "{s:?}");
        assert!((s.behind as f64) < 0.03 * s.projected as f64, "{s:?}");
        assert!(s.max_rel_err < 1e-6, "{s:?}");
        // After the 16-bit PNG quantisation: error below 1.5 quantisation steps.
        let scale = cfg.depth_scale_m;
        let (qa, qb) = (quantised(&da, scale), quantised(&db, scale));
        let s = check_pair(&cam, &fa.pose, &qa, &fb.pose, &qb, 2e-2, scale);
        eprintln!("{preset} {na} -> {nb} png: {s:?}");
        assert!(s.agree as f64 > 0.6 * s.projected as f64, "{s:?}");
        assert!(s.max_abs_err < 1.5 * scale, "{s:?}");
    }
}

#[test]
fn street_depth_is_exact_across_views() {
    depth_pairs(
        "street",
        96,
        54,
        &[
            ("seq1/frame00100", "seq1/frame00101"),
            ("seq2/frame00200", "seq2/frame00202"),
            ("seq3/frame00050", "seq3/frame00054"),
            ("seq5/frame00150", "seq5/frame00151"),
        ],
    );
}

#[test]
fn room_depth_is_exact_across_views() {
    depth_pairs(
        "room",
        64,
        48,
        &[
            ("seq-01/frame-000100", "seq-01/frame-000104"),
            ("seq-05/frame-000050", "seq-05/frame-000053"),
        ],
    );
}

fn tiny(preset: &str) -> WorldConfig {
    WorldConfig::preset(preset)
        .unwrap()
        .with_size(48, 32)
        .with_frames_per_sequence(2, 2)
        .with_seed(7)
}

fn read_tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files() {
    let tmp = tempfile::tempdir().unwrap();
    for (preset, format) in [
        ("street", OutputFormat::Reloc),
        ("room", OutputFormat::Reloc),
        ("street", OutputFormat::Cambridge),
        ("room", OutputFormat::SevenScenes),
        ("room", OutputFormat::Kapture),
    ] {
        let cfg = tiny(preset);
        let opts = WriteOptions {
            format,
            overwrite: false,
        };
        let a = tmp.path().join(format!("{preset}-{format:?}-a"));
        let b = tmp.path().join(format!("{preset}-{format:?}-b"));
        generate(&cfg, &a, &opts, &|_, _| {}).unwrap();
        generate(&cfg, &b, &opts, &|_, _| {}).unwrap();
        let (ta, tb) = (read_tree(&a), read_tree(&b));
        assert!(ta.len() > 10, "{preset}: {} files", ta.len());
        assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
        for (k, v) in &ta {
            assert!(v == &tb[k], "{preset} {format:?}: {k} differs");
        }
        // A second generate into the same folder is refused without overwrite.
        assert!(generate(&cfg, &a, &opts, &|_, _| {}).is_err());
    }
    // Another seed changes the pictures.
    let a = tmp.path().join("s1");
    let b = tmp.path().join("s2");
    generate(&tiny("street"), &a, &WriteOptions::default(), &|_, _| {}).unwrap();
    generate(
        &tiny("street").with_seed(8),
        &b,
        &WriteOptions::default(),
        &|_, _| {},
    )
    .unwrap();
    let (ta, tb) = (read_tree(&a), read_tree(&b));
    let differing = ta
        .iter()
        .filter(|(k, v)| k.starts_with("images/") && tb[*k] != **v)
        .count();
    assert!(differing >= 10, "{differing}");
}

#[test]
fn generated_dataset_reads_back() {
    let tmp = tempfile::tempdir().unwrap();
    for preset in ["street", "room"] {
        let cfg = tiny(preset);
        let dir = tmp.path().join(preset);
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let sum = generate(&cfg, &dir, &WriteOptions::default(), &|done, total| {
            calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            assert!(done <= total);
        })
        .unwrap();
        let planned = plan_frames(&cfg);
        assert_eq!(calls.into_inner(), planned.len());
        assert_eq!(sum.train_frames + sum.test_frames, planned.len());
        for scene in [
            reloc_data::reloc_layout::read(&dir).unwrap(),
            reloc_data::open(&dir).unwrap(),
        ] {
            assert_eq!(scene.frames.len(), planned.len());
            assert_eq!(scene.name, preset);
            for (f, p) in scene.frames.iter().zip(&planned) {
                assert_eq!(f.name, p.name);
                assert_eq!(f.split, p.split);
                assert_eq!(f.camera, cfg.camera());
                let (m1, m2) = (
                    f.pose.world_from_cam_matrix(),
                    p.pose.world_from_cam_matrix(),
                );
                assert!((m1 - m2).amax() < 1e-9, "{}", f.name);
                let Some(reloc_data::DepthSource::Png16 { path, scale_m, .. }) = &f.depth else {
                    panic!("no depth");
                };
                assert_eq!(*scale_m, cfg.depth_scale_m);
                let d = reloc_data::load_depth_png(path, *scale_m, &[0]).unwrap();
                assert_eq!((d.width, d.height), (48, 32));
                let img = reloc_data::load_rgb(&f.image_path).unwrap();
                assert_eq!(img.dimensions(), (48, 32));
            }
        }
        let text = std::fs::read_to_string(dir.join("dataset.json")).unwrap();
        let m = reloc_data::reloc_layout::parse_manifest(&text, "dataset.json").unwrap();
        assert!(m.depth_exact);
        assert_eq!(m.up_world, Some([0.0, 0.0, 1.0]));
        let back: WorldConfig =
            serde_json::from_str(&std::fs::read_to_string(dir.join("world.json")).unwrap())
                .unwrap();
        assert_eq!(back, cfg);
    }
}

#[test]
fn cambridge_and_seven_scenes_files() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny("street");
    let dir = tmp.path().join("cam");
    let opts = WriteOptions {
        format: OutputFormat::Cambridge,
        overwrite: false,
    };
    generate(&cfg, &dir, &opts, &|_, _| {}).unwrap();
    let planned = plan_frames(&cfg);
    let text = std::fs::read_to_string(dir.join("dataset_train.txt")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "Visual Landmark Dataset V1");
    assert_eq!(
        lines[1],
        "ImageFile, Camera Position [X Y Z], Camera Orientation [W P Q R]"
    );
    assert_eq!(lines[2], "");
    let train: Vec<&PlannedFrame> = planned.iter().filter(|f| f.split == Split::Train).collect();
    assert_eq!(lines.len() - 3, train.len());
    for (line, f) in lines[3..].iter().zip(&train) {
        let parts: Vec<&str> = line.split(' ').collect();
        assert!(dir.join(parts[0]).exists(), "{}", parts[0]);
        let v: Vec<f64> = parts[1..].iter().map(|s| s.parse().unwrap()).collect();
        assert!((Vector3::new(v[0], v[1], v[2]) - f.pose.centre_world).norm() < 1e-6);
        let q = reloc_geometry::unit_quaternion_wxyz(v[3], v[4], v[5], v[6])
            .unwrap()
            .quaternion;
        // WPQR is cam_from_world: its inverse is world_from_cam.
        assert!(q.inverse().angle_to(&f.pose.world_from_cam) < 1e-9);
    }
    assert!(dir.join("dataset_test.txt").exists());
    assert!(reloc_data::open(&dir).is_ok());
    // The Cambridge list reader proper gives the same poses.
    let text = std::fs::read_to_string(dir.join("dataset_train.txt")).unwrap();
    let list = reloc_data::cambridge::parse_list(&text, "dataset_train.txt", Split::Train).unwrap();
    assert_eq!(list.entries.len(), train.len());
    for (e, f) in list.entries.iter().zip(&train) {
        assert!((e.pose.centre_world - f.pose.centre_world).norm() < 1e-6);
        assert!(e.pose.world_from_cam.angle_to(&f.pose.world_from_cam) < 1e-9);
    }

    let cfg = tiny("room");
    let dir = tmp.path().join("7s");
    let opts = WriteOptions {
        format: OutputFormat::SevenScenes,
        overwrite: false,
    };
    generate(&cfg, &dir, &opts, &|_, _| {}).unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("TrainSplit.txt")).unwrap(),
        "sequence1\r\nsequence2\r\nsequence3\r\nsequence4\r\n"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("TestSplit.txt")).unwrap(),
        "sequence5\r\nsequence6\r\n"
    );
    let pose_txt = std::fs::read_to_string(dir.join("seq-01/frame-000001.pose.txt")).unwrap();
    let vals: Vec<f64> = pose_txt
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    let m = reloc_geometry::Matrix4::from_row_slice(&vals);
    let (pose, _) = Pose::from_world_from_cam_matrix(&m).unwrap();
    let p = frame(&plan_frames(&cfg), "seq-01/frame-000001").pose;
    assert!((pose.centre_world - p.centre_world).norm() < 1e-9);
    assert!(pose.world_from_cam.angle_to(&p.world_from_cam) < 1e-9);
    let d = reloc_data::load_depth_png(&dir.join("seq-01/frame-000001.depth.png"), 0.001, &[0])
        .unwrap();
    assert!(d.valid_fraction() > 0.99, "{}", d.valid_fraction());
    assert!(dir.join("seq-01/frame-000001.color.png").exists());
    let scene = reloc_data::open(&dir).unwrap();
    assert_eq!(scene.frames.len(), 12);
    // The 7-Scenes reader proper gives the same poses and splits.
    let planned = plan_frames(&cfg);
    let s7 = reloc_data::sevenscenes::open_scene(&dir, &Default::default()).unwrap();
    assert_eq!(s7.frames.len(), planned.len());
    for f in &s7.frames {
        let p = planned
            .iter()
            .find(|p| f.image_path.ends_with(format!("{}.color.png", p.name)))
            .unwrap_or_else(|| panic!("{} not planned", f.name));
        assert_eq!(f.split, p.split);
        assert!((f.pose.centre_world - p.pose.centre_world).norm() < 1e-9);
        assert!(f.pose.world_from_cam.angle_to(&p.pose.world_from_cam) < 1e-9);
    }
    let k = std::fs::read_to_string(dir.join("camera-intrinsics.txt")).unwrap();
    let cam = reloc_data::sevenscenes::parse_intrinsics(&k, "K", 48, 32).unwrap();
    assert_eq!(cam, cfg.camera());
}

#[test]
fn street_training_yaws_have_four_modes_and_test_yaws_cover_the_circle() {
    let cfg = WorldConfig::preset("street").unwrap();
    let frames = plan_frames(&cfg);
    let up = Vector3::z();
    let yaw = |f: &PlannedFrame| yaw_pitch_roll(&f.pose.world_from_cam, &up).yaw_deg;
    let train: Vec<f64> = frames
        .iter()
        .filter(|f| f.split == Split::Train)
        .map(yaw)
        .collect();
    let test: Vec<f64> = frames
        .iter()
        .filter(|f| f.split == Split::Test)
        .map(yaw)
        .collect();
    assert_eq!(train.len(), 1600);
    assert_eq!(test.len(), 600);
    let mut counts = [0usize; 4];
    for &y in &train {
        let (k, d) = (0..4)
            .map(|k| (k, angle_diff_deg(y, k as f64 * 90.0)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(d < 20.0, "training yaw {y} is {d} deg from its mode");
        counts[k] += 1;
    }
    for c in counts {
        assert!(c >= 300, "{counts:?}");
    }
    // Nothing between the modes: no training yaw 30-60 deg away from all of them.
    assert!(train
        .iter()
        .all(|y| (0..4).any(|k| angle_diff_deg(*y, k as f64 * 90.0) < 25.0)));
    let far = test
        .iter()
        .filter(|t| train.iter().all(|y| angle_diff_deg(**t, *y) > 5.0))
        .count() as f64
        / test.len() as f64;
    assert!(far > 0.2, "fraction of test yaws far from training: {far}");
    let mut bins = [0usize; 36];
    for t in &test {
        bins[((t.rem_euclid(360.0)) / 10.0) as usize % 36] += 1;
    }
    assert!(bins.iter().all(|b| *b > 0), "{bins:?}");
    eprintln!("test yaws > 5 deg from every training yaw: {far:.2}");
}

#[test]
fn cameras_stand_in_free_space() {
    for preset in ["street", "room"] {
        let cfg = WorldConfig::preset(preset).unwrap();
        let scene = Scene::build(&cfg);
        for f in plan_frames(&cfg) {
            assert!(
                !scene.inside_any_box(&f.pose.centre_world),
                "{preset} {}",
                f.name
            );
        }
        // A few small renders: the room is closed, the street shows sky.
        let cfg = cfg.with_size(40, 30);
        let cam = cfg.camera();
        for f in plan_frames(&cfg).iter().step_by(97) {
            let (_, d) = render_with_light(&scene, &cam, &f.pose, &f.light);
            let v = d.valid_fraction();
            let near = d
                .depth_m
                .iter()
                .filter(|z| **z > 0.0)
                .fold(f32::INFINITY, |a, b| a.min(*b));
            if preset == "room" {
                assert!(v > 0.999, "{} {v}", f.name);
                assert!(near > 0.25, "{} nearest {near}", f.name);
            } else {
                assert!(v > 0.3, "{} {v}", f.name);
                assert!(near > 0.5, "{} nearest {near}", f.name);
            }
        }
    }
}

/// Tiny global descriptors (mean-free 16x9 thumbnails) retrieve training images from nearby
/// positions for test images that face a training direction (within 8°): the images carry place
/// information.
#[test]
fn thumbnails_retrieve_nearby_training_views() {
    let cfg = WorldConfig::preset("street")
        .unwrap()
        .with_size(64, 36)
        .with_frames_per_sequence(100, 150);
    let scene = Scene::build(&cfg);
    let cam = cfg.camera();
    let frames = plan_frames(&cfg);
    let desc = |f: &PlannedFrame| -> Vec<f32> {
        let (img, _) = render_with_light(&scene, &cam, &f.pose, &f.light);
        let small = image::imageops::resize(&img, 16, 9, image::imageops::FilterType::Triangle);
        let mut v: Vec<f32> = small.as_raw().iter().map(|x| *x as f32).collect();
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        v.iter_mut().for_each(|x| *x -= mean);
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
        v.iter_mut().for_each(|x| *x /= n);
        v
    };
    let train: Vec<(&PlannedFrame, Vec<f32>)> = frames
        .iter()
        .filter(|f| f.split == Split::Train)
        .map(|f| (f, desc(f)))
        .collect();
    let up = Vector3::z();
    let (mut ok, mut n, mut chance) = (0, 0, 0.0);
    for q in frames.iter().filter(|f| f.split == Split::Test) {
        let yaw = yaw_pitch_roll(&q.pose.world_from_cam, &up).yaw_deg;
        if (0..4).all(|k| angle_diff_deg(yaw, k as f64 * 90.0) > 8.0) {
            continue;
        }
        let d = desc(q);
        let best = train
            .iter()
            .map(|(f, t)| (f, t.iter().zip(&d).map(|(a, b)| a * b).sum::<f32>()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap()
            .0;
        n += 1;
        chance += train
            .iter()
            .filter(|(f, _)| (f.pose.centre_world - q.pose.centre_world).norm() < 15.0)
            .count() as f64
            / train.len() as f64;
        if (best.pose.centre_world - q.pose.centre_world).norm() < 15.0 {
            ok += 1;
        }
    }
    // Chance level: the fraction of training images within 15 m of the query (about 0.1).
    let chance = chance / n as f64;
    let rate = ok as f64 / n as f64;
    eprintln!("retrieval within 15 m: {ok}/{n} = {rate:.2}, chance {chance:.2}");
    assert!(n >= 30 && rate > 3.0 * chance, "{ok}/{n}, chance {chance}");
}

/// The projection renderer finds the same nearest surfaces as casting every ray through the BVH.
#[test]
fn projection_matches_ray_casting() {
    for (preset, w, h) in [("street", 80, 45), ("room", 64, 48)] {
        let cfg = WorldConfig::preset(preset).unwrap().with_size(w, h);
        let scene = Scene::build(&cfg);
        let cam = cfg.camera();
        let frames = plan_frames(&cfg);
        let (mut n, mut differ) = (0usize, 0usize);
        for f in frames.iter().step_by(151) {
            let (ia, da) = render_with_light(&scene, &cam, &f.pose, &f.light);
            let (ib, db) = reloc_world::render_ray_cast(&scene, &cam, &f.pose, &f.light);
            for (a, b) in da.depth_m.iter().zip(&db.depth_m) {
                n += 1;
                if (a - b).abs() > 1e-6 * a.max(*b) {
                    differ += 1;
                }
            }
            let pix_differ = ia
                .pixels()
                .zip(ib.pixels())
                .filter(|(p, q)| p.0.iter().zip(q.0.iter()).any(|(x, y)| x.abs_diff(*y) > 2))
                .count();
            assert!(
                pix_differ * 500 < ia.len() / 3,
                "{preset} {}: {pix_differ} colours differ",
                f.name
            );
        }
        eprintln!("{preset}: {differ} of {n} depths differ");
        // Only rays grazing an edge exactly may differ.
        assert!(differ * 2000 < n, "{preset}: {differ} of {n}");
    }
}

/// A world written as kapture (`mapping/` + `query/`) reads back, through reloc's kapture
/// reader, as the same frames as the reloc layout of the same world: centres to 1e-12 m and
/// rotations to 1e-5° (the resolution of the angle's arccos near zero), the same
/// intrinsics and pixels, and depth equal to the reloc layout's 1 mm PNG depth to within its
/// quantisation.
#[test]
fn a_world_written_as_kapture_reads_back_the_same() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny("room");
    let reloc_dir = tmp.path().join("reloc");
    let kapture_dir = tmp.path().join("kapture");
    generate(&cfg, &reloc_dir, &WriteOptions::default(), &|_, _| {}).unwrap();
    let opts = WriteOptions {
        format: OutputFormat::Kapture,
        overwrite: false,
    };
    generate(&cfg, &kapture_dir, &opts, &|_, _| {}).unwrap();
    let want = reloc_data::open(&reloc_dir).unwrap();
    let got = reloc_data::kapture::open_kapture(&kapture_dir, false).unwrap();
    assert_eq!(got.frames.len(), want.frames.len());
    assert_eq!(
        got.count(reloc_data::Split::Test),
        want.count(reloc_data::Split::Test)
    );
    for split in [reloc_data::Split::Train, reloc_data::Split::Test] {
        for (g, w) in got.split(split).zip(want.split(split)) {
            assert!(
                reloc_geometry::translation_error_m(&g.pose, &w.pose) < 1e-12
                    && reloc_geometry::rotation_error_deg(&g.pose, &w.pose) < 1e-5,
                "{} vs {}: {} m, {} deg",
                g.name,
                w.name,
                reloc_geometry::translation_error_m(&g.pose, &w.pose),
                reloc_geometry::rotation_error_deg(&g.pose, &w.pose)
            );
            assert_eq!(g.camera, w.camera);
            let gi = image::open(&g.image_path).unwrap().to_rgb8();
            let wi = image::open(&w.image_path).unwrap().to_rgb8();
            assert!(gi == wi, "{}: pixels differ", g.name);
            let gd = reloc_data::load_frame_depth(g).unwrap();
            let wd = reloc_data::load_frame_depth(w).unwrap();
            let worst = gd
                .depth_m
                .iter()
                .zip(&wd.depth_m)
                .filter(|(_, w)| **w > 0.0)
                .map(|(g, w)| (g - w).abs())
                .fold(0.0f32, f32::max);
            assert!(worst <= 0.0006, "{}: depth off by {worst} m", g.name);
        }
    }
}
