use std::path::Path;

use crate::{DataError, Scene};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Reloc,
}

#[derive(Clone, Debug, Default)]
pub struct OpenOptions {}

pub fn detect_layout(path: &Path) -> Result<Layout, DataError> {
    let _ = path;
    Ok(Layout::Reloc)
}
pub fn open(path: &Path) -> Result<Scene, DataError> {
    open_with(path, &OpenOptions::default())
}
pub fn open_with(path: &Path, _o: &OpenOptions) -> Result<Scene, DataError> {
    crate::reloc_layout::read(path)
}
