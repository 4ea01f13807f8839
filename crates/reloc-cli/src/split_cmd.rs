//! `reloc split`: a reloc-layout view of another dataset with a chosen train/test split by frame
//! index, so that a split such as "7-Scenes redkitchen frames 0–599 train, 700–999 test" is one
//! reproducible command. The view's `dataset.json` points at the source files (absolute paths)
//! and keeps what the reader resolved (intrinsics, depth scale and invalid values, depth
//! registration); nothing is copied.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use reloc_data::Split;

#[derive(Args, Debug)]
pub struct SplitArgs {
    /// Source dataset (any layout).
    pub dataset: PathBuf,
    /// Training frames: index ranges in the dataset's frame order, e.g. `0-599` or `0-99,200-299`
    /// (inclusive).
    #[arg(long)]
    pub train: String,
    /// Test frames, same syntax. Frames in neither list are left out.
    #[arg(long)]
    pub test: String,
    /// Output folder (gets `dataset.json`, `train.txt`, `test.txt`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Parse `a-b,c,d-e` (inclusive) into ranges.
pub fn parse_ranges(spec: &str) -> Result<Vec<std::ops::RangeInclusive<usize>>> {
    spec.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let p = p.trim();
            let (a, b) = p.split_once('-').unwrap_or((p, p));
            let a: usize = a.trim().parse().with_context(|| format!("range `{p}`"))?;
            let b: usize = b.trim().parse().with_context(|| format!("range `{p}`"))?;
            if b < a {
                bail!("range `{p}` ends before it starts");
            }
            Ok(a..=b)
        })
        .collect()
}

pub fn run(args: &SplitArgs) -> Result<()> {
    let scene = crate::dataset::open(&args.dataset)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let train = parse_ranges(&args.train)?;
    let test = parse_ranges(&args.test)?;
    let has = |r: &[std::ops::RangeInclusive<usize>], i: usize| r.iter().any(|x| x.contains(&i));
    let mut view = scene.clone();
    view.frames.clear();
    for (i, f) in scene.frames.iter().enumerate() {
        let split = match (has(&train, i), has(&test, i)) {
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
        let mut f = f.clone();
        f.split = split;
        f.image_path = std::path::absolute(&f.image_path)?;
        if let Some(reloc_data::DepthSource::Png16 { path, .. }) = &mut f.depth {
            *path = std::path::absolute(&*path)?;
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
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let manifest = reloc_data::reloc_layout::manifest_from_scene(&view, &args.out, scale);
    reloc_data::reloc_layout::write_manifest(&args.out, &manifest)?;
    eprintln!(
        "split: {n_train} train + {n_test} test frames of {} written to {}",
        args.dataset.display(),
        args.out.join(reloc_data::reloc_layout::MANIFEST).display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges() {
        let r = parse_ranges("0-2, 5,7-7").unwrap();
        assert_eq!(r, vec![0..=2, 5..=5, 7..=7]);
        assert!(parse_ranges("3-1").is_err());
        assert!(parse_ranges("a-3").is_err());
    }
}
