//! The maps a server holds: each a name, the dataset it was read from, and its
//! [`Localizer`] (map images, retrieval index, model, refinement features), loaded once.

use std::path::PathBuf;

use reloc_pipeline::localizer::Localizer;
use serde::Serialize;

/// One map, loaded.
pub struct LoadedMap {
    pub name: String,
    pub localizer: Localizer,
    pub info: MapInfo,
}

/// What `GET /v1/maps` says of a map.
#[derive(Clone, Debug, Serialize)]
pub struct MapInfo {
    pub name: String,
    pub dataset: PathBuf,
    /// Map (training split) images.
    pub images: usize,
    pub retrieval: String,
    pub model: Option<PathBuf>,
    /// The refinement's local features (`None`: no refinement).
    pub refine: Option<String>,
    /// The working short side of map and queries (pixels).
    pub short_side: u32,
    /// Seconds loading it took (the localizer and its warm-up).
    pub load_secs: f64,
}

impl LoadedMap {
    /// `localizer` under `name` (checked by [`check_name`]), read from `dataset` in `load_secs`.
    pub fn new(
        name: &str,
        dataset: PathBuf,
        localizer: Localizer,
        load_secs: f64,
    ) -> Result<Self, crate::ServeError> {
        check_name(name)
            .map_err(|why| crate::ServeError::Config(format!("map name {name:?}: {why}")))?;
        let o = localizer.options();
        let info = MapInfo {
            name: name.to_string(),
            dataset,
            images: localizer.map_names().len(),
            retrieval: match (&o.gem_weights, o.retrieval) {
                (Some(_), _) => "gem-weights".into(),
                (None, r) => format!("{r:?}").to_lowercase(),
            },
            model: o.model.clone(),
            refine: o
                .refine
                .as_ref()
                .map(|r| r.config.detector.label().to_string()),
            short_side: localizer.short_side(),
            load_secs,
        };
        Ok(Self {
            name: name.to_string(),
            localizer,
            info,
        })
    }
}

/// A map name: 1 to 64 of `A-Z a-z 0-9 _ . -`, starting with a letter or digit (so never a
/// path, never `..`).
pub fn check_name(name: &str) -> Result<(), String> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-');
    if name.is_empty() || name.len() > 64 {
        return Err(format!("{} characters (1 to 64)", name.chars().count()));
    }
    if !name.chars().all(ok_char) {
        return Err("only letters, digits, `_`, `.` and `-`".into());
    }
    if !name.starts_with(|c: char| c.is_ascii_alphanumeric()) || name.contains("..") {
        return Err("must start with a letter or digit and hold no `..`".into());
    }
    Ok(())
}

/// The name a map folder gives itself: its last path component, made a valid map name.
pub fn default_name(dataset: &std::path::Path) -> String {
    let raw = dataset
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let mut s: String = raw
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-') {
                c
            } else {
                '-'
            }
        })
        .take(64)
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphanumeric()) {
        s = format!("map{s}").chars().take(64).collect();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_never_paths() {
        for good in ["street", "room-1", "kitchen_2", "a.b", "7"] {
            assert_eq!(check_name(good), Ok(()), "{good}");
        }
        for bad in [
            "",
            "../x",
            "..",
            "a/b",
            ".hidden",
            "a..b",
            "x y",
            "é",
            &"a".repeat(65),
        ] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        assert_eq!(
            default_name(std::path::Path::new("/data/My Street")),
            "My-Street"
        );
        assert_eq!(default_name(std::path::Path::new("/data/.x")), "map-x");
        assert_eq!(check_name(&default_name(std::path::Path::new("/"))), Ok(()));
    }
}
