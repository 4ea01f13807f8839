//! The kapture reader on the real sample written by kapture's own converter from 7-Scenes
//! stairs (`$RELOC_DATA/kapture/7scenes-stairs`: the rig is the depth camera, the colour camera
//! 2.6 cm from it) against the original 7-Scenes files of the same frames
//! (`$RELOC_DATA/7scenes/stairs-sample`), and on broken copies of it.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Matrix4, Translation3, UnitQuaternion, Vector3};
use reloc_data::{open, DataError, Layout};

/// `kinect_rgb`'s `sensor_from_rig` as the sample's `rigs.txt` writes it.
fn rgb_from_rig() -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        -0.9999829690719851,
        -0.004080640735846227,
        0.00394659107519435,
        0.0013543840101732576,
    ));
    Isometry3::from_parts(
        Translation3::new(
            -0.025558943178152542,
            0.00010109636268061706,
            0.002031832172948704,
        ),
        q,
    )
}

/// A 7-Scenes `frame-NNNNNN.pose.txt`: `world_from_cam`, row-major 4x4.
fn seven_scenes_pose(path: &Path) -> Isometry3<f64> {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    let m = Matrix4::from_row_slice(&v);
    let r = nalgebra::Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(
        Translation3::from(Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// A 7-Scenes pose file's 4x4 as written.
fn raw_matrix(path: &Path) -> Matrix4<f64> {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    Matrix4::from_row_slice(&v)
}

fn cam_from_world(p: &reloc_geometry::Pose) -> Isometry3<f64> {
    let (q, t) = p.cam_from_world();
    Isometry3::from_parts(Translation3::from(t), q)
}

#[test]
fn real_kapture_sample_matches_the_original_seven_scenes_files() {
    let Some(dir) = reloc_testdata::data(
        "kapture/7scenes-stairs",
        "real_kapture_sample_matches_the_original_seven_scenes_files",
    ) else {
        return;
    };
    let Some(original) = reloc_testdata::data(
        "7scenes/stairs-sample",
        "real_kapture_sample_matches_the_original_seven_scenes_files",
    ) else {
        return;
    };
    assert_eq!(reloc_data::detect_layout(&dir).unwrap(), Layout::Kapture);
    let scene = open(&dir).unwrap();
    assert_eq!(scene.frames.len(), 12);
    assert_eq!(
        scene.count(reloc_data::Split::Train),
        12,
        "a bare sensors/ folder: map frames"
    );
    let mut worst_rig_m: f64 = 0.0;
    let mut worst_rig_r: f64 = 0.0;
    // How far the pose files' rotations are from orthonormal (KinectFusion's output written
    // with 8 digits); kapture stores a unit quaternion, the nearest rotation.
    let mut worst_orthonormal: f64 = 0.0;
    let mut worst_reader_m: f64 = 0.0;
    let mut worst_reader_deg: f64 = 0.0;
    let seven = reloc_data::open_with(
        &original,
        &reloc_data::OpenOptions {
            seven_scenes: reloc_data::sevenscenes::SevenScenesOptions::kinect(),
            ..Default::default()
        },
    )
    .unwrap();
    for f in &scene.frames {
        // seq-01/frame-000000.color.jpg → the original seq-01/frame-000000.pose.txt.
        let stem = f.name.trim_end_matches(".color.jpg");
        let world_from_depth = seven_scenes_pose(&original.join(format!("{stem}.pose.txt")));
        // The rig is the depth camera: its pose is the colour camera's with the rig's
        // transform undone, and must be the original pose file's.
        let rig_from_world = rgb_from_rig().inverse() * cam_from_world(&f.pose);
        let world_from_rig = rig_from_world.inverse().to_homogeneous();
        let file = raw_matrix(&original.join(format!("{stem}.pose.txt")));
        let centre =
            (world_from_rig.fixed_view::<3, 1>(0, 3) - file.fixed_view::<3, 1>(0, 3)).norm();
        let rotation =
            (world_from_rig.fixed_view::<3, 3>(0, 0) - file.fixed_view::<3, 3>(0, 0)).amax();
        worst_rig_m = worst_rig_m.max(centre);
        worst_rig_r = worst_rig_r.max(rotation);
        let r = file.fixed_view::<3, 3>(0, 0);
        worst_orthonormal = worst_orthonormal.max((r * r.transpose() - Matrix3::identity()).amax());
        // The colour camera is 2.6 cm from the rig origin.
        let centre = f.pose.centre_world;
        let depth_centre = world_from_depth.translation.vector;
        let offset = (centre - depth_centre).norm();
        assert!((offset - 0.0257).abs() < 5e-4, "{}: {offset}", f.name);
        assert_eq!(
            (f.camera.fx, f.camera.cx, f.camera.width),
            (525.0, 320.0, 640)
        );
        // reloc's own 7-Scenes reader (`--seven-scenes kinect`) gives the pose file's pose for
        // the colour image: it differs from kapture's colour pose by the rig's 2.6 cm and its
        // 0.67° (kapture's calibration against the Kinect one reloc registers depth with).
        let own = seven
            .frames
            .iter()
            .find(|g| {
                g.name
                    .trim_end_matches(".color.png")
                    .trim_end_matches(".color.jpg")
                    == stem
            })
            .unwrap_or_else(|| panic!("{stem} not in the 7-Scenes reading"));
        worst_reader_m =
            worst_reader_m.max(reloc_geometry::translation_error_m(&own.pose, &f.pose));
        worst_reader_deg =
            worst_reader_deg.max(reloc_geometry::rotation_error_deg(&own.pose, &f.pose));
    }
    assert!(
        worst_rig_m < 1e-6 && worst_rig_r <= worst_orthonormal + 1e-6,
        "depth-sensor poses off by {worst_rig_m} m, rotation entries by {worst_rig_r} (the files' rotations are orthonormal to {worst_orthonormal})"
    );
    assert!(
        (0.02..0.03).contains(&worst_reader_m) && worst_reader_deg < 1.0,
        "{worst_reader_m} m, {worst_reader_deg}°"
    );
    println!(
        "kapture vs 7-Scenes pose files: depth sensor within {worst_rig_m:.1e} m, rotation entries {worst_rig_r:.1e} (the files' own rotations orthonormal to {worst_orthonormal:.1e}); colour camera {:.2} cm / {worst_reader_deg:.2}° from reloc's 7-Scenes colour pose",
        100.0 * worst_reader_m
    );
    // The depth: the raw 640x480 float32 maps in metres, reprojected into the colour camera
    // (the sample lists registered `.depth.reg` files but does not hold them).
    let f = &scene.frames[0];
    let depth = reloc_data::load_frame_depth(f).unwrap();
    assert_eq!((depth.width, depth.height), (640, 480));
    let mut valid: Vec<f32> = depth.depth_m.iter().copied().filter(|d| *d > 0.0).collect();
    assert!(valid.len() > 640 * 480 / 2, "{} valid pixels", valid.len());
    valid.sort_by(f32::total_cmp);
    let median = valid[valid.len() / 2];
    assert!((0.3..5.0).contains(&median), "median depth {median} m");
    match &f.depth {
        Some(reloc_data::DepthSource::RawF32 { registration, .. }) => {
            assert!(
                registration.is_some(),
                "the raw depth is the depth camera's"
            )
        }
        other => panic!("{other:?}"),
    }
}

/// A copy of the sample's text files (and one depth map) in a temporary folder, with `edit`
/// applied to one file.
fn broken(file: &str, edit: impl Fn(String) -> String) -> Option<(tempfile::TempDir, String)> {
    let dir = reloc_testdata::data("kapture/7scenes-stairs", "kapture_bad_inputs")?;
    let tmp = tempfile::tempdir().unwrap();
    let sensors = tmp.path().join("sensors");
    std::fs::create_dir_all(sensors.join("records_data/seq-01")).unwrap();
    for f in [
        "sensors.txt",
        "rigs.txt",
        "trajectories.txt",
        "records_camera.txt",
        "records_depth.txt",
    ] {
        let text = std::fs::read_to_string(dir.join("sensors").join(f)).unwrap();
        let text = if f == file { edit(text) } else { text };
        std::fs::write(sensors.join(f), text).unwrap();
    }
    Some((tmp, file.to_string()))
}

fn error_of(tmp: &tempfile::TempDir) -> String {
    match open(tmp.path()) {
        Ok(s) => match reloc_data::load_frame_depth(&s.frames[0]) {
            Ok(_) => panic!("read without an error"),
            Err(e) => e.to_string(),
        },
        Err(e) => e.to_string(),
    }
}

#[test]
fn kapture_bad_inputs_are_errors_naming_the_file_and_line() {
    type Edit = Box<dyn Fn(String) -> String>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "sensors.txt",
            Box::new(|t: String| t.lines().skip(1).collect::<Vec<_>>().join("\n")),
            "sensors.txt:1: field `header`",
        ),
        (
            "sensors.txt",
            Box::new(|t: String| t.replace("camera, SIMPLE_PINHOLE", "camera, FISHEYE")),
            "camera model `FISHEYE`",
        ),
        (
            "sensors.txt",
            Box::new(|t: String| {
                t.replace(
                    "camera, SIMPLE_PINHOLE, 640, 480, 525, 320, 240",
                    "camera, RADIAL, 640, 480, 525, 320, 240, 0.1, 0",
                )
            }),
            "does not undistort",
        ),
        (
            "rigs.txt",
            Box::new(|t: String| t.replacen("kinect, kinect_rgb,", "kinect, kinect_ir,", 1)),
            "rigs.txt:3: field `sensor_id`",
        ),
        (
            "trajectories.txt",
            Box::new(|t: String| t.replacen(", kinect,", ", phone,", 1)),
            "trajectories.txt:3: field `device_id`: a pose for `phone`",
        ),
        (
            "records_camera.txt",
            Box::new(|t: String| {
                t.replacen("seq-01/frame-000000.color.jpg", "../../etc/passwd", 1)
            }),
            "records_camera.txt:3: field `path`",
        ),
        (
            "trajectories.txt",
            Box::new(|t: String| t.replacen("0.9665401515509139", "x", 1)),
            "trajectories.txt:3: field `qw`",
        ),
    ];
    for (file, edit, expected) in cases {
        let Some((tmp, _)) = broken(file, edit) else {
            return;
        };
        let err = error_of(&tmp);
        assert!(err.contains(expected), "{file}: `{err}` lacks `{expected}`");
    }
    // A depth map of the wrong size: an error naming the file and both sizes.
    let Some((tmp, _)) = broken("records_camera.txt", |t| t) else {
        return;
    };
    std::fs::write(
        tmp.path()
            .join("sensors/records_data/seq-01/frame-000000.depth"),
        vec![0u8; 1000],
    )
    .unwrap();
    let scene = open(tmp.path()).unwrap();
    let err: DataError = reloc_data::load_frame_depth(&scene.frames[0]).unwrap_err();
    let err = err.to_string();
    assert!(
        err.contains("frame-000000.depth") && err.contains("1000 bytes") && err.contains("640x480"),
        "{err}"
    );
}

/// The `mapping/` + `query/` layout: the sample's first three sequences as the map and the
/// fourth as the queries (records split by hand, the data shared): map frames train, query
/// frames test, and a query without a pose left out and counted.
#[test]
fn mapping_and_query_folders_are_the_train_and_test_splits() {
    let Some(dir) = reloc_testdata::data(
        "kapture/7scenes-stairs",
        "mapping_and_query_folders_are_the_train_and_test_splits",
    ) else {
        return;
    };
    let src = dir.join("sensors");
    let tmp = tempfile::tempdir().unwrap();
    for (part, keep) in [
        ("mapping", ["seq-01", "seq-02", "seq-03"].as_slice()),
        ("query", ["seq-04"].as_slice()),
    ] {
        let out = tmp.path().join(part).join("sensors");
        std::fs::create_dir_all(&out).unwrap();
        for f in ["sensors.txt", "rigs.txt"] {
            std::fs::copy(src.join(f), out.join(f)).unwrap();
        }
        // The timestamps of the kept sequences (records name `seq-NN/...`).
        let records = std::fs::read_to_string(src.join("records_camera.txt")).unwrap();
        let kept: Vec<&str> = records
            .lines()
            .filter(|l| keep.iter().any(|k| l.contains(k)))
            .filter_map(|l| l.split(',').next())
            .collect();
        for f in [
            "records_camera.txt",
            "records_depth.txt",
            "trajectories.txt",
        ] {
            let text = std::fs::read_to_string(src.join(f)).unwrap();
            let mut lines: Vec<&str> = text
                .lines()
                .filter(|l| {
                    l.starts_with('#') || kept.contains(&l.split(',').next().unwrap_or("").trim())
                })
                .collect();
            // One query loses its pose.
            if part == "query" && f == "trajectories.txt" {
                lines.pop();
            }
            std::fs::write(out.join(f), lines.join("\n") + "\n").unwrap();
        }
        std::os::unix::fs::symlink(src.join("records_data"), out.join("records_data")).unwrap();
    }
    let scene = open(tmp.path()).unwrap();
    assert_eq!(scene.count(reloc_data::Split::Train), 9);
    assert_eq!(
        scene.count(reloc_data::Split::Test),
        2,
        "the query without a pose is left out"
    );
    assert_eq!(scene.report.skipped, 1);
    assert!(scene
        .split(reloc_data::Split::Test)
        .all(|f| f.name.starts_with("seq-04/") && f.sequence.as_deref() == Some("seq-04")));
    assert!(scene.frames.iter().all(|f| f.image_path.is_file()));
}

/// `reconstruction/`: the points each image observes, from kapture 1.1 observations (with a
/// keypoints type) and 1.0 ones (without); a point id beyond `points3d.txt` is an error naming
/// the line.
#[test]
fn reconstruction_points_by_image() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("reconstruction");
    std::fs::create_dir_all(&rec).unwrap();
    std::fs::write(
        rec.join("points3d.txt"),
        "# kapture format: 1.1\n# X, Y, Z, R, G, B\n1, 2, 3, 0, 0, 0\n4, 5, 6, 9, 9, 9\n",
    )
    .unwrap();
    std::fs::write(
        rec.join("observations.txt"),
        "# kapture format: 1.1\n1, sift, a.jpg, 7\n0, sift, a.jpg, 2\n0, b.jpg, 1\n",
    )
    .unwrap();
    let seen = reloc_data::kapture::read_reconstruction_points(tmp.path()).unwrap();
    assert_eq!(
        seen["a.jpg"],
        vec![Vector3::new(4.0, 5.0, 6.0), Vector3::new(1.0, 2.0, 3.0)]
    );
    assert_eq!(seen["b.jpg"], vec![Vector3::new(1.0, 2.0, 3.0)]);
    std::fs::write(
        rec.join("observations.txt"),
        "# kapture format: 1.1\n0, sift, a.jpg, 7\n5, sift, a.jpg, 2\n",
    )
    .unwrap();
    let e = reloc_data::kapture::read_reconstruction_points(tmp.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("observations.txt:3: field `point3d_id`"), "{e}");
}
