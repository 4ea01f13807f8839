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
    let scene = crate::dataset::open(&args.dataset)?;
    let o = write_split(&scene, &args.train, &args.test, &args.out)?;
    eprintln!(
        "split: {} train + {} test frames of {} written to {}",
        o.train_frames,
        o.test_frames,
        args.dataset.display(),
        args.out.join(reloc_data::reloc_layout::MANIFEST).display()
    );
    Ok(())
}
