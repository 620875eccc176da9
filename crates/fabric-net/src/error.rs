//! The crate's one error type.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// Reading the dataset (its own error names the file).
    #[error(transparent)]
    Data(#[from] fabric_data::DataError),
    /// A weights or state file that cannot be used.
    #[error("{}: {message}", path.display())]
    Weights { path: PathBuf, message: String },
    /// A file operation.
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A dataset or setting that training or evaluation cannot use.
    #[error("{0}")]
    Invalid(String),
    /// Training stopped on request before the end (its state is saved: resume it).
    #[error("training stopped at epoch {epoch} step {step}; rerun with --resume to continue")]
    Stopped { epoch: usize, step: usize },
    /// A tensor operation failed (a bug, or out of memory).
    #[error("tensor computation failed: {0}")]
    Tensor(#[from] candle_core::Error),
}

impl NetError {
    pub fn weights(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        NetError::Weights {
            path: path.into(),
            message: message.to_string(),
        }
    }
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        NetError::Io {
            action,
            path: path.into(),
            source,
        }
    }
}

pub type Result<T> = std::result::Result<T, NetError>;
