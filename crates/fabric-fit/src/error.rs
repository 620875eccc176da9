//! The crate's one error type.

use fabric_data::DataError;
use fabric_model::ModelError;
use fabric_net::NetError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The photo cannot be read or is not a usable image.
    #[error("{}: {message}", path.display())]
    Photo { path: PathBuf, message: String },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Net(#[from] NetError),
    /// The optimiser failed (argmin's own error, worded).
    #[error("the optimiser failed: {0}")]
    Optimiser(String),
    /// An option out of range.
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T> = std::result::Result<T, FitError>;
