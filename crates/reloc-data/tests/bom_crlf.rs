//! Every text file reloc reads, written with a UTF-8 byte-order mark and CRLF line ends (as
//! Windows editors save them), reads like the plain LF file: the first row is kept and named
//! without the mark. A file that is not UTF-8 fails once, with the byte offset.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

use std::path::Path;

use reloc_data::{DataError, Split};
use reloc_geometry::{Pose, UnitQuaternion, Vector3};

/// `text` with a byte-order mark in front and CRLF line ends.
fn bom_crlf(text: &str) -> Vec<u8> {
    let mut out = b"\xef\xbb\xbf".to_vec();
    out.extend(
        text.replace("\r\n", "\n")
            .replace('\n', "\r\n")
            .into_bytes(),
    );
    out
}

fn write(path: &Path, text: &str) {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::write(path, bom_crlf(text)).unwrap();
}

#[test]
fn cambridge_lists_and_nvm() {
    let dir = tempfile::tempdir().unwrap();
    // Header-less list: the mark sits right before the first name.
    write(
        &dir.path().join("dataset_test.txt"),
        "seq1/frame00001.png 1 2 3 1 0 0 0\nseq1/frame00002.png 4 5 6 1 0 0 0\n",
    );
    write(
        &dir.path().join("dataset_train.txt"),
        "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n\
         seq2/frame00001.png 7 8 9 1 0 0 0\n",
    );
    // NVM: `a` per-image focal lengths 1000 and 1100 (names `.jpg`, matched by stem).
    write(
        &dir.path().join("reconstruction.nvm"),
        "NVM_V3\n\n2\nseq1/frame00001.jpg 1000 1 0 0 0 1 2 3 0 0\n\
         seq2/frame00001.jpg 1100 1 0 0 0 7 8 9 0 0\n0\n",
    );
    let s = reloc_data::open(dir.path()).unwrap();
    let test: Vec<&reloc_data::Frame> = s.split(Split::Test).collect();
    assert_eq!(test.len(), 2);
    assert_eq!(test[0].name, "seq1/frame00001.png");
    assert_eq!(test[0].pose.centre_world, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(test[0].camera.fx, 1000.0);
    let train: Vec<&reloc_data::Frame> = s.split(Split::Train).collect();
    assert_eq!(train.len(), 1);
    assert_eq!(train[0].name, "seq2/frame00001.png");
    assert_eq!(train[0].camera.fx, 1100.0);
    // Only the missing-NVM-entry warning for seq1/frame00002.
    assert_eq!(s.report.warnings.len(), 1, "{:?}", s.report.warnings);
    assert!(s.report.warnings[0].contains("seq1/frame00002.png not in reconstruction.nvm"));
}

#[test]
fn seven_scenes_pose_split_and_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    write(
        &dir.path().join("seq-01/frame-000000.pose.txt"),
        "1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
    );
    write(
        &dir.path().join("seq-02/frame-000000.pose.txt"),
        "1\t0\t0\t2\n0\t1\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1\n",
    );
    write(&dir.path().join("TrainSplit.txt"), "sequence1\n");
    write(&dir.path().join("TestSplit.txt"), "sequence2\n");
    write(
        &dir.path().join("camera-intrinsics.txt"),
        "500 0 320\n0 501 240\n0 0 1\n",
    );
    let s = reloc_data::open(dir.path()).unwrap();
    assert_eq!(s.frames.len(), 2);
    assert_eq!(s.report.skipped, 0, "{:?}", s.report.warnings);
    let test: Vec<&reloc_data::Frame> = s.split(Split::Test).collect();
    assert_eq!(test.len(), 1);
    assert_eq!(test[0].name, "seq-02/frame-000000.color.png");
    assert_eq!(test[0].pose.centre_world.x, 2.0);
    assert_eq!((test[0].camera.fx, test[0].camera.fy), (500.0, 501.0));
    assert_eq!(s.count(Split::Train), 1);
}

#[test]
fn colmap_text_model() {
    let dir = tempfile::tempdir().unwrap();
    write(
        &dir.path().join("cameras.txt"),
        "# Camera list\n1 SIMPLE_PINHOLE 640 480 500 320 240\n",
    );
    write(
        &dir.path().join("images.txt"),
        "# Image list\n1 1 0 0 0 -1 -2 -3 1 a.jpg\n\n2 1 0 0 0 0 0 0 1 b.jpg\n\n",
    );
    write(&dir.path().join("points3D.txt"), "# none\n");
    let s = reloc_data::open(dir.path()).unwrap();
    let names: Vec<&str> = s.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, vec!["a.jpg", "b.jpg"]);
    assert!((s.frames[0].pose.centre_world - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    assert_eq!(s.frames[0].camera.fx, 500.0);
}

#[test]
fn reloc_dataset_json_and_depth_json() {
    use reloc_data::reloc_layout::{pose_row_major, write_manifest, FrameRecord, Manifest};
    let dir = tempfile::tempdir().unwrap();
    let mut m = Manifest::new("bom", 0.001);
    m.cameras
        .push(reloc_geometry::PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5).unwrap());
    let pose = Pose::new(UnitQuaternion::identity(), Vector3::new(1.0, 2.0, 3.0));
    m.frames.push(FrameRecord {
        name: "a".into(),
        image: "images/a.png".into(),
        depth: None,
        camera: 0,
        split: Split::Test,
        sequence: None,
        world_from_cam: pose_row_major(&pose),
        depth_invalid: None,
        depth_registration: None,
    });
    write_manifest(dir.path(), &m).unwrap();
    let manifest = dir.path().join("dataset.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    write(&manifest, &text);
    let s = reloc_data::open(dir.path()).unwrap();
    assert_eq!(s.name, "bom");
    assert_eq!(s.frames[0].name, "a");
    assert_eq!(s.frames[0].pose.centre_world, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(
        reloc_data::reloc_layout::parse_manifest(&format!("\u{feff}{text}"), "m.json")
            .unwrap()
            .name,
        "bom"
    );

    let depth = dir.path().join("depth");
    std::fs::create_dir_all(&depth).unwrap();
    let set = reloc_data::depth_set::DepthSet::new(0.001, "sfm", "none");
    reloc_data::depth_set::write(&depth, &set).unwrap();
    let p = depth.join("depth.json");
    let text = std::fs::read_to_string(&p).unwrap();
    write(&p, &text);
    let back = reloc_data::depth_set::read(&depth).unwrap();
    assert_eq!(back, set);
}

#[test]
fn a_list_that_is_not_utf8_names_the_byte_offset() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("dataset_test.txt");
    // 23 valid bytes, then Latin-1 `é`.
    std::fs::write(&p, b"a.png 1 2 3 1 0 0 0\ncaf\xe9.png 1 2 3 1 0 0 0\n").unwrap();
    let err = reloc_data::open(dir.path()).unwrap_err();
    assert!(
        matches!(err, DataError::Binary { offset: 23, .. }),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        format!(
            "{}: byte offset 23: field `text`: byte 0xe9 is not valid UTF-8: not a text file \
             (binary?)",
            p.display()
        )
    );
}

#[test]
fn a_seven_scenes_pose_file_that_is_not_text_stops_the_reader_or_is_skipped_with_its_offset() {
    let dir = tempfile::tempdir().unwrap();
    write(
        &dir.path().join("seq-01/frame-000000.pose.txt"),
        "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
    );
    std::fs::write(dir.path().join("seq-01/frame-000001.pose.txt"), b"1 0\x00").unwrap();
    let why = "frame-000001.pose.txt: byte offset 3: field `text`: NUL byte: a binary file, not a \
               text file";
    let err = reloc_data::open(dir.path()).unwrap_err().to_string();
    assert!(err.contains(why), "{err}");
    let options = reloc_data::OpenOptions {
        skip_bad: true,
        ..Default::default()
    };
    let s = reloc_data::open_with(dir.path(), &options).unwrap();
    assert_eq!((s.frames.len(), s.report.bad.len()), (1, 1));
    assert!(s.report.bad[0].reason.contains(why), "{:?}", s.report.bad);
}
