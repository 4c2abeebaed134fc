//! The one error type of validation, with its stable machine codes.

/// Stable machine codes of every error answer, as sent in [`ErrorBody`](crate::ErrorBody):
/// those of [`ProtocolError`] (validation) and those of the function's HTTP layer and
/// engine (routes, body, authentication, problems, references, timeouts).
pub mod code {
    /// A required field is absent (also: neither `problem` nor `spec`).
    pub const MISSING_FIELD: &str = "missing_field";
    /// Fields that exclude each other are both present (`problem` and `spec`).
    pub const CONFLICTING_FIELDS: &str = "conflicting_fields";
    /// A vector or matrix has the wrong number of entries.
    pub const INVALID_DIMENSION: &str = "invalid_dimension";
    /// A number is NaN or infinite.
    pub const NON_FINITE: &str = "non_finite";
    /// `horizons` is empty, or one of its entries is 0 or above the maximum.
    pub const INVALID_HORIZON: &str = "invalid_horizon";
    /// `horizons` has more entries than allowed.
    pub const TOO_MANY_HORIZONS: &str = "too_many_horizons";
    /// `deadline_ms` is negative or not finite.
    pub const INVALID_DEADLINE: &str = "invalid_deadline";
    /// The named problem is not loaded (404).
    pub const UNKNOWN_PROBLEM: &str = "unknown_problem";
    /// An inline spec is not a valid control problem (422).
    pub const INVALID_SPEC: &str = "invalid_spec";
    /// The reference is not an equilibrium of the model (422).
    pub const INVALID_REFERENCE: &str = "invalid_reference";
    /// The body is not JSON (400).
    pub const MALFORMED_JSON: &str = "malformed_json";
    /// A field has the wrong JSON type (400).
    pub const INVALID_FIELD: &str = "invalid_field";
    /// The body is not declared as `application/json` (415).
    pub const UNSUPPORTED_MEDIA_TYPE: &str = "unsupported_media_type";
    /// The body is larger than the limit (413).
    pub const PAYLOAD_TOO_LARGE: &str = "payload_too_large";
    /// Missing or wrong bearer token (401).
    pub const UNAUTHORIZED: &str = "unauthorized";
    /// No such route (404).
    pub const NOT_FOUND: &str = "not_found";
    /// The route exists, the method does not (405).
    pub const METHOD_NOT_ALLOWED: &str = "method_not_allowed";
    /// The request took longer than the server-side timeout (503).
    pub const TIMEOUT: &str = "timeout";
    /// The function is busy with costly work of other requests (inline designs, heavy
    /// solves) and queues no more of it; cheap requests are still answered (503).
    pub const OVERLOADED: &str = "overloaded";
    /// A bug: the solve panicked or its worker vanished (500).
    pub const INTERNAL: &str = "internal";
}

/// Why a request (or a returned plan) does not fit the problem it is for.
///
/// The `Display` text names the offending field, indices included (`state[2] is not
/// finite`), and is meant to be sent to the client as the error message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    /// Neither `problem` nor `spec` was given.
    #[error("exactly one of `problem` and `spec` must be given, found neither")]
    MissingProblem,
    /// Both `problem` and `spec` were given.
    #[error("exactly one of `problem` and `spec` must be given, found both")]
    ConflictingProblem,
    /// A field that this context requires is absent (`inputs` of an optimal result).
    #[error("{field} is required")]
    MissingField {
        /// Name of the absent field.
        field: &'static str,
    },
    /// A vector, or a row of a matrix, has the wrong number of entries.
    #[error("{field} has length {actual}, expected {expected}")]
    Dimension {
        /// Path of the field, e.g. `state` or `inputs[3]`.
        field: String,
        /// Number of entries the problem requires.
        expected: usize,
        /// Number of entries given.
        actual: usize,
    },
    /// A number is NaN or infinite.
    #[error("{field} is not finite")]
    NonFinite {
        /// Path of the entry, e.g. `state[2]` or `states[4][1]`.
        field: String,
    },
    /// `horizons` is empty.
    #[error("horizons must not be empty")]
    EmptyHorizons,
    /// An entry of `horizons` is 0 or above the maximum.
    #[error("horizons[{index}] is {horizon}, expected 1..={max_horizon}")]
    InvalidHorizon {
        /// Position in `horizons`.
        index: usize,
        /// The rejected horizon.
        horizon: u32,
        /// The largest horizon allowed.
        max_horizon: u32,
    },
    /// `horizons` has more entries than allowed.
    #[error("horizons has {count} entries, at most {max_horizons} are allowed")]
    TooManyHorizons {
        /// Number of entries given.
        count: usize,
        /// Number of entries allowed.
        max_horizons: usize,
    },
    /// `deadline_ms` is negative or not finite.
    #[error("deadline_ms is {deadline_ms}, expected a finite number >= 0")]
    InvalidDeadline {
        /// The rejected deadline in milliseconds.
        deadline_ms: f64,
    },
}

impl ProtocolError {
    /// The stable machine code of this error, one of the constants in [`code`].
    #[must_use]
    pub fn code(&self) -> &'static str {
        match self {
            Self::MissingProblem | Self::MissingField { .. } => code::MISSING_FIELD,
            Self::ConflictingProblem => code::CONFLICTING_FIELDS,
            Self::Dimension { .. } => code::INVALID_DIMENSION,
            Self::NonFinite { .. } => code::NON_FINITE,
            Self::EmptyHorizons | Self::InvalidHorizon { .. } => code::INVALID_HORIZON,
            Self::TooManyHorizons { .. } => code::TOO_MANY_HORIZONS,
            Self::InvalidDeadline { .. } => code::INVALID_DEADLINE,
        }
    }

    /// The HTTP status this error is answered with: 400 for a request that lacks (or has
    /// conflicting) fields, 422 for one that is well formed but does not fit the problem.
    #[must_use]
    pub fn http_status(&self) -> u16 {
        match self {
            Self::MissingProblem | Self::ConflictingProblem | Self::MissingField { .. } => 400,
            Self::Dimension { .. }
            | Self::NonFinite { .. }
            | Self::EmptyHorizons
            | Self::InvalidHorizon { .. }
            | Self::TooManyHorizons { .. }
            | Self::InvalidDeadline { .. } => 422,
        }
    }
}

/// `Ok` if `actual == expected`, else a [`ProtocolError::Dimension`] naming `field`.
pub(crate) fn check_len(field: &str, actual: usize, expected: usize) -> Result<(), ProtocolError> {
    if actual == expected {
        Ok(())
    } else {
        Err(ProtocolError::Dimension {
            field: field.to_owned(),
            expected,
            actual,
        })
    }
}

/// `Ok` if every entry is finite, else a [`ProtocolError::NonFinite`] naming `field[i]`.
pub(crate) fn check_finite(field: &str, values: &[f64]) -> Result<(), ProtocolError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ProtocolError::NonFinite {
            field: format!("{field}[{index}]"),
        }),
    }
}

/// Checks a matrix given as rows: `rows` rows of `cols` finite entries each.
pub(crate) fn check_matrix(
    field: &str,
    values: &crate::Rows,
    rows: usize,
    cols: usize,
) -> Result<(), ProtocolError> {
    check_len(field, values.len(), rows)?;
    for (i, row) in values.iter().enumerate() {
        // The field name is formatted only for a row that fails: this check runs on
        // every response the controller receives.
        if row.len() != cols || !row.iter().all(|x| x.is_finite()) {
            let row_field = format!("{field}[{i}]");
            check_len(&row_field, row.len(), cols)?;
            check_finite(&row_field, row)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_map_to_400_only_for_missing_or_conflicting_fields() {
        let cases = [
            (ProtocolError::MissingProblem, "missing_field", 400),
            (ProtocolError::ConflictingProblem, "conflicting_fields", 400),
            (
                ProtocolError::MissingField { field: "inputs" },
                "missing_field",
                400,
            ),
            (
                ProtocolError::Dimension {
                    field: "state".into(),
                    expected: 3,
                    actual: 2,
                },
                "invalid_dimension",
                422,
            ),
            (
                ProtocolError::NonFinite {
                    field: "state[2]".into(),
                },
                "non_finite",
                422,
            ),
            (ProtocolError::EmptyHorizons, "invalid_horizon", 422),
            (
                ProtocolError::InvalidHorizon {
                    index: 0,
                    horizon: 0,
                    max_horizon: 200,
                },
                "invalid_horizon",
                422,
            ),
            (
                ProtocolError::TooManyHorizons {
                    count: 65,
                    max_horizons: 64,
                },
                "too_many_horizons",
                422,
            ),
            (
                ProtocolError::InvalidDeadline { deadline_ms: -1.0 },
                "invalid_deadline",
                422,
            ),
        ];
        for (err, code, status) in cases {
            assert_eq!(err.code(), code, "{err}");
            assert_eq!(err.http_status(), status, "{err}");
        }
    }

    #[test]
    fn check_finite_names_the_first_bad_index() {
        assert_eq!(check_finite("state", &[0.0, 1.0]), Ok(()));
        let err = check_finite("state", &[0.0, 1.0, f64::NAN, f64::INFINITY]).unwrap_err();
        assert_eq!(err.to_string(), "state[2] is not finite");
    }

    #[test]
    fn check_matrix_names_row_and_column() {
        let ok = crate::Rows::from(vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_eq!(check_matrix("states", &ok, 2, 2), Ok(()));

        let err = check_matrix("states", &ok, 3, 2).unwrap_err();
        assert_eq!(err.to_string(), "states has length 2, expected 3");

        let ragged = crate::Rows::from(vec![vec![1.0, 2.0], vec![3.0]]);
        let err = check_matrix("states", &ragged, 2, 2).unwrap_err();
        assert_eq!(err.to_string(), "states[1] has length 1, expected 2");

        let nan = crate::Rows::from(vec![vec![1.0, 2.0], vec![3.0, f64::NEG_INFINITY]]);
        let err = check_matrix("states", &nan, 2, 2).unwrap_err();
        assert_eq!(err.to_string(), "states[1][1] is not finite");
    }
}
