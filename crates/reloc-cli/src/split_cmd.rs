//! `reloc split`: a reloc-layout view of another dataset with a chosen train/test split by frame
//! index (`reloc_pipeline::split`; files stay where they are).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::split::{write_split, FrameRanges};

#[derive(Args, Debug)]
pub struct SplitArgs {
    /// Source dataset (any layout).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Training frames: index ranges in the dataset's frame order, e.g. `0-599` or `0-99,200-299`
    /// (inclusive).
    #[arg(long)]
    pub train: FrameRanges,
    /// Test frames, same syntax. Frames in neither list are left out.
    #[arg(long)]
    pub test: FrameRanges,
    /// The poses of the split from this file instead of the dataset's (`name qw qx qy qz tx ty
    /// tz [f]` per line, world to camera, the format `reloc eval` reads), matched by name
    /// without the image extension: e.g. 7-Scenes' SfM pseudo ground truth. A name the dataset
    /// lacks, a duplicate name or a non-unit quaternion is an error naming the line
    /// (`--skip-bad` leaves such rows out and lists them in `poses.json`).
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Output folder (gets `dataset.json`).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: &SplitArgs) -> Result<()> {
    let opened =
        crate::dataset::open_for(&args.dataset, reloc_pipeline::screen::Needs::poses_only())?;
    if opened.skipped.as_ref().is_some_and(|s| !s.is_empty()) {
        eprintln!("warning: the frame indices of --train/--test count the frames as read: the frames skipped (--skip-bad) are not counted, so the indices after them are one lower each");
    }
    let poses = args
        .poses
        .as_deref()
        .map(|p| (p, crate::dataset::skip_bad()));
    let o = write_split(&opened.scene, &args.train, &args.test, poses, &args.out)?;
    opened.finish(&args.out, false, &[])?;
    if let Some(r) = &o.poses {
        reloc_pipeline::error::fs::write_json(&args.out.join("poses.json"), r)?;
        eprintln!(
            "split: poses of {} frames from {}{}",
            r.replaced,
            r.file.display(),
            if r.skipped_rows.is_empty() && r.frames_without_pose.is_empty() {
                String::new()
            } else {
                format!(
                    "; {} rows left out and {} frames without a pose dropped (listed in {})",
                    r.skipped_rows.len(),
                    r.frames_without_pose.len(),
                    args.out.join("poses.json").display()
                )
            }
        );
    }
    eprintln!(
        "split: {} train + {} test frames of {} written to {}",
        o.train_frames,
        o.test_frames,
        args.dataset.display(),
        args.out.join(reloc_data::reloc_layout::MANIFEST).display()
    );
    Ok(())
}
