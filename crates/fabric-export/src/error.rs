//! Typed errors of the export; the CLI words them for a person.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Model(#[from] fabric_model::ModelError),
    #[error("{0}")]
    Options(String),
    #[error(
        "the fabric would need {cells} yarn cells per side of its texture (at most {max}): \
         use a smaller sample or cloth"
    )]
    TooManyCells { cells: usize, max: usize },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
}

impl ExportError {
    pub fn write(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        ExportError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

pub type Result<T> = std::result::Result<T, ExportError>;
