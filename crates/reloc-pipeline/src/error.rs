//! The pipeline's error: every stage crate's error, file errors that name the file, invalid
//! options, and context added on the way up ([`Context`], as `anyhow`'s but typed).

use std::path::{Path, PathBuf};

use thiserror::Error;

/// What went wrong in a pipeline stage.
#[derive(Debug, Error)]
pub enum PipelineError {
    #[error(transparent)]
    Data(#[from] reloc_data::DataError),
    #[error(transparent)]
    Geometry(#[from] reloc_geometry::GeometryError),
    #[error(transparent)]
    Depth(#[from] reloc_depth::DepthError),
    #[error(transparent)]
    Train(#[from] reloc_train::TrainError),
    #[error(transparent)]
    Model(#[from] reloc_model::ModelError),
    #[error(transparent)]
    Weights(#[from] reloc_model::weights::WeightsError),
    #[error(transparent)]
    Index(#[from] reloc_retrieval::IndexError),
    #[error(transparent)]
    World(#[from] reloc_world::WorldError),
    /// A file or folder could not be read, written or created.
    #[error("{}: {cause}", path.display())]
    Io {
        path: PathBuf,
        /// Part of the message (not a `source`, so that no report prints it twice).
        cause: std::io::Error,
    },
    /// An image could not be encoded or written.
    #[error("{}: {cause}", path.display())]
    Image {
        path: PathBuf,
        cause: image::ImageError,
    },
    /// A JSON or TOML file could not be read or written.
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// A figure could not be drawn.
    #[error("plotting {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    /// An option, a combination of options or an input that the stage cannot work with.
    #[error("{0}")]
    Invalid(String),
    /// An error with what the stage was doing when it happened.
    #[error("{context}: {inner}")]
    Context {
        context: String,
        /// Part of the message (not a `source`, so that no report prints it twice).
        inner: Box<PipelineError>,
    },
}

/// The pipeline's result.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;

impl PipelineError {
    /// An [`PipelineError::Invalid`] with this message.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::Invalid(message.into())
    }
}

/// `Err(PipelineError::Invalid(format!(...)))`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::PipelineError::Invalid(format!($($arg)*)))
    };
}

/// `bail!` unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        if !$cond {
            $crate::error::bail!($($arg)*);
        }
    };
}

pub(crate) use {bail, ensure};

/// Adds what was being done to an error (or turns a `None` into an error).
pub trait Context<T> {
    fn context(self, context: impl Into<String>) -> Result<T>;
    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T>;
}

impl<T, E: Into<PipelineError>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.map_err(|e| PipelineError::Context {
            context: context.into(),
            inner: Box::new(e.into()),
        })
    }
    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T> {
        self.map_err(|e| PipelineError::Context {
            context: f().into(),
            inner: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.ok_or_else(|| PipelineError::Invalid(context.into()))
    }
    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T> {
        self.ok_or_else(|| PipelineError::Invalid(f().into()))
    }
}

/// File operations whose errors name the file: the pipeline's only file writes go through
/// these (and the readers and writers of `reloc-data`).
pub mod fs {
    use super::*;

    pub fn create_dir_all(path: &Path) -> Result<()> {
        std::fs::create_dir_all(path).map_err(|cause| PipelineError::Io {
            path: path.to_path_buf(),
            cause,
        })
    }

    /// Writes `bytes` to `path`, creating its folder; atomically (a temporary file renamed into
    /// place after an fsync) via [`reloc_data::reloc_layout::write_atomic`].
    pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> Result<()> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            create_dir_all(parent)?;
        }
        Ok(reloc_data::reloc_layout::write_atomic(
            path,
            bytes.as_ref(),
        )?)
    }

    /// `value` as pretty JSON in `path`.
    pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
        let text = serde_json::to_string_pretty(value).map_err(|e| PipelineError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        write(path, text)
    }

    /// A JSON file as `T` (an error naming the file and what did not fit).
    pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
        let text = read_to_string(path)?;
        serde_json::from_str(&text).map_err(|e| PipelineError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Removes `path` if it exists (an error only when it exists and cannot be removed).
    pub fn remove_file_if_present(path: &Path) -> Result<()> {
        match std::fs::remove_file(path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(cause) => Err(PipelineError::Io {
                path: path.to_path_buf(),
                cause,
            }),
        }
    }

    pub fn read(path: &Path) -> Result<Vec<u8>> {
        std::fs::read(path).map_err(|cause| PipelineError::Io {
            path: path.to_path_buf(),
            cause,
        })
    }

    pub fn read_to_string(path: &Path) -> Result<String> {
        std::fs::read_to_string(path).map_err(|cause| PipelineError::Io {
            path: path.to_path_buf(),
            cause,
        })
    }

    /// Saves an image (format from the extension), creating its folder.
    pub fn save_image<P, C>(image: &image::ImageBuffer<P, C>, path: &Path) -> Result<()>
    where
        P: image::PixelWithColorType,
        [P::Subpixel]: image::EncodableLayout,
        C: std::ops::Deref<Target = [P::Subpixel]>,
    {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            create_dir_all(parent)?;
        }
        // Encoded in memory and written with reloc's atomic writer: a process killed while
        // writing leaves a temporary sibling, never a truncated image under the final name.
        let format = image::ImageFormat::from_path(path).map_err(|cause| PipelineError::Image {
            path: path.to_path_buf(),
            cause,
        })?;
        let mut bytes = std::io::Cursor::new(Vec::new());
        image
            .write_to(&mut bytes, format)
            .map_err(|cause| PipelineError::Image {
                path: path.to_path_buf(),
                cause,
            })?;
        reloc_data::reloc_layout::write_atomic(path, &bytes.into_inner()).map_err(|e| match e {
            reloc_data::DataError::Io { cause, .. } => PipelineError::Io {
                path: path.to_path_buf(),
                cause,
            },
            other => PipelineError::Data(other),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn context_chains_and_names_the_file() {
        let e = fs::read(Path::new("/nonexistent/x.json"))
            .context("reading the index")
            .unwrap_err();
        let s = e.to_string();
        assert!(
            s.starts_with("reading the index: /nonexistent/x.json"),
            "{s}"
        );
        let none: Option<u8> = None;
        assert_eq!(
            none.context("no frame").unwrap_err().to_string(),
            "no frame"
        );
    }

    #[test]
    fn read_json_names_the_file_and_the_fault() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        fs::write(&p, "{\"x\": 1").unwrap();
        let e = fs::read_json::<serde_json::Value>(&p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.json") && e.contains("EOF"), "{e}");
    }
}
