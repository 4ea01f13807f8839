//! Integration tests on the real files in `$RELOC_DATA` (default `../shared/data`): every
//! Cambridge pose list and every 7-Scenes file. Skips with a message when the data is absent.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::PathBuf;

use reloc_data::{cambridge, sevenscenes, Split};

fn data_dir() -> Option<PathBuf> {
    reloc_testdata::data("", module_path!())
}

const SCENES: [(&str, usize, usize); 6] = [
    ("KingsCollege", 1220, 343),
    ("OldHospital", 895, 182),
    ("ShopFacade", 231, 103),
    ("StMarysChurch", 1487, 530),
    ("Street", 3015, 2923),
    ("GreatCourt", 1532, 760),
];

#[test]
fn every_cambridge_list_loads_with_quirks_reported() {
    let Some(data) = data_dir() else { return };
    for (scene, n_train, n_test) in SCENES {
        let dir = data.join("cambridge").join(scene);
        let s = reloc_data::open(&dir).unwrap_or_else(|e| panic!("{scene}: {e}"));
        let train = s.count(Split::Train);
        let test = s.count(Split::Test);
        eprintln!(
            "{scene}: {train} train, {test} test, {} non-unit quaternions, {} skipped",
            s.report.non_unit_quaternions, s.report.skipped
        );
        match scene {
            // One corrupt training row excluded, named by its line.
            "GreatCourt" => {
                assert_eq!((train, test), (n_train - 1, n_test));
                assert_eq!(s.report.skipped, 1);
                assert!(s
                    .report
                    .warnings
                    .iter()
                    .any(|w| w.contains("dataset_train.txt:1470")
                        && w.contains("seq5/frame00297.png")));
            }
            _ => {
                assert_eq!((train, test), (n_train, n_test), "{scene}");
                assert_eq!(s.report.skipped, 0);
            }
        }
        if scene == "Street" {
            assert_eq!(s.report.non_unit_quaternions, 12, "7 train + 5 test");
            assert!(s
                .frames
                .iter()
                .any(|f| f.name.starts_with("img_east/image_east_")));
        }
        if scene == "StMarysChurch" {
            // Norms 1.0104, 1.0420, 1.0429 (train) and 1.0453 (test): the data README's "3 up to
            // about 1.045" are the three above 1.04; our count threshold is 1e-2.
            assert_eq!(s.report.non_unit_quaternions, 4);
        }
        assert!(s.report.default_intrinsics);
        for f in &s.frames {
            assert!(f
                .pose
                .centre_world
                .iter()
                .all(|v| v.is_finite() && v.abs() < 1e4));
        }
    }
}

#[test]
fn cambridge_up_vectors_match_the_scenes() {
    let Some(data) = data_dir() else { return };
    // Expected up axes (README of the data + the issue): +Z for Kings/Street/Shop/GreatCourt, -Y
    // for StMary's, OldHospital ~23 deg off +Y.
    for (scene, expect, tol_deg) in [
        ("KingsCollege", [0.0, 0.0, 1.0], 15.0),
        ("Street", [0.0, 0.0, 1.0], 15.0),
        ("ShopFacade", [0.0, 0.0, 1.0], 15.0),
        ("GreatCourt", [0.0, 0.0, 1.0], 15.0),
        ("StMarysChurch", [0.0, -1.0, 0.0], 15.0),
    ] {
        let s = reloc_data::open(&data.join("cambridge").join(scene)).unwrap();
        let poses: Vec<_> = s.frames.iter().map(|f| f.pose).collect();
        let up = reloc_geometry::estimate_up(&poses).unwrap().up_world;
        let e = nalgebra::Vector3::from(expect);
        let ang = up.dot(&e).clamp(-1.0, 1.0).acos().to_degrees();
        eprintln!("{scene}: up {up:?}, {ang:.1} deg from {expect:?}");
        assert!(
            ang < tol_deg,
            "{scene}: up {up:?} is {ang:.1} deg from {expect:?}"
        );
    }
    let s = reloc_data::open(&data.join("cambridge/OldHospital")).unwrap();
    let poses: Vec<_> = s.frames.iter().map(|f| f.pose).collect();
    let up = reloc_geometry::estimate_up(&poses).unwrap().up_world;
    let off_y = up.y.abs().clamp(-1.0, 1.0).acos().to_degrees();
    eprintln!("OldHospital: up {up:?}, {off_y:.1} deg off the Y axis");
    assert!((10.0..40.0).contains(&off_y), "OldHospital up {up:?}");
}

#[test]
fn seven_scenes_redkitchen_loads_all_frames() {
    let Some(data) = data_dir() else { return };
    let opts = sevenscenes::SevenScenesOptions {
        splits_dir: Some(data.join("7scenes/splits/redkitchen")),
        ..Default::default()
    };
    let s = sevenscenes::open_scene(&data.join("7scenes/redkitchen"), &opts).unwrap();
    assert_eq!(s.frames.len(), 1000);
    // Official split: redkitchen sequence 1 is a training sequence.
    assert_eq!(s.count(Split::Train), 1000);
    let f = &s.frames[0];
    assert_eq!(f.name, "seq-01/frame-000000.color.jpg");
    assert!(f.image_path.is_file());
    assert_eq!(
        (f.camera.fx, f.camera.cx, f.camera.cy),
        (585.0, 320.0, 240.0)
    );
    // frame-000000.pose.txt, translation column.
    let c = f.pose.centre_world;
    assert!((c - nalgebra::Vector3::new(-0.3404563, 0.01646982, 0.2965692)).norm() < 1e-6);
    let img = reloc_data::load_rgb(&f.image_path).unwrap();
    assert_eq!(img.dimensions(), (640, 480));
    let Some(reloc_data::DepthSource::Png16 {
        path,
        scale_m,
        invalid,
        registered,
        registration,
    }) = &f.depth
    else {
        panic!("no depth")
    };
    assert!(!registered && registration.is_none());
    let d = reloc_data::load_depth_png(path, *scale_m, invalid).unwrap();
    assert_eq!((d.width, d.height), (640, 480));
    let valid: Vec<f32> = d.depth_m.iter().copied().filter(|v| *v > 0.0).collect();
    assert!(d.valid_fraction() > 0.5, "valid {}", d.valid_fraction());
    // A kitchen seen from a hand-held camera: depths between 0.3 and 8 m.
    assert!(valid.iter().all(|v| (0.3..8.0).contains(v)));
    // Open through the generic entry point too (no split files beside the scene: all train).
    let g = reloc_data::open(&data.join("7scenes/redkitchen")).unwrap();
    assert_eq!(g.frames.len(), 1000);
}

/// The Kinect calibration option: colour f = 525 and the depth re-projected into the colour
/// camera on loading. The registered map differs from the raw one (parallax + focal change) but
/// covers the same depth range and most of the image.
#[test]
fn seven_scenes_kinect_registration_on_redkitchen() {
    let Some(data) = data_dir() else { return };
    let s = sevenscenes::open_scene(
        &data.join("7scenes/redkitchen"),
        &sevenscenes::SevenScenesOptions::kinect(),
    )
    .unwrap();
    let f = &s.frames[0];
    assert_eq!((f.camera.fx, f.camera.fy), (525.0, 525.0));
    let Some(
        src @ reloc_data::DepthSource::Png16 {
            path, registered, ..
        },
    ) = &f.depth
    else {
        panic!("no depth")
    };
    assert!(registered);
    let raw = reloc_data::load_depth_png(path, 0.001, &[0, 65535]).unwrap();
    let reg = reloc_data::load_depth(src).unwrap();
    assert_eq!((reg.width, reg.height), (640, 480));
    // f 585 -> 525 shrinks the footprint: the border of the colour image gets no depth, so the
    // registered map covers a bit less, but still most of the image.
    eprintln!(
        "frame 0: raw valid {:.3}, registered valid {:.3}",
        raw.valid_fraction(),
        reg.valid_fraction()
    );
    assert!(reg.valid_fraction() > 0.5 && reg.valid_fraction() < raw.valid_fraction());
    let range = |d: &reloc_data::DepthMap| {
        let v: Vec<f32> = d.depth_m.iter().copied().filter(|v| *v > 0.0).collect();
        (
            v.iter().copied().fold(f32::INFINITY, f32::min),
            v.iter().copied().fold(0.0, f32::max),
        )
    };
    let (a, b) = (range(&raw), range(&reg));
    assert!(
        (a.0 - b.0).abs() < 0.05 && (a.1 - b.1).abs() < 0.05,
        "{a:?} vs {b:?}"
    );
    let changed = raw
        .depth_m
        .iter()
        .zip(&reg.depth_m)
        .filter(|(x, y)| (*x - *y).abs() > 0.01)
        .count();
    assert!(
        changed > 640 * 480 / 10,
        "registration changed only {changed} pixels"
    );
}

#[test]
fn seven_scenes_original_format_samples() {
    let Some(data) = data_dir() else { return };
    // PNG colour and tab-separated poses.
    let s = reloc_data::open(&data.join("7scenes/redkitchen-png")).unwrap();
    assert_eq!(s.frames.len(), 10);
    assert!(s
        .frames
        .iter()
        .all(|f| f.name.ends_with(".color.png") && f.image_path.is_file()));
    // Stairs: split files in the scene folder (CRLF), depth with 0 and 65535.
    let s = reloc_data::open(&data.join("7scenes/stairs-sample")).unwrap();
    assert_eq!(s.frames.len(), 12);
    let train = s.count(Split::Train);
    let test = s.count(Split::Test);
    eprintln!(
        "stairs-sample: {train} train / {test} test, warnings {:?}",
        s.report.warnings
    );
    assert_eq!(train + test, 12);
    assert!(test > 0 && train > 0);
    let mut saw_65535 = false;
    for f in &s.frames {
        if let Some(reloc_data::DepthSource::Png16 { path, .. }) = &f.depth {
            let raw = image::open(path).unwrap().into_luma16();
            saw_65535 |= raw.pixels().any(|p| p.0[0] == 65535);
            let d = reloc_data::load_depth_png(path, 0.001, &[0, 65535]).unwrap();
            assert!(d.depth_m.iter().all(|v| *v < 60.0));
        }
    }
    assert!(
        saw_65535,
        "the stairs sample holds 65535 invalid depth values"
    );
    for split in ["TrainSplit.txt", "TestSplit.txt"] {
        let p = data.join("7scenes/splits/redkitchen").join(split);
        let seqs = sevenscenes::parse_split(&std::fs::read_to_string(&p).unwrap(), "x").unwrap();
        assert!(!seqs.is_empty());
    }
}

#[test]
fn corrupt_files_give_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dataset_train.txt");
    std::fs::write(
        &p,
        "Visual Landmark Dataset V1\n\na.png 1 2 3 1 0 0 0\nb.png 1 2 3 nan? 0 0 0\n",
    )
    .unwrap();
    let err = reloc_data::open(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("dataset_train.txt:4") && err.contains("`W`"),
        "{err}"
    );
    let err = reloc_data::open(&dir.path().join("nope"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("does not exist"), "{err}");
    let empty = tempfile::tempdir().unwrap();
    let err = reloc_data::open(empty.path()).unwrap_err().to_string();
    assert!(err.contains("unrecognised dataset layout"), "{err}");
    let _ = cambridge::HEADER;
}
