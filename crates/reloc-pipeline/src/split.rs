//! A reloc-layout view of another dataset with a chosen train/test split by frame index, so
//! that a split such as "7-Scenes redkitchen frames 0–599 train, 700–999 test" is one
//! reproducible step. The view's `dataset.json` points at the source files (absolute paths) and
//! keeps what the reader resolved (intrinsics, depth scale and invalid values, depth
//! registration); nothing is copied.

use std::ops::RangeInclusive;
use std::path::Path;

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

/// Writes the split view of `scene` as `out/dataset.json` (reloc layout).
pub fn write_split(
    scene: &Scene,
    train: &FrameRanges,
    test: &FrameRanges,
    out: &Path,
) -> Result<SplitOutcome> {
    let view = split_view(scene, train, test)?;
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
}
