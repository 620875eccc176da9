//! The crate's one error type: what failed, on which file or field, with its cause.

use fabric_model::{FieldError, ModelError};
use std::path::PathBuf;

/// A view option of a dataset, named as dataset.json and as the command line spell it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewOption {
    PhotoSize,
    WholeSize,
    WholeSpp,
    CropSize,
    CropSpp,
}

impl ViewOption {
    /// Its path in dataset.json.
    pub fn json_path(self) -> &'static str {
        match self {
            ViewOption::PhotoSize => "views.photo_size",
            ViewOption::WholeSize => "views.whole.size",
            ViewOption::WholeSpp => "views.whole.spp",
            ViewOption::CropSize => "views.crop.size",
            ViewOption::CropSpp => "views.crop.spp",
        }
    }
    /// The `fabricfit generate` flag that sets it.
    pub fn flag(self) -> &'static str {
        match self {
            ViewOption::PhotoSize => "--photo-size",
            ViewOption::WholeSize => "--whole-size",
            ViewOption::WholeSpp => "--whole-spp",
            ViewOption::CropSize => "--crop-size",
            ViewOption::CropSpp => "--crop-spp",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or folder operation failed.
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file's content is not what it should be (corrupt, truncated, another format).
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    /// A parameter set, scene or render problem.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A sampler configuration (the field is its JSON path, `sampler.density`...).
    #[error("{0}")]
    Sampler(FieldError),
    /// A view size or sample count out of range.
    #[error("{}: {message}", option.json_path())]
    View { option: ViewOption, message: String },
    /// A request that cannot be carried out as asked (a folder in use, an impossible count).
    #[error("{0}")]
    Refused(String),
}

impl DataError {
    pub fn io(
        action: &'static str,
        path: impl AsRef<std::path::Path>,
        source: std::io::Error,
    ) -> Self {
        DataError::Io {
            action,
            path: path.as_ref().to_path_buf(),
            source,
        }
    }
    pub fn file(path: impl AsRef<std::path::Path>, message: impl std::fmt::Display) -> Self {
        DataError::File {
            path: path.as_ref().to_path_buf(),
            message: message.to_string(),
        }
    }
}
