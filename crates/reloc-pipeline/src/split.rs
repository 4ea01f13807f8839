//! A reloc-layout view of another dataset with a chosen train/test split by frame index, so
//! that a split such as "7-Scenes redkitchen frames 0–599 train, 700–999 test" is one
//! reproducible step. The view's `dataset.json` points at the source files (absolute paths) and
//! keeps what the reader resolved (intrinsics, depth scale and invalid values, depth
//! registration); nothing is copied. The view's poses can come from a pose file instead of the
//! dataset's own ([`poses_from_file`]: e.g. the SfM pseudo ground truth of 7-Scenes).

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use reloc_data::{Scene, Split};
use serde::{Deserialize, Serialize};

use crate::error::{bail, fs, PipelineError, Result};

/// Frame index ranges (inclusive), e.g. `0-599` or `0-99,200-299`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameRanges(pub Vec<RangeInclusive<usize>>);

impl std::str::FromStr for FrameRanges {
    type Err = String;
    /// Parses `a-b,c,d-e` (inclusive).
    fn from_str(spec: &str) -> Result<Self, String> {
        spec.split(',')
            .filter(|p| !p.trim().is_empty())
            .map(|p| {
                let p = p.trim();
                let (a, b) = p.split_once('-').unwrap_or((p, p));
                let num = |v: &str| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|e| format!("range `{p}`: {e}"))
                };
                let (a, b) = (num(a)?, num(b)?);
                if b < a {
                    return Err(format!("range `{p}` ends before it starts"));
                }
                Ok(a..=b)
            })
            .collect::<Result<Vec<_>, String>>()
            .map(FrameRanges)
    }
}

impl FrameRanges {
    pub fn contains(&self, i: usize) -> bool {
        self.0.iter().any(|r| r.contains(&i))
    }
}

/// What [`write_split`] wrote.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SplitOutcome {
    pub train_frames: usize,
    pub test_frames: usize,
    /// Where the poses came from, when not the dataset's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poses: Option<PoseReplacement>,
}

/// A frame's name without its image extension (`seq-01/frame-000000.color.png` and
/// `….color.jpg` are one frame), the key by which a pose file's rows meet a dataset's frames.
pub fn frame_key(name: &str) -> &str {
    match name.rsplit_once('.') {
        Some((stem, ext))
            if ["png", "jpg", "jpeg"]
                .iter()
                .any(|e| ext.eq_ignore_ascii_case(e)) =>
        {
            stem
        }
        _ => name,
    }
}

/// What [`poses_from_file`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseReplacement {
    /// The pose file.
    pub file: PathBuf,
    /// Frames of the view whose pose the file gave.
    pub replaced: usize,
    /// Rows left out with `skip_bad` (`file:line: why`): names the dataset lacks, later rows of
    /// a duplicate name, non-unit quaternions.
    pub skipped_rows: Vec<String>,
    /// Frames of the view the file has no pose for, left out with `skip_bad`.
    pub frames_without_pose: Vec<String>,
}

/// `view`'s poses replaced by those of `path` (hloc / COLMAP rows `name qw qx qy qz tx ty tz
/// [f]`, `cam_from_world`, the format `reloc eval` reads; a trailing focal length is ignored),
/// matched by name without the image extension ([`frame_key`]). `dataset` is the whole dataset
/// the view was cut from: a row may name a frame outside the view, not one outside the
/// dataset. A name the dataset lacks, a second row of a name and a quaternion whose norm is off
/// 1 by more than 1% are errors naming the line, and so is a frame of the view without a row;
/// with `skip_bad` the rows are left out, the frames dropped from the view, and both listed.
pub fn poses_from_file(
    view: &mut Scene,
    dataset: &Scene,
    path: &Path,
    skip_bad: bool,
) -> Result<PoseReplacement> {
    let set = reloc_eval::read::read_poses_with(
        path,
        Some(reloc_eval::formats::PoseFormat::Hloc),
        None,
        &reloc_eval::read::ReadOptions {
            allow_duplicates: true,
        },
    )?;
    let known: std::collections::HashSet<&str> =
        dataset.frames.iter().map(|f| frame_key(&f.name)).collect();
    let mut out = PoseReplacement {
        file: path.to_path_buf(),
        ..Default::default()
    };
    let bad = |message: String, out: &mut PoseReplacement| -> Result<()> {
        if skip_bad {
            out.skipped_rows.push(message);
            Ok(())
        } else {
            Err(PipelineError::Format {
                path: path.to_path_buf(),
                message: format!("{message} (--skip-bad leaves such rows out and lists them)"),
            })
        }
    };
    for d in &set.duplicates {
        bad(
            format!("{}: {} again (first at {})", d.ignored, d.name, d.first),
            &mut out,
        )?;
    }
    let mut poses = std::collections::HashMap::new();
    for (line, e) in set.entries.iter().map(|e| (e.line.unwrap_or(0), e)) {
        if let Some(norm) = set
            .non_unit_quaternions
            .iter()
            .find(|(l, _)| *l == line)
            .map(|(_, n)| *n)
        {
            bad(
                format!(
                    "line {line}: {}: quaternion norm {norm:.4}, not a rotation",
                    e.name
                ),
                &mut out,
            )?;
            continue;
        }
        let key = frame_key(&e.name);
        if !known.contains(key) {
            bad(
                format!("line {line}: {}: no such frame in the dataset", e.name),
                &mut out,
            )?;
            continue;
        }
        poses.insert(key.to_string(), e.pose);
    }
    let mut kept = Vec::with_capacity(view.frames.len());
    for mut f in std::mem::take(&mut view.frames) {
        match poses.get(frame_key(&f.name)) {
            Some(p) => {
                f.pose = *p;
                out.replaced += 1;
                kept.push(f);
            }
            None if skip_bad => out.frames_without_pose.push(f.name.clone()),
            None => bail!(
                "{}: no pose for frame {} (the file gives {} poses; --skip-bad drops such frames from the split and lists them)",
                path.display(),
                f.name,
                poses.len()
            ),
        }
    }
    view.frames = kept;
    Ok(out)
}

/// The view of `scene` whose frames in `train` / `test` (indices in the dataset's frame order)
/// are the training / test split; frames in neither are left out; paths made absolute.
pub fn split_view(scene: &Scene, train: &FrameRanges, test: &FrameRanges) -> Result<Scene> {
    let mut view = scene.clone();
    view.frames.clear();
    for (i, f) in scene.frames.iter().enumerate() {
        let split = match (train.contains(i), test.contains(i)) {
            (true, true) => bail!("frame {i} ({}) is in both --train and --test", f.name),
            (true, false) => Split::Train,
            (false, true) => Split::Test,
            (false, false) => continue,
        };
        if let Some(reloc_data::DepthSource::RawF32 { path, .. }) = &f.depth {
            bail!(
                "frame {i} ({}) has kapture float32 depth ({}), which reloc's layout cannot reference yet (it holds 16-bit PNG depth); give the kapture mapping/ and query/ folders instead of a split",
                f.name,
                path.display()
            );
        }
        if let Some(reloc_data::DepthSource::ColmapBin { path }) = &f.depth {
            bail!(
                "frame {i} ({}) has COLMAP binary depth ({}), which reloc's layout cannot reference yet (it holds 16-bit PNG depth); split the COLMAP model itself, or write PNG depth first",
                f.name,
                path.display()
            );
        }
        let absolute = |p: &Path| {
            std::path::absolute(p).map_err(|cause| PipelineError::Io {
                path: p.to_path_buf(),
                cause,
            })
        };
        let mut f = f.clone();
        f.split = split;
        f.image_path = absolute(&f.image_path)?;
        if let Some(reloc_data::DepthSource::Png16 { path, .. }) = &mut f.depth {
            *path = absolute(path)?;
        }
        view.frames.push(f);
    }
    let (n_train, n_test) = (view.count(Split::Train), view.count(Split::Test));
    if n_train == 0 || n_test == 0 {
        bail!(
            "the split has {n_train} training and {n_test} test frames (the dataset has {}); both must be non-empty",
            scene.frames.len()
        );
    }
    Ok(view)
}

/// Writes the split view of `scene` as `out/dataset.json` (reloc layout), its poses from
/// `poses` (a pose file and `skip_bad`, [`poses_from_file`]) where given.
pub fn write_split(
    scene: &Scene,
    train: &FrameRanges,
    test: &FrameRanges,
    poses: Option<(&Path, bool)>,
    out: &Path,
) -> Result<SplitOutcome> {
    let mut view = split_view(scene, train, test)?;
    let replaced = match poses {
        Some((file, skip_bad)) => Some(poses_from_file(&mut view, scene, file, skip_bad)?),
        None => None,
    };
    if replaced.is_some() && (view.count(Split::Train) == 0 || view.count(Split::Test) == 0) {
        bail!(
            "the split has {} training and {} test frames with a pose in the file; both must be non-empty",
            view.count(Split::Train),
            view.count(Split::Test)
        );
    }
    let scales: Vec<f64> = view
        .frames
        .iter()
        .filter_map(|f| match &f.depth {
            Some(reloc_data::DepthSource::Png16 { scale_m, .. }) => Some(*scale_m),
            _ => None,
        })
        .collect();
    let scale = scales.first().copied().unwrap_or(0.001);
    if scales.iter().any(|s| (s - scale).abs() > 1e-12) {
        bail!("the frames' depth files have different scales; reloc's layout holds one");
    }
    fs::create_dir_all(out)?;
    let manifest = reloc_data::reloc_layout::manifest_from_scene(&view, out, scale);
    reloc_data::reloc_layout::write_manifest(out, &manifest)?;
    Ok(SplitOutcome {
        train_frames: view.count(Split::Train),
        test_frames: view.count(Split::Test),
        poses: replaced,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        let r: FrameRanges = "0-2, 5,7-7".parse().unwrap();
        assert_eq!(r.0, vec![0..=2, 5..=5, 7..=7]);
        assert!(r.contains(1) && !r.contains(3) && r.contains(7));
        assert!("3-1".parse::<FrameRanges>().is_err());
        assert!("a-3".parse::<FrameRanges>().is_err());
    }

    #[test]
    fn frame_keys() {
        assert_eq!(
            frame_key("seq-01/frame-000000.color.png"),
            "seq-01/frame-000000.color"
        );
        assert_eq!(
            frame_key("seq-01/frame-000000.color.JPG"),
            "seq-01/frame-000000.color"
        );
        assert_eq!(frame_key("img_east/a.b"), "img_east/a.b");
        assert_eq!(frame_key("noext"), "noext");
    }
}
