//! The crate's one error type. Each variant keeps what a person needs to fix the input: the
//! field path in the JSON document (`warp.roughness`, `camera.fov_y_deg`) and what is wrong.

/// A problem with one field of a JSON document (or the document as a whole, `field` empty).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}", join_field(field, message))]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

fn join_field(field: &str, message: &str) -> String {
    if field.is_empty() || field == "." || field == "?" {
        message.to_string()
    } else {
        format!("{field}: {message}")
    }
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter set (params.json): every problem found, each with its field.
    #[error("{}", join_all(.0))]
    Params(Vec<FieldError>),
    /// A scene description.
    #[error("{0}")]
    Scene(FieldError),
    /// A weave draft that cannot be woven.
    #[error("{0}")]
    Draft(String),
    /// Render settings (window, size, samples per pixel).
    #[error("{0}")]
    Render(String),
}

fn join_all(v: &[FieldError]) -> String {
    // All problems at once, on one line: "a: ...; b: ...".
    v.iter()
        .map(|e| e.to_string())
        .collect::<Vec<_>>()
        .join("; ")
}

impl From<FieldError> for ModelError {
    fn from(e: FieldError) -> Self {
        ModelError::Scene(e)
    }
}
