//! Wire types of the MPC function: the only JSON boundary of the project.
//!
//! The function's HTTP API, with every field, status, error code, limit and the Lambda
//! event forms, is documented in `mpc-function/README.md` ("Endpoints"), whose examples
//! are executed by `mpc-function/tests/readme_api.rs`. This crate holds the types of
//! that API and the checks that do not need the problem's model.
//!
//! A request is parsed into [`SolveRequest`], which accepts any JSON object with the
//! request's fields (unknown fields are ignored), and then validated against the
//! problem it names into a [`ValidSolveRequest`], which holds only finite numbers of the
//! right dimensions:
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
//! A response is checked before its plans are used: an `optimal` result must carry
//! `horizon` rows of inputs and `horizon + 1` rows of states, all finite
//! ([`HorizonResult::validate_plan`]):
//!
//! ```
//! use mpc_protocol::{ProblemDims, SolveResponse, Status};
//!
//! let body = r#"{
//!   "request_id": "sample-17", "seq": 17, "problem": "paper-example",
//!   "fingerprint": "sha256:bd875140b3760c24cdb791099f5dfe64f76329af06ba55bfe00d7bd7fb1dd593",
//!   "results": [
//!     {"horizon": 1, "status": "infeasible", "iterations": 4, "solve_time_us": 27,
//!      "message": "no plan meets the constraints"},
//!     {"horizon": 2, "status": "optimal", "cost": 12.5, "inputs": [[-1.75], [-0.56]],
//!      "states": [[3.0, 0.15], [3.10036, -0.0156], [2.98689, -0.13423]],
//!      "iterations": 16, "solve_time_us": 53},
//!     {"horizon": 3, "status": "skipped", "iterations": 0, "solve_time_us": 0}
//!   ],
//!   "total_time_us": 124
//! }"#;
//! let response: SolveResponse = serde_json::from_str(body)?;
//! let dims = ProblemDims { states: 2, inputs: 1 };
//! for result in &response.results {
//!     result.validate_plan(dims)?; // only an optimal result has a plan to check
//! }
//! let optimal = &response.results[1];
//! assert_eq!(optimal.status, Status::Optimal);
//! assert_eq!(optimal.inputs.as_ref().unwrap()[0], [-1.75]);
//! // A plan one state short is refused, naming the field.
//! let mut short = optimal.clone();
//! short.states = Some(vec![vec![3.0, 0.15], vec![3.1, 0.0]].into());
//! assert_eq!(
//!     short.validate_plan(dims).unwrap_err().to_string(),
//!     "states has length 2, expected 3"
//! );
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
//! The function also answers a [`SolveRequest`] on the Lambda Invoke path
//! `POST /2015-03-31/functions/{name}/invocations` (any content type) and, in Lambda
//! mode, as a raw invocation event. With an API key, every route but `/health` needs
//! `Authorization: Bearer <key>`. Any status but 200 carries an [`ErrorBody`]
//! `{"error": {"code": "...", "message": "..."}}`.
//!
//! # Error codes
//!
//! Every `code` of an [`ErrorBody`] is one of the constants of [`code`]. Those of
//! validation come from [`ProtocolError::code`], with the status of
//! [`ProtocolError::http_status`]; the others are decided by the function (its HTTP
//! layer and engine):
//!
//! | code                     | status | meaning                                            | from |
//! |--------------------------|--------|----------------------------------------------------|------|
//! | `malformed_json`         | 400    | the body is not JSON                               | function |
//! | `missing_field`          | 400    | `state` or `horizons` absent, or neither `problem` nor `spec` | validation, function |
//! | `invalid_field`          | 400    | a field has the wrong JSON type                    | function |
//! | `conflicting_fields`     | 400    | both `problem` and `spec` given                    | validation |
//! | `unauthorized`           | 401    | missing or wrong bearer token                      | function |
//! | `unknown_problem`        | 404    | `problem` is not loaded                            | function |
//! | `not_found`              | 404    | no such route                                      | function |
//! | `method_not_allowed`     | 405    | the route exists, the method does not              | function |
//! | `payload_too_large`      | 413    | the body is above the function's limit (1 MiB)     | function |
//! | `unsupported_media_type` | 415    | `/v1/solve` without `Content-Type: application/json` | function |
//! | `invalid_dimension`      | 422    | `state` or `reference` length is not `n`           | validation |
//! | `non_finite`             | 422    | a NaN or infinite entry, e.g. `state[2]`           | validation, function |
//! | `invalid_horizon`        | 422    | `horizons` empty, or an entry 0 or above the limit | validation, function |
//! | `too_many_horizons`      | 422    | more entries in `horizons` than the limit          | validation |
//! | `invalid_deadline`       | 422    | `deadline_ms` negative or not finite               | validation |
//! | `invalid_spec`           | 422    | the inline `spec` is not a valid problem           | function |
//! | `invalid_reference`      | 422    | `reference` is not an equilibrium of the model     | function |
//! | `internal`               | 500    | a bug in the function                              | function |
//! | `timeout`                | 503    | past the function's server-side time limit         | function |
//! | `overloaded`             | 503    | too many costly designs or solves queued; retry later | function |
//!
//! Malformed JSON and missing required fields (`state`, `horizons`) fail earlier, in
//! `serde_json`, and are the HTTP layer's to answer (400); so are numbers that JSON
//! cannot hold (`NaN`, `1e400`: 422 `non_finite`) and horizons that are not `u32`
//! (422 `invalid_horizon`).
//!
//! # Limits
//!
//! [`Limits`] bounds one request: at most [`Limits::DEFAULT_MAX_HORIZONS`] (64)
//! horizons, each at most [`Limits::DEFAULT_MAX_HORIZON`] (200), by default; the
//! function's flags `--max-horizons` and `--max-horizon` change them.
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
