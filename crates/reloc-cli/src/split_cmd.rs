//! `reloc split`: a reloc-layout view of another dataset with a chosen train/test split by frame
//! index (`reloc_pipeline::split`; files stay where they are).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reloc_pipeline::split::{write_split, FrameRanges};

#[derive(Args, Debug)]
pub struct SplitArgs {
    /// Source dataset (any layout).
    pub dataset: PathBuf,
    /// Training frames: index ranges in the dataset's frame order, e.g. `0-599` or `0-99,200-299`
    /// (inclusive).
    #[arg(long)]
    pub train: FrameRanges,
    /// Test frames, same syntax. Frames in neither list are left out.
    #[arg(long)]
    pub test: FrameRanges,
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
    let o = write_split(&opened.scene, &args.train, &args.test, &args.out)?;
    opened.finish(&args.out, false, &[])?;
    eprintln!(
        "split: {} train + {} test frames of {} written to {}",
        o.train_frames,
        o.test_frames,
        args.dataset.display(),
        args.out.join(reloc_data::reloc_layout::MANIFEST).display()
    );
    Ok(())
}
