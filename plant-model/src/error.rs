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

/// The most characters of a spec's source line that an error message echoes: a window
/// around the column of the error, with `…` where the line goes on (a spec may come
/// from an untrusted request, and its lines may be megabytes long).
pub const EXCERPT_CHARS: usize = 120;

/// The most characters of a parser's own message kept in an error (serde's messages
/// echo the offending value: `invalid type: string "..."`).
pub const MESSAGE_CHARS: usize = 400;

/// `text` cut to its first `max` characters, with `…` when it was longer.
pub(crate) fn clip(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        Some((end, _)) => format!("{}…", &text[..end]),
        None => text.to_owned(),
    }
}

/// The window of at most [`EXCERPT_CHARS`] characters of `line` around the 0-based
/// character `column`, with `…` at a cut end, and the offset of `column` in it.
pub(crate) fn excerpt(line: &str, column: usize) -> (String, usize) {
    let chars: Vec<char> = line.chars().collect();
    let len = chars.len();
    let end = (column.saturating_sub(EXCERPT_CHARS / 2) + EXCERPT_CHARS).min(len);
    let start = end.saturating_sub(EXCERPT_CHARS);
    let mut out = String::new();
    if start > 0 {
        out.push('…');
    }
    out.extend(&chars[start..end]);
    if end < len {
        out.push('…');
    }
    (out, column - start.min(column) + usize::from(start > 0))
}
