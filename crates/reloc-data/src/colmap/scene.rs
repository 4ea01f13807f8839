//! A COLMAP model folder as a [`Scene`] (see the module documentation): frames in image-id
//! order, the train/test split from `test.txt`, image paths and dense depth maps found in
//! COLMAP's workspace layout.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use reloc_geometry::PinholeCamera;

use super::model_dir::read_model;
use super::ColmapImage;
use crate::text::read_text;
use crate::{DataError, DepthSource, Frame, Scene, Split};

/// The scene name for a model folder: the folder's name, or that of the nearest ancestor whose
/// name is not a generic COLMAP folder name (`sparse`, `0`, `reconstruction`, `dense`, ...).
fn scene_name(dir: &Path) -> String {
    let generic = |s: &str| {
        matches!(
            s,
            "sparse" | "dense" | "reconstruction" | "model" | "models" | "colmap" | "." | ".."
        ) || s.chars().all(|c| c.is_ascii_digit())
    };
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    abs.ancestors()
        .filter_map(|p| p.file_name().and_then(|n| n.to_str()))
        .find(|n| !generic(n))
        .or_else(|| dir.file_name().and_then(|n| n.to_str()))
        .unwrap_or("colmap")
        .to_string()
}

fn read_test_list(path: &Path) -> Result<Option<HashSet<String>>, DataError> {
    if !path.is_file() {
        return Ok(None);
    }
    let text = read_text(path)?;
    Ok(Some(
        text.lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(str::to_string)
            .collect(),
    ))
}

fn find_depth(dir: &Path, name: &str) -> Option<PathBuf> {
    for base in [dir.join("stereo"), dir.join("..").join("stereo")] {
        for kind in ["geometric", "photometric"] {
            let p = base.join("depth_maps").join(format!("{name}.{kind}.bin"));
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Build a [`Scene`] from the COLMAP model in `dir` (see the module documentation).
pub fn open_scene(dir: &Path) -> Result<Scene, DataError> {
    let model = read_model(dir)?;
    let source = dir.display().to_string();
    let mut report = model.report.clone();
    let test_path = dir.join("test.txt");
    let test = read_test_list(&test_path)?;

    let mut cameras: HashMap<u32, Option<PinholeCamera>> = HashMap::new();
    for c in &model.cameras {
        let pin = match c.to_pinhole() {
            Ok(p) => {
                if c.has_distortion() {
                    report.warnings.push(format!(
                        "{source}: camera {} ({}) has distortion {:?}; frames use its pinhole part only",
                        c.id,
                        c.model.name(),
                        c.distortion()
                    ));
                }
                Some(p)
            }
            Err(e) => {
                report.warnings.push(format!(
                    "{source}: camera {}: {e}; its images are skipped",
                    c.id
                ));
                None
            }
        };
        cameras.insert(c.id, pin);
    }

    let mut images: Vec<&ColmapImage> = model.images.iter().collect();
    images.sort_by_key(|i| i.id);
    let mut frames = Vec::with_capacity(images.len());
    let mut names = HashSet::with_capacity(images.len());
    for im in images {
        names.insert(im.name.as_str());
        let Some(camera) = cameras.get(&im.camera_id).copied().flatten() else {
            report.skipped += 1;
            continue;
        };
        let pose = im.pose().map_err(|e| DataError::Invalid {
            file: source.clone(),
            message: format!("image {} ({}): {e}", im.id, im.name),
        })?;
        let own = dir.join("images").join(&im.name);
        let parent = dir.join("..").join("images").join(&im.name);
        let image_path = if !own.exists() && parent.exists() {
            parent
        } else {
            own
        };
        let split = match &test {
            Some(t) if t.contains(&im.name) => Split::Test,
            _ => Split::Train,
        };
        frames.push(Frame {
            name: im.name.clone(),
            image_path,
            pose,
            camera,
            depth: find_depth(dir, &im.name).map(|path| DepthSource::ColmapBin { path }),
            split,
            sequence: None,
        });
    }
    if let Some(t) = &test {
        let unknown = t.iter().filter(|n| !names.contains(n.as_str())).count();
        if unknown > 0 {
            report.warnings.push(format!(
                "{}: {unknown} listed images are not in the model",
                test_path.display()
            ));
        }
    }
    Ok(Scene {
        name: scene_name(dir),
        root: dir.to_path_buf(),
        frames,
        report,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::colmap::fixtures::tiny;
    use crate::colmap::{write_depth_map, write_model_bin};
    use crate::DepthMap;

    #[test]
    fn open_scene_with_test_list_and_depth() {
        let tmp = tempfile::tempdir().unwrap();
        let dense = tmp.path().join("garden");
        let sparse = dense.join("sparse");
        let mut m = tiny();
        m.images.retain(|i| i.camera_id != 3);
        write_model_bin(&sparse, &m).unwrap();
        std::fs::write(
            sparse.join("test.txt"),
            "# test images\ndir/c.jpg\nmissing.png\n",
        )
        .unwrap();
        std::fs::create_dir_all(dense.join("images/dir")).unwrap();
        std::fs::write(dense.join("images/dir/c.jpg"), b"").unwrap();
        std::fs::create_dir_all(dense.join("stereo/depth_maps")).unwrap();
        write_depth_map(
            &dense.join("stereo/depth_maps/a b.png.photometric.bin"),
            &DepthMap::new(2, 2),
        )
        .unwrap();
        let s = open_scene(&sparse).unwrap();
        assert_eq!(s.name, "garden");
        assert_eq!(s.frames.len(), 2);
        assert_eq!((s.count(Split::Train), s.count(Split::Test)), (1, 1));
        let a = &s.frames[0];
        assert_eq!(a.name, "a b.png");
        assert_eq!(a.image_path, sparse.join("images/a b.png"));
        assert!(
            matches!(&a.depth, Some(DepthSource::ColmapBin { path }) if path.ends_with("a b.png.photometric.bin"))
        );
        let c = &s.frames[1];
        assert_eq!(c.split, Split::Test);
        assert_eq!(c.image_path, sparse.join("../images/dir/c.jpg"));
        assert!(c.depth.is_none());
        assert!(
            s.report
                .warnings
                .iter()
                .any(|w| w.contains("1 listed images")),
            "{:?}",
            s.report.warnings
        );
        assert!(s.report.warnings.iter().any(|w| w.contains("distortion")));
        assert!(read_model(&tmp.path().join("nothing")).is_err());
    }
}
