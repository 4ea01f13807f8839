//! Names read from data files never choose where reloc writes (or, unless allowed, what it
//! reads). A frame name, an image path, a sequence or method name comes from a file someone
//! else may have written; before it becomes part of a path it passes [`check_name`], and every
//! writer turns it into a path with [`output_path`] and checks collisions with [`OutputNames`].
//!
//! The rule (docs/formats.md, "Names and paths"): a name is one or more components separated
//! by `/`; it is refused when it is empty, absolute (`/x`, `\x`, `C:…`), holds a `..` or `.`
//! component, an empty component (`a//b`, a trailing `/`), a backslash, a NUL or another control
//! character. Two names that map to the same file, compared without case (the file systems of
//! macOS and Windows ignore it), are refused too.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use crate::DataError;

/// Why `name` cannot name a file under an output folder, or `None` when it can.
pub fn name_fault(name: &str) -> Option<&'static str> {
    if name.is_empty() {
        return Some("the name is empty");
    }
    if name.chars().any(|c| c == '\0') {
        return Some("the name holds a NUL character");
    }
    if name.chars().any(char::is_control) {
        return Some("the name holds a control character");
    }
    if name.contains('\\') {
        return Some("the name holds a backslash (use `/` between folders)");
    }
    if name.starts_with('/') || Path::new(name).is_absolute() {
        return Some("the name is an absolute path");
    }
    let b = name.as_bytes();
    if b.len() >= 2 && b[1] == b':' && b[0].is_ascii_alphabetic() {
        return Some("the name starts with a drive letter");
    }
    for part in name.split('/') {
        match part {
            "" => return Some("the name has an empty component (`//` or a trailing `/`)"),
            "." => return Some("the name has a `.` component"),
            ".." => return Some("the name has a `..` component (it would leave the folder)"),
            _ => {}
        }
    }
    None
}

/// Checks a name read from `source` (a file, for the message).
pub fn check_name(name: &str, source: &str) -> Result<(), DataError> {
    match name_fault(name) {
        None => Ok(()),
        Some(why) => Err(DataError::Invalid {
            file: source.to_string(),
            message: format!("unsafe name {name:?}: {why}"),
        }),
    }
}

/// The path of `relative` (a name from `source`, with any prefix or suffix the writer adds, e.g.
/// `maps/<name>.png`) under the output folder `root`; an error naming `source` and the name
/// when the name could leave `root` ([`name_fault`]).
pub fn output_path(root: &Path, relative: &str, source: &str) -> Result<PathBuf, DataError> {
    check_name(relative, source)?;
    let joined = root.join(relative);
    // Belt and braces: every component below `root` is a plain name.
    let below = joined
        .strip_prefix(root)
        .map(|p| p.components().all(|c| matches!(c, Component::Normal(_))))
        .unwrap_or(false);
    if below {
        Ok(joined)
    } else {
        Err(DataError::Invalid {
            file: source.to_string(),
            message: format!(
                "unsafe name {relative:?}: it would leave {}",
                root.display()
            ),
        })
    }
}

/// The output files one writer has named so far: a second name mapping to the same file (case
/// ignored) is an error naming both.
#[derive(Default)]
pub struct OutputNames {
    seen: HashMap<String, String>,
}

impl OutputNames {
    /// Records that `name` (from `source`) writes `path`.
    pub fn claim(&mut self, path: &Path, name: &str, source: &str) -> Result<(), DataError> {
        let key = path.to_string_lossy().to_lowercase();
        match self.seen.get(&key) {
            Some(first) if first != name => Err(DataError::Invalid {
                file: source.to_string(),
                message: format!(
                    "names {first:?} and {name:?} write the same file {}",
                    path.display()
                ),
            }),
            _ => {
                self.seen.insert(key, name.to_string());
                Ok(())
            }
        }
    }
}

/// Whether `path` (a file a dataset file names) lies inside the dataset folder `root`, compared
/// on the absolute paths with `.` and `..` resolved lexically (links are not followed).
pub fn is_inside(root: &Path, path: &Path) -> bool {
    fn lexical(p: &Path) -> PathBuf {
        let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        let mut out = PathBuf::new();
        for c in abs.components() {
            match c {
                Component::ParentDir => {
                    out.pop();
                }
                Component::CurDir => {}
                c => out.push(c),
            }
        }
        out
    }
    lexical(path).starts_with(lexical(root))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_by_hand() {
        for ok in [
            "frame-000001",
            "seq1/frame00001.png",
            "a.b/c",
            "synthetic-out_00",
            "ü/é",
        ] {
            assert_eq!(name_fault(ok), None, "{ok}");
        }
        for (bad, why) in [
            ("", "empty"),
            ("../x", "`..`"),
            ("a/../../x", "`..`"),
            ("/etc/passwd", "absolute"),
            ("C:/x", "drive"),
            ("a\\b", "backslash"),
            ("a//b", "empty component"),
            ("a/", "empty component"),
            ("./a", "`.`"),
            ("a\0b", "NUL"),
            ("a\nb", "control"),
        ] {
            let got = name_fault(bad).unwrap_or("accepted");
            assert!(got.contains(why), "{bad:?}: {got}");
        }
    }

    #[test]
    fn output_paths_stay_below_the_root_and_collisions_are_named() {
        let root = Path::new("/out/depth");
        assert_eq!(
            output_path(root, "maps/seq1/f.png", "depth.json").unwrap(),
            Path::new("/out/depth/maps/seq1/f.png")
        );
        let e = output_path(root, "maps/../../../x/f.png", "d/dataset.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("d/dataset.json") && e.contains("`..`"), "{e}");
        let mut names = OutputNames::default();
        names
            .claim(Path::new("/o/maps/A.png"), "A.jpg", "s")
            .unwrap();
        names
            .claim(Path::new("/o/maps/A.png"), "A.jpg", "s")
            .unwrap();
        let e = names
            .claim(Path::new("/o/maps/a.png"), "a.png", "s")
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"A.jpg\"") && e.contains("\"a.png\""), "{e}");
    }

    #[test]
    fn inside_or_outside_the_dataset() {
        assert!(is_inside(Path::new("/d/w"), Path::new("/d/w/images/a.png")));
        assert!(!is_inside(Path::new("/d/w"), Path::new("/d/w/../x/a.png")));
        assert!(!is_inside(Path::new("/d/w"), Path::new("/etc/passwd")));
        assert!(!is_inside(Path::new("/d/w"), Path::new("/d/wx/a.png")));
    }
}
