//! The errors of the engine: [`ApiError`], answered to a client, and [`EngineError`],
//! for an engine that cannot be built or problems that cannot be loaded.

use std::path::PathBuf;

use mpc_protocol::{ErrorBody, ProtocolError};
use plant_model::{DesignError, SpecError};

/// An error answered to a client: HTTP status, stable code and a message naming the
/// problem. Serialized as an [`ErrorBody`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{status} {code}: {message}")]
pub struct ApiError {
    /// HTTP status code (4xx for bad input).
    pub status: u16,
    /// Stable machine code, e.g. `invalid_dimension`.
    pub code: String,
    /// Human-readable explanation.
    pub message: String,
}

impl ApiError {
    /// An error with the given status, code and message.
    #[must_use]
    pub fn new(status: u16, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            code: code.to_owned(),
            message: message.into(),
        }
    }

    /// The JSON body `{"error": {"code": ..., "message": ...}}`.
    #[must_use]
    pub fn body(&self) -> ErrorBody {
        ErrorBody::new(self.code.clone(), self.message.clone())
    }
}

impl From<ProtocolError> for ApiError {
    fn from(err: ProtocolError) -> Self {
        Self::new(err.http_status(), err.code(), err.to_string())
    }
}

/// Why an engine could not be built or problems could not be loaded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A spec file is invalid.
    #[error("{path}: {error}")]
    Spec {
        /// The file.
        path: PathBuf,
        /// What is wrong with it (in the message, not a separate source, so that a
        /// printed cause chain says it once).
        error: SpecError,
    },
    /// A spec has no control design (no invariant set, not stabilizable).
    #[error("{name}: {error}")]
    Design {
        /// Problem name (and file, if loaded from one).
        name: String,
        /// What is wrong with it (in the message, as [`EngineError::Spec`]'s).
        error: DesignError,
    },
    /// A directory or file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// Two problems with the same name.
    #[error("problem {name:?} is already loaded")]
    Duplicate {
        /// The name.
        name: String,
    },
    /// A file given by name that is not a spec ([`crate::spec_files`]).
    #[error("{path}: {reason}")]
    NotASpec {
        /// The file.
        path: PathBuf,
        /// Why, e.g. that it is a harness scenario.
        reason: String,
    },
    /// A directory without any `.json` or `.toml` spec.
    #[error("{path}: no .json or .toml spec files found{}", not_specs(skipped))]
    NoProblems {
        /// The directory.
        path: PathBuf,
        /// The names of its `.json` and `.toml` files that are not specs.
        skipped: Vec<String>,
    },
    /// The configuration is invalid.
    #[error("invalid engine configuration: {0}")]
    Config(String),
}

/// ` (not specs: a.toml, b.json)` for the files of [`EngineError::NoProblems`], if any.
fn not_specs(skipped: &[String]) -> String {
    if skipped.is_empty() {
        String::new()
    } else {
        format!(" (not specs: {})", skipped.join(", "))
    }
}
