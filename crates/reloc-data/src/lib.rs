//! All file I/O of datasets for reloc.
//!
//! Every reader produces the same model, a [`Scene`] of [`Frame`]s, and [`open`] detects the
//! layout of a folder (Cambridge Landmarks, 7-Scenes, COLMAP, reloc's own). Parsers take `&str`
//! or `impl BufRead` plus the name of the source for error messages; path wrappers sit on top.
//! Errors ([`DataError`]) name the file, the line and the field. Pose conventions are those of
//! `reloc-geometry` (`world_from_cam` rotation, camera centre in world, OpenCV camera axes).

pub mod cambridge;
pub mod colmap;
pub mod depth_set;
mod error;
pub mod image_io;
pub mod kapture;
pub mod nvm;
mod open;
pub mod pairs;
pub mod registration;
pub mod reloc_layout;
pub mod safe_path;
mod scene;
pub mod sevenscenes;
pub mod text;

pub use error::DataError;

/// Where the shared real data lives: `$RELOC_DATA`, else `../shared/data` beside the repository
/// (the project's layout); examples read it (tests use `reloc-testdata`, which fails under CI
/// when a file is missing).
pub fn real_data_dir() -> std::path::PathBuf {
    std::env::var_os("RELOC_DATA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"))
        })
}

/// An image name without its extension (`seq1/frame00001.png` → `seq1/frame00001`); sub-folders
/// are kept and a dot in a folder name is not an extension. Used to match names across formats
/// whose extensions differ (NVM `.jpg` vs list `.png`) and to name derived files.
pub fn name_stem(name: &str) -> &str {
    match name.rfind('.') {
        Some(i) if !name[i..].contains('/') => &name[..i],
        _ => name,
    }
}
pub use image_io::{
    load_depth, load_depth_png, load_frame_depth, load_rgb, load_rgb_resized, resize_rgb, DepthPng,
};
pub use open::{detect_layout, open, open_with, Layout, OpenOptions};
pub use registration::DepthRegistration;
/// The depth map lives in reloc-geometry (its users need no I/O crate); re-exported here.
pub use reloc_geometry::DepthMap;
pub use scene::{DepthSource, Frame, LoadReport, Scene, Skipped, Split};

#[cfg(test)]
mod tests {
    #[test]
    fn name_stem_keeps_folders() {
        assert_eq!(super::name_stem("seq1/frame00001.png"), "seq1/frame00001");
        assert_eq!(super::name_stem("dir.v2/frame"), "dir.v2/frame");
        assert_eq!(super::name_stem("a.b.jpg"), "a.b");
    }
}
