//! The error of a spec that cannot be read or is not a valid control problem (shared by
//! [`crate::spec`] and [`crate::dynamics`], which both check parts of a spec).

/// A spec that could not be read or is not a valid control problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// The document is not valid JSON/TOML or has the wrong shape.
    #[error("cannot parse spec: {0}")]
    Parse(String),
    /// A field is present but invalid.
    #[error("spec field `{field}`: {message}")]
    Field {
        /// The offending field, e.g. `A`, `x_min[1]`, `R`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The spec file could not be read.
    #[error("cannot read spec file {path}: {message}")]
    Io {
        /// Path as given.
        path: String,
        /// The OS error.
        message: String,
    },
}

impl SpecError {
    pub(crate) fn field(field: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError::Field {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The field this error is about, if it is a field error.
    pub fn field_name(&self) -> Option<&str> {
        match self {
            SpecError::Field { field, .. } => Some(field),
            _ => None,
        }
    }
}
