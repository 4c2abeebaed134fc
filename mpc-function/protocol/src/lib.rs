//! Wire types of the MPC function: the only JSON boundary of the project.
//!
//! A request is parsed into [`SolveRequest`], which accepts anything shaped like the
//! contract (extra fields are ignored), and then validated against the problem it names
//! into a [`ValidSolveRequest`], which holds only finite numbers of the right dimensions:
//!
//! ```
//! use mpc_protocol::{Limits, ProblemDims, ProblemRef, SolveRequest, ValidSolveRequest};
//!
//! let body = r#"{
//!   "problem": "ball-and-beam",
//!   "state": [0.1, 0.0, 0.0],
//!   "reference": [0.52, 0.0, 0.0],
//!   "horizons": [6, 7, 8, 22],
//!   "deadline_ms": 45,
//!   "request_id": "any string, echoed",
//!   "seq": 42
//! }"#;
//! let request: SolveRequest = serde_json::from_str(body)?;
//! assert_eq!(request.problem_ref()?, ProblemRef::Named("ball-and-beam"));
//!
//! // The caller looks the problem up, then validates the numbers against its dimensions.
//! let dims = ProblemDims { states: 3, inputs: 1 };
//! let valid = ValidSolveRequest::try_from((&request, dims, Limits::default()))?;
//! assert_eq!(valid.horizons(), &[6, 7, 8, 22]);
//! assert_eq!(valid.deadline_ms(), Some(45.0));
//!
//! // A bad request is rejected with a message that names the field, and a stable code.
//! let short = SolveRequest { state: vec![0.1, 0.0], ..request };
//! let err = short.validate(dims, Limits::default()).unwrap_err();
//! assert_eq!(err.to_string(), "state has length 2, expected 3");
//! assert_eq!((err.code(), err.http_status()), ("invalid_dimension", 422));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Endpoints
//!
//! | method and path          | request          | 200 response         |
//! |--------------------------|------------------|----------------------|
//! | `GET` [`path::HEALTH`]   |                  | [`HealthResponse`]   |
//! | `GET` [`path::PROBLEMS`] |                  | [`ProblemsResponse`] |
//! | `POST` [`path::SOLVE`]   | [`SolveRequest`] | [`SolveResponse`]    |
//!
//! Any other status carries an [`ErrorBody`] `{"error": {"code": "...", "message": "..."}}`.
//!
//! # Errors of validation
//!
//! [`ProtocolError::code`] is the machine-readable `code` of the [`ErrorBody`] and
//! [`ProtocolError::http_status`] the status it is answered with:
//!
//! | code                    | status | meaning                                            |
//! |-------------------------|--------|----------------------------------------------------|
//! | `missing_field`         | 400    | neither `problem` nor `spec` given                 |
//! | `conflicting_fields`    | 400    | both `problem` and `spec` given                    |
//! | `invalid_dimension`     | 422    | `state` or `reference` length is not `n`           |
//! | `non_finite`            | 422    | a NaN or infinite entry, e.g. `state[2]`           |
//! | `invalid_horizon`       | 422    | `horizons` empty, or an entry 0 or above the limit |
//! | `too_many_horizons`     | 422    | more entries in `horizons` than the limit          |
//! | `invalid_deadline`      | 422    | `deadline_ms` negative or not finite               |
//!
//! Malformed JSON and missing required fields (`state`, `horizons`) fail earlier, in
//! `serde_json`, and are the HTTP layer's to answer (400).
//!
//! # Units
//!
//! Times carry their unit in the name: `deadline_ms` (milliseconds), `solve_time_us` and
//! `total_time_us` (microseconds). `dt` of a [`ProblemSummary`] is the sample period in
//! seconds, named as in the problem spec. States, inputs and references are absolute
//! values in the units of the problem's model, never deviations.

mod error;
mod request;
mod response;
mod rows;

pub use error::{ProtocolError, code};
pub use request::{Limits, ProblemDims, ProblemRef, SolveRequest, ValidSolveRequest};
pub use response::{
    ErrorBody, ErrorDetail, HealthResponse, HorizonResult, ProblemSummary, ProblemsResponse,
    SolveResponse, Status,
};
pub use rows::{Iter as RowsIter, Rows};

/// Paths of the function's endpoints, relative to its base URL.
pub mod path {
    /// `GET`: liveness, answered with a [`HealthResponse`](crate::HealthResponse).
    pub const HEALTH: &str = "/health";
    /// `GET`: the loaded problems, answered with a [`ProblemsResponse`](crate::ProblemsResponse).
    pub const PROBLEMS: &str = "/v1/problems";
    /// `POST` a [`SolveRequest`](crate::SolveRequest), answered with a
    /// [`SolveResponse`](crate::SolveResponse).
    pub const SOLVE: &str = "/v1/solve";
}
