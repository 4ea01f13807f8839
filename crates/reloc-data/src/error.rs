use std::path::PathBuf;

use thiserror::Error;

/// Errors of the dataset readers. Each names the file and, for text formats, the line (1-based)
/// and the field that could not be read.
#[derive(Debug, Error)]
pub enum DataError {
    #[error("{file}:{line}: field `{field}`: {message}")]
    Parse {
        file: String,
        line: usize,
        field: String,
        message: String,
    },
    #[error("{file}: byte offset {offset}: field `{field}`: {message}")]
    Binary {
        file: String,
        offset: u64,
        field: String,
        message: String,
    },
    #[error("{}: {cause}", path.display())]
    Io {
        path: PathBuf,
        /// Part of the message (not a `source`, so that no report prints it twice).
        cause: std::io::Error,
    },
    #[error("{}: cannot decode image: {message}", path.display())]
    Image { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Layout { path: PathBuf, message: String },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

impl DataError {
    pub fn parse(
        file: impl Into<String>,
        line: usize,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Parse {
            file: file.into(),
            line,
            field: field.into(),
            message: message.into(),
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            cause: source,
        }
    }
}
