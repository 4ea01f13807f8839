//! `--skip-bad`: the frames whose files cannot be read are found before a stage starts, left
//! out, and listed in the stage's `skipped.json` (docs/formats.md).
//!
//! Without `--skip-bad` no screening happens: the stage reads each file when it needs it and
//! stops at the first that cannot be read, with one error naming it. With it, every image (and
//! the frame's own depth where the stage reads it) is decoded once up front — a truncated PNG or
//! JPEG, a missing file, a depth map of another shape ([`reloc_data::load_frame_depth`]) — and
//! the stage runs on the frames that passed. Entries the dataset reader already left out
//! (`LoadReport::bad`: a pose that is not finite, a degenerate rotation) are listed too.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use reloc_data::{Scene, Skipped};

use crate::error::{fs, Result};
use crate::options::FrameSplit;
use crate::Progress;

/// The file name of the list of what was skipped, in a stage's output folder.
pub const SKIPPED_FILE: &str = "skipped.json";

/// What of a frame a stage reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Needs {
    /// Which frames the stage reads (the others are kept unread).
    pub split: FrameSplit,
    /// The colour image.
    pub image: bool,
    /// The frame's own depth, where it has one.
    pub depth: bool,
}

impl Needs {
    /// The images of the frames of `split`.
    pub fn images(split: FrameSplit) -> Self {
        Self {
            split,
            image: true,
            depth: false,
        }
    }

    /// No file of any frame (the poses only): screening only lists what the reader left out.
    pub fn poses_only() -> Self {
        Self {
            split: FrameSplit::All,
            image: false,
            depth: false,
        }
    }

    /// The images and the frames' own depth of `split`.
    pub fn images_and_depth(split: FrameSplit) -> Self {
        Self {
            split,
            image: true,
            depth: true,
        }
    }
}

/// A scene with its unreadable frames left out, and the list of what was left out (the
/// reader's `LoadReport::bad` first, then the files found unreadable here, in frame order).
#[derive(Clone, Debug)]
pub struct Screened {
    pub scene: Scene,
    pub skipped: Vec<Skipped>,
}

/// Decode every file of `scene` that `needs` names (in parallel) and leave out the frames with a
/// file that cannot be read.
pub fn screen(scene: &Scene, needs: Needs, progress: &dyn Progress) -> Screened {
    let admitted: Vec<usize> = (0..scene.frames.len())
        .filter(|&i| (needs.image || needs.depth) && needs.split.admits(scene.frames[i].split))
        .collect();
    if admitted.is_empty() {
        return Screened {
            scene: scene.clone(),
            skipped: scene.report.bad.clone(),
        };
    }
    progress.start("checking files (--skip-bad)", admitted.len() as u64);
    let faults: Vec<Option<Skipped>> = admitted
        .par_iter()
        .map(|&i| {
            let f = &scene.frames[i];
            let fault = (|| {
                if needs.image {
                    if let Err(e) = reloc_data::load_rgb(&f.image_path) {
                        return Some(Skipped::new(
                            f.image_path.display().to_string(),
                            Some(&f.name),
                            e,
                        ));
                    }
                }
                if needs.depth && f.depth.is_some() {
                    if let Err(e) = reloc_data::load_frame_depth(f) {
                        return Some(Skipped::new(depth_file(f), Some(&f.name), e));
                    }
                }
                None
            })();
            progress.inc();
            fault
        })
        .collect();
    progress.finish();
    let mut bad = vec![false; scene.frames.len()];
    let mut skipped = scene.report.bad.clone();
    for (&i, fault) in admitted.iter().zip(faults) {
        if let Some(s) = fault {
            bad[i] = true;
            skipped.push(s);
        }
    }
    let mut kept = scene.clone();
    kept.frames = scene
        .frames
        .iter()
        .zip(&bad)
        .filter(|(_, &b)| !b)
        .map(|(f, _)| f.clone())
        .collect();
    Screened {
        scene: kept,
        skipped,
    }
}

fn depth_file(f: &reloc_data::Frame) -> String {
    match &f.depth {
        Some(reloc_data::DepthSource::Png16 { path, .. })
        | Some(reloc_data::DepthSource::ColmapBin { path })
        | Some(reloc_data::DepthSource::RawF32 { path, .. }) => path.display().to_string(),
        None => f.image_path.display().to_string(),
    }
}

/// Where the list of what was skipped goes for a stage writing `out`: `out/skipped.json` for a
/// folder, `<out stem>.skipped.json` beside a file output (an index `index.json` gets
/// `index.skipped.json`).
pub fn skipped_path(out: &Path, out_is_file: bool) -> PathBuf {
    if out_is_file {
        out.with_extension("skipped.json")
    } else {
        out.join(SKIPPED_FILE)
    }
}

/// Write the list (an empty list too: it says that nothing was skipped) as JSON.
pub fn write_skipped(path: &Path, skipped: &[Skipped]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir)?;
    }
    fs::write_json(path, &skipped)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use reloc_data::{DepthSource, Frame, LoadReport, Split};
    use reloc_geometry::{PinholeCamera, Pose};

    fn frame(dir: &Path, name: &str, split: Split, depth: bool) -> Frame {
        Frame {
            name: name.into(),
            image_path: dir.join(format!("{name}.png")),
            pose: Pose::identity(),
            camera: PinholeCamera::new(8, 6, 8.0, 8.0, 3.5, 2.5).unwrap(),
            depth: depth.then(|| DepthSource::Png16 {
                path: dir.join(format!("{name}.depth.png")),
                scale_m: 0.001,
                invalid: vec![0],
                registered: true,
                registration: None,
            }),
            split,
            sequence: None,
        }
    }

    #[test]
    fn unreadable_frames_are_left_out_and_listed_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let rgb = image::RgbImage::from_pixel(8, 6, image::Rgb([10, 20, 30]));
        let depth = |w: u32, h: u32| {
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([900]))
        };
        // a: good; b: truncated PNG; c: missing; e: good image, depth of another shape;
        // t: a test frame that is missing but not read (Train only).
        for n in ["a", "b", "e"] {
            rgb.save(d.join(format!("{n}.png"))).unwrap();
        }
        let png = std::fs::read(d.join("b.png")).unwrap();
        std::fs::write(d.join("b.png"), &png[..png.len() / 2]).unwrap();
        depth(8, 6).save(d.join("a.depth.png")).unwrap();
        depth(5, 5).save(d.join("e.depth.png")).unwrap();
        let mut report = LoadReport::default();
        report
            .bad
            .push(Skipped::new("list.txt:3", Some("z"), "`nan` is not finite"));
        let scene = Scene {
            name: "s".into(),
            root: d.to_path_buf(),
            frames: vec![
                frame(d, "a", Split::Train, true),
                frame(d, "b", Split::Train, false),
                frame(d, "c", Split::Train, false),
                frame(d, "e", Split::Train, true),
                frame(d, "t", Split::Test, false),
            ],
            report,
        };
        let s = screen(
            &scene,
            Needs::images_and_depth(FrameSplit::Train),
            &crate::Silent,
        );
        let kept: Vec<&str> = s.scene.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(kept, vec!["a", "t"]);
        let frames: Vec<&str> = s
            .skipped
            .iter()
            .filter_map(|k| k.frame.as_deref())
            .collect();
        assert_eq!(frames, vec!["z", "b", "c", "e"]);
        assert!(
            s.skipped[1].reason.contains("cannot decode"),
            "{:?}",
            s.skipped[1]
        );
        assert!(s.skipped[2].file.ends_with("c.png"));
        assert!(s.skipped[3].file.ends_with("e.depth.png") && s.skipped[3].reason.contains("5x5"));
        // Images only: e's depth is not read, so e stays.
        let s = screen(&scene, Needs::images(FrameSplit::All), &crate::Silent);
        let kept: Vec<&str> = s.scene.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(kept, vec!["a", "e"]);
        // The list round-trips through skipped.json.
        let path = skipped_path(&d.join("out"), false);
        write_skipped(&path, &s.skipped).unwrap();
        let back: Vec<Skipped> =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back, s.skipped);
        assert_eq!(
            skipped_path(Path::new("x/index.json"), true),
            Path::new("x/index.skipped.json")
        );
    }
}
