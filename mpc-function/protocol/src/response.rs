//! Responses of the function: solve results, errors, health and the problem list.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::ProtocolError;
use crate::Rows;
use crate::error::check_matrix;
use crate::request::ProblemDims;

/// 200 body of `POST /v1/solve`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveResponse {
    /// The request's `request_id`, echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// The request's `seq`, echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// Name of the problem solved (the spec's `name` for an inline spec).
    pub problem: String,
    /// Fingerprint of the spec solved (`sha256:` and 64 hex digits, see
    /// [`crate::SolveRequest::fingerprint`]). A client compares it with its own and
    /// discards the results of a response made for another spec. Absent from
    /// functions that predate it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    /// One result per requested horizon, in the order of the request's `horizons`.
    pub results: Vec<HorizonResult>,
    /// Wall time spent in the handler, in microseconds.
    pub total_time_us: u64,
}

/// Outcome of the MPC for one horizon `N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Solved; `cost`, `inputs` and `states` are present.
    Optimal,
    /// No input sequence satisfies the constraints from this state.
    Infeasible,
    /// Not attempted: the deadline was spent before this horizon's turn.
    Skipped,
    /// Solver trouble (numerics, iteration limit); `message` says what.
    Failed,
}

impl Status {
    /// The wire name: `optimal`, `infeasible`, `skipped` or `failed`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Optimal => "optimal",
            Self::Infeasible => "infeasible",
            Self::Skipped => "skipped",
            Self::Failed => "failed",
        }
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Result for one horizon of a [`SolveResponse`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HorizonResult {
    /// The horizon `N`.
    pub horizon: u32,
    /// Outcome of the solve.
    pub status: Status,
    /// Optimal cost of eq. (1) (no factor 1/2), in deviations from the reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
    /// Optimal inputs `u_0 .. u_{N-1}`: `N` rows of length `m`, absolute values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Rows>,
    /// Predicted states `x_0 .. x_N`: `N + 1` rows of length `n`, absolute values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub states: Option<Rows>,
    /// Solver iterations spent (0 if skipped).
    pub iterations: u32,
    /// Wall time of this solve, in microseconds (0 if skipped).
    pub solve_time_us: u64,
    /// Why the solve failed, for humans.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

impl HorizonResult {
    /// Checks that an optimal result carries a usable plan: `inputs` has `horizon` rows of
    /// `dims.inputs` entries, `states` has `horizon + 1` rows of `dims.states` entries, and
    /// these and `cost` (if given) are finite. Results of any other status carry no plan
    /// to check and pass.
    ///
    /// # Errors
    ///
    /// [`ProtocolError::MissingField`] if `inputs` or `states` is absent,
    /// [`ProtocolError::Dimension`] or [`ProtocolError::NonFinite`] naming the entry.
    pub fn validate_plan(&self, dims: ProblemDims) -> Result<(), ProtocolError> {
        if self.status != Status::Optimal {
            return Ok(());
        }
        if let Some(cost) = self.cost {
            if !cost.is_finite() {
                return Err(ProtocolError::NonFinite {
                    field: "cost".to_owned(),
                });
            }
        }
        let horizon = usize::try_from(self.horizon).unwrap_or(usize::MAX);
        let inputs = self
            .inputs
            .as_ref()
            .ok_or(ProtocolError::MissingField { field: "inputs" })?;
        check_matrix("inputs", inputs, horizon, dims.inputs)?;
        let states = self
            .states
            .as_ref()
            .ok_or(ProtocolError::MissingField { field: "states" })?;
        check_matrix("states", states, horizon.saturating_add(1), dims.states)
    }
}

/// Body of every non-2xx response: `{"error": {"code": "...", "message": "..."}}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// What went wrong.
    pub error: ErrorDetail,
}

/// The `error` object of an [`ErrorBody`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorDetail {
    /// Stable machine code, e.g. `invalid_dimension` (see [`crate::code`]).
    pub code: String,
    /// Human-readable explanation naming the offending field.
    pub message: String,
}

impl ErrorBody {
    /// An error body with the given code and message.
    #[must_use]
    pub fn new(code: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            error: ErrorDetail {
                code: code.into(),
                message: message.into(),
            },
        }
    }
}

impl From<&ProtocolError> for ErrorBody {
    fn from(err: &ProtocolError) -> Self {
        Self::new(err.code(), err.to_string())
    }
}

/// 200 body of `GET /health`: `{"status": "ok"}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HealthResponse {
    /// `ok` when the function is serving.
    pub status: String,
}

impl HealthResponse {
    /// The `status` of a healthy function.
    pub const OK: &str = "ok";

    /// `{"status": "ok"}`.
    #[must_use]
    pub fn ok() -> Self {
        Self {
            status: Self::OK.to_owned(),
        }
    }

    /// Whether `status` is `ok`.
    #[must_use]
    pub fn is_ok(&self) -> bool {
        self.status == Self::OK
    }
}

/// 200 body of `GET /v1/problems`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProblemsResponse {
    /// Every loaded problem.
    pub problems: Vec<ProblemSummary>,
}

/// One loaded problem, as listed by `GET /v1/problems`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProblemSummary {
    /// Name to put in a request's `problem`.
    pub name: String,
    /// Number of states `n`.
    pub states: usize,
    /// Number of inputs `m`.
    pub inputs: usize,
    /// Number of measured outputs (rows of `C`).
    pub outputs: usize,
    /// Sample period in seconds (the spec's `dt`).
    pub dt: f64,
    /// Terminal constraint: `invariant` or `none`.
    pub terminal: String,
    /// Free text about the problem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    const DIMS: ProblemDims = ProblemDims {
        states: 2,
        inputs: 1,
    };

    fn optimal(horizon: u32) -> HorizonResult {
        let n = usize::try_from(horizon).unwrap();
        HorizonResult {
            horizon,
            status: Status::Optimal,
            cost: Some(12.3),
            inputs: Some(vec![vec![0.5]; n].into()),
            states: Some(vec![vec![0.1, 0.0]; n + 1].into()),
            iterations: 11,
            solve_time_us: 96,
            message: None,
        }
    }

    #[test]
    fn documented_example_response_parses() {
        let body = r#"{
          "request_id": "r-1", "seq": 42, "problem": "paper-example",
          "results": [
            {"horizon": 6, "status": "infeasible", "iterations": 9, "solve_time_us": 85},
            {"horizon": 2, "status": "optimal", "cost": 12.3,
             "inputs": [[0.5], [0.25]],
             "states": [[0.1, 0.0], [0.2, 0.0], [0.3, 0.0]],
             "iterations": 11, "solve_time_us": 96},
            {"horizon": 9, "status": "skipped", "iterations": 0, "solve_time_us": 0},
            {"horizon": 3, "status": "failed", "iterations": 50, "solve_time_us": 400,
             "message": "iteration limit"}
          ],
          "total_time_us": 700,
          "extra": "ignored"
        }"#;
        let response: SolveResponse = serde_json::from_str(body).unwrap();
        assert_eq!(response.seq, Some(42));
        let statuses: Vec<Status> = response.results.iter().map(|r| r.status).collect();
        assert_eq!(
            statuses,
            [
                Status::Infeasible,
                Status::Optimal,
                Status::Skipped,
                Status::Failed
            ]
        );
        for result in &response.results {
            result.validate_plan(DIMS).unwrap();
        }
        assert_eq!(
            response.results[3].message.as_deref(),
            Some("iteration limit")
        );
    }

    #[test]
    fn status_is_lowercase_on_the_wire() {
        for status in [
            Status::Optimal,
            Status::Infeasible,
            Status::Skipped,
            Status::Failed,
        ] {
            let json = serde_json::to_string(&status).unwrap();
            assert_eq!(json, format!("\"{status}\""));
            assert_eq!(serde_json::from_str::<Status>(&json).unwrap(), status);
        }
        assert!(serde_json::from_str::<Status>("\"Optimal\"").is_err());
    }

    #[test]
    fn infeasible_result_omits_absent_fields() {
        let result = HorizonResult {
            horizon: 6,
            status: Status::Infeasible,
            cost: None,
            inputs: None,
            states: None,
            iterations: 9,
            solve_time_us: 85,
            message: None,
        };
        assert_eq!(
            serde_json::to_string(&result).unwrap(),
            r#"{"horizon":6,"status":"infeasible","iterations":9,"solve_time_us":85}"#
        );
    }

    #[test]
    fn validate_plan_accepts_a_consistent_plan() {
        assert_eq!(optimal(3).validate_plan(DIMS), Ok(()));
        let without_cost = HorizonResult {
            cost: None,
            ..optimal(3)
        };
        assert_eq!(without_cost.validate_plan(DIMS), Ok(()));
    }

    #[test]
    fn validate_plan_rejects_wrong_row_counts() {
        let short = HorizonResult {
            inputs: Some(vec![vec![0.5]; 2].into()),
            ..optimal(3)
        };
        assert_eq!(
            short.validate_plan(DIMS).unwrap_err().to_string(),
            "inputs has length 2, expected 3"
        );
        let long = HorizonResult {
            states: Some(vec![vec![0.1, 0.0]; 3].into()),
            ..optimal(3)
        };
        assert_eq!(
            long.validate_plan(DIMS).unwrap_err().to_string(),
            "states has length 3, expected 4"
        );
    }

    #[test]
    fn validate_plan_rejects_wrong_row_lengths() {
        let mut wide = optimal(3);
        if let Some(inputs) = wide.inputs.as_mut() {
            let mut rows = inputs.to_vecs();
            rows[1] = vec![0.5, 0.5];
            *inputs = rows.into();
        }
        assert_eq!(
            wide.validate_plan(DIMS).unwrap_err().to_string(),
            "inputs[1] has length 2, expected 1"
        );
    }

    #[test]
    fn validate_plan_rejects_non_finite_entries() {
        let mut nan = optimal(3);
        if let Some(states) = nan.states.as_mut() {
            states[3][1] = f64::NAN;
        }
        let err = nan.validate_plan(DIMS).unwrap_err();
        assert_eq!(err.to_string(), "states[3][1] is not finite");
        assert_eq!(err.code(), "non_finite");

        let infinite_cost = HorizonResult {
            cost: Some(f64::INFINITY),
            ..optimal(3)
        };
        assert_eq!(
            infinite_cost.validate_plan(DIMS).unwrap_err().to_string(),
            "cost is not finite"
        );
    }

    #[test]
    fn validate_plan_requires_inputs_and_states_when_optimal() {
        let no_inputs = HorizonResult {
            inputs: None,
            ..optimal(3)
        };
        assert_eq!(
            no_inputs.validate_plan(DIMS),
            Err(ProtocolError::MissingField { field: "inputs" })
        );
        let no_states = HorizonResult {
            states: None,
            ..optimal(3)
        };
        assert_eq!(
            no_states.validate_plan(DIMS),
            Err(ProtocolError::MissingField { field: "states" })
        );
    }

    #[test]
    fn validate_plan_ignores_results_without_a_plan() {
        for status in [Status::Infeasible, Status::Skipped, Status::Failed] {
            let result = HorizonResult {
                status,
                cost: None,
                inputs: None,
                states: None,
                ..optimal(3)
            };
            assert_eq!(result.validate_plan(DIMS), Ok(()));
        }
    }

    #[test]
    fn error_body_carries_code_and_message() {
        let err = ProtocolError::NonFinite {
            field: "state[2]".into(),
        };
        let body = ErrorBody::from(&err);
        assert_eq!(
            serde_json::to_string(&body).unwrap(),
            r#"{"error":{"code":"non_finite","message":"state[2] is not finite"}}"#
        );
    }

    #[test]
    fn health_is_ok() {
        assert_eq!(
            serde_json::to_string(&HealthResponse::ok()).unwrap(),
            r#"{"status":"ok"}"#
        );
        assert!(HealthResponse::ok().is_ok());
    }

    #[test]
    fn problem_summary_omits_absent_description() {
        let summary = ProblemSummary {
            name: "paper-example".into(),
            states: 2,
            inputs: 1,
            outputs: 2,
            dt: 0.05,
            terminal: "invariant".into(),
            description: None,
        };
        let json = serde_json::to_string(&ProblemsResponse {
            problems: vec![summary],
        })
        .unwrap();
        assert_eq!(
            json,
            r#"{"problems":[{"name":"paper-example","states":2,"inputs":1,"outputs":2,"dt":0.05,"terminal":"invariant"}]}"#
        );
    }
}
