//! `POST /v1/solve` request, as sent and as validated.

use serde::{Deserialize, Serialize};

use crate::Rows;
use crate::error::{ProtocolError, check_finite, check_len, check_matrix};

/// Body of `POST /v1/solve`, as it arrives: parsed, not yet checked.
///
/// Unknown fields are ignored, so that newer clients can talk to older functions.
/// Validate with [`SolveRequest::validate`] (or [`ValidSolveRequest::try_from`]) once the
/// problem is known, or [`SolveRequest::validate_linear`] when its model is linear.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SolveRequest {
    /// Name of a loaded problem (catalog or `--problems`). Exactly one of `problem` and
    /// `spec` is given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
    /// An inline problem spec, in the JSON form of the spec format (`plant-model/README.md`);
    /// opaque to this crate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spec: Option<serde_json::Value>,
    /// Current (estimated) state `x0`, length `n`.
    pub state: Vec<f64>,
    /// State set-point `r`, length `n`; absent means the origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<Vec<f64>>,
    /// Horizons `N` to solve, in the order results are wanted.
    pub horizons: Vec<u32>,
    /// Time budget in milliseconds; a horizon whose solve cannot start within it is skipped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_ms: Option<f64>,
    /// Echoed in the response.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_id: Option<String>,
    /// Echoed in the response.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// Fingerprint of the spec the client was built from
    /// (`plant_model::ProblemSpec::fingerprint`: `sha256:` and 64 hex digits). The
    /// function does not act on it: it answers with the fingerprint of the spec it
    /// solved ([`crate::SolveResponse::fingerprint`]) and the client compares the two.
    /// Optional, so that clients that predate it keep working.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fingerprint: Option<String>,
    /// An initial guess for the nonlinear MPC of a spec with `dynamics`: absolute input
    /// rows, `m` each, 1 to `max_horizon` of them (e.g. the client's last plan shifted
    /// by one sample). Each horizon's SQP starts from its rows for the stages they cover
    /// (the LQR after them) instead of the linear MPC's plan; the answer is the same
    /// without it, to the SQP's tolerance (a different start can in principle find
    /// another local optimum). Ignored for a linear spec, whose QP needs no start: only
    /// its size is checked there, at most `max_horizon` rows, as for every spec (it is
    /// untrusted input); the lengths and numbers of its rows are checked only where they
    /// are used ([`SolveRequest::validate_linear`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_inputs: Option<Rows>,
}

/// Which problem a [`SolveRequest`] is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProblemRef<'a> {
    /// A loaded problem, by name.
    Named(&'a str),
    /// An inline spec, still to be parsed by the problem crate.
    Inline(&'a serde_json::Value),
}

impl SolveRequest {
    /// The problem this request is for.
    ///
    /// # Errors
    ///
    /// [`ProtocolError::MissingProblem`] if neither `problem` nor `spec` is given,
    /// [`ProtocolError::ConflictingProblem`] if both are.
    pub fn problem_ref(&self) -> Result<ProblemRef<'_>, ProtocolError> {
        match (&self.problem, &self.spec) {
            (Some(name), None) => Ok(ProblemRef::Named(name)),
            (None, Some(spec)) => Ok(ProblemRef::Inline(spec)),
            (None, None) => Err(ProtocolError::MissingProblem),
            (Some(_), Some(_)) => Err(ProtocolError::ConflictingProblem),
        }
    }

    /// Checks this request against the dimensions of its problem and the function's
    /// limits, for a problem that uses `initial_inputs` (a spec with nonlinear
    /// `dynamics`): 1 to `max_horizon` rows of `m` finite numbers, if given.
    ///
    /// # Errors
    ///
    /// The first [`ProtocolError`] found, checking in this order: `problem`/`spec`,
    /// `state`, `reference`, `horizons`, `deadline_ms`, `initial_inputs`.
    pub fn validate(
        &self,
        dims: ProblemDims,
        limits: Limits,
    ) -> Result<ValidSolveRequest, ProtocolError> {
        ValidSolveRequest::try_from((self, dims, limits))
    }

    /// As [`SolveRequest::validate`], for a problem with a linear model, which ignores
    /// `initial_inputs` (its QP needs no start): only their size is checked, at most
    /// `max_horizon` rows as for every problem, since they are untrusted input; the
    /// rows' lengths and numbers are not (an empty list, rows of another length or a
    /// non-finite number are accepted and ignored), and the valid request holds none.
    ///
    /// # Errors
    ///
    /// As [`SolveRequest::validate`]; for `initial_inputs` only more than `max_horizon`
    /// rows.
    pub fn validate_linear(
        &self,
        dims: ProblemDims,
        limits: Limits,
    ) -> Result<ValidSolveRequest, ProtocolError> {
        validated(self, dims, limits, Start::Ignored)
    }
}

/// What a problem does with a request's `initial_inputs`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Start {
    /// The nonlinear MPC starts from them: they must fit the problem.
    Used,
    /// A linear problem ignores them: only their size is bounded.
    Ignored,
}

/// Sizes of a problem: `n` states and `m` inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProblemDims {
    /// Number of states `n`.
    pub states: usize,
    /// Number of inputs `m`.
    pub inputs: usize,
}

/// What the function accepts per request; bounds its work for one request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest horizon `N` allowed.
    pub max_horizon: u32,
    /// Largest number of horizons in one request.
    pub max_horizons: usize,
}

impl Limits {
    /// Default of [`Limits::max_horizon`].
    pub const DEFAULT_MAX_HORIZON: u32 = 200;
    /// Default of [`Limits::max_horizons`].
    pub const DEFAULT_MAX_HORIZONS: usize = 64;
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_horizon: Self::DEFAULT_MAX_HORIZON,
            max_horizons: Self::DEFAULT_MAX_HORIZONS,
        }
    }
}

/// A [`SolveRequest`] whose numbers fit its problem: `state` (and `reference`, if any)
/// has `n` finite entries, `horizons` holds 1 to `max_horizons` entries each in
/// `1..=max_horizon`, and `deadline_ms` is finite and non-negative.
///
/// Only built by validation, so holding one is proof of these invariants. Which problem
/// it is for comes from [`SolveRequest::problem_ref`], checked again here.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidSolveRequest {
    state: Vec<f64>,
    reference: Option<Vec<f64>>,
    horizons: Vec<u32>,
    deadline_ms: Option<f64>,
    request_id: Option<String>,
    seq: Option<u64>,
    initial_inputs: Option<Rows>,
}

impl ValidSolveRequest {
    /// Current state `x0`, `n` finite entries.
    #[must_use]
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// State set-point, `n` finite entries; `None` means the origin.
    #[must_use]
    pub fn reference(&self) -> Option<&[f64]> {
        self.reference.as_deref()
    }

    /// Horizons to solve, in request order; each in `1..=max_horizon`.
    #[must_use]
    pub fn horizons(&self) -> &[u32] {
        &self.horizons
    }

    /// Time budget in milliseconds, finite and `>= 0`.
    #[must_use]
    pub fn deadline_ms(&self) -> Option<f64> {
        self.deadline_ms
    }

    /// Identifier to echo in the response.
    #[must_use]
    pub fn request_id(&self) -> Option<&str> {
        self.request_id.as_deref()
    }

    /// Sequence number to echo in the response.
    #[must_use]
    pub fn seq(&self) -> Option<u64> {
        self.seq
    }

    /// The initial guess of input rows, 1 to `max_horizon` rows of `m` finite entries;
    /// always `None` when validated for a linear problem
    /// ([`SolveRequest::validate_linear`]), which ignores them.
    #[must_use]
    pub fn initial_inputs(&self) -> Option<&Rows> {
        self.initial_inputs.as_ref()
    }
}

/// [`SolveRequest::validate`]: the request for a problem that uses `initial_inputs`.
impl TryFrom<(&SolveRequest, ProblemDims, Limits)> for ValidSolveRequest {
    type Error = ProtocolError;

    fn try_from(
        (request, dims, limits): (&SolveRequest, ProblemDims, Limits),
    ) -> Result<Self, Self::Error> {
        validated(request, dims, limits, Start::Used)
    }
}

fn validated(
    request: &SolveRequest,
    dims: ProblemDims,
    limits: Limits,
    start: Start,
) -> Result<ValidSolveRequest, ProtocolError> {
    request.problem_ref()?;

    check_len("state", request.state.len(), dims.states)?;
    check_finite("state", &request.state)?;

    if let Some(reference) = &request.reference {
        check_len("reference", reference.len(), dims.states)?;
        check_finite("reference", reference)?;
    }

    let count = request.horizons.len();
    if count == 0 {
        return Err(ProtocolError::EmptyHorizons);
    }
    if count > limits.max_horizons {
        return Err(ProtocolError::TooManyHorizons {
            count,
            max_horizons: limits.max_horizons,
        });
    }
    if let Some((index, &horizon)) = request
        .horizons
        .iter()
        .enumerate()
        .find(|&(_, &h)| h == 0 || h > limits.max_horizon)
    {
        return Err(ProtocolError::InvalidHorizon {
            index,
            horizon,
            max_horizon: limits.max_horizon,
        });
    }

    if let Some(deadline_ms) = request.deadline_ms {
        if !(deadline_ms.is_finite() && deadline_ms >= 0.0) {
            return Err(ProtocolError::InvalidDeadline { deadline_ms });
        }
    }

    let max_rows = limits.max_horizon as usize;
    let initial_inputs = match (&request.initial_inputs, start) {
        (None, _) => None,
        (Some(rows), Start::Used) => {
            check_matrix(
                "initial_inputs",
                rows,
                rows.len().clamp(1, max_rows),
                dims.inputs,
            )?;
            Some(rows.clone())
        }
        (Some(rows), Start::Ignored) => {
            if rows.len() > max_rows {
                check_len("initial_inputs", rows.len(), max_rows)?;
            }
            None
        }
    };

    Ok(ValidSolveRequest {
        state: request.state.clone(),
        reference: request.reference.clone(),
        horizons: request.horizons.clone(),
        deadline_ms: request.deadline_ms,
        request_id: request.request_id.clone(),
        seq: request.seq,
        initial_inputs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DIMS: ProblemDims = ProblemDims {
        states: 3,
        inputs: 1,
    };

    fn request() -> SolveRequest {
        SolveRequest {
            problem: Some("ball-and-beam".into()),
            state: vec![0.1, 0.0, 0.0],
            reference: Some(vec![0.52, 0.0, 0.0]),
            horizons: vec![6, 7, 8, 22],
            deadline_ms: Some(45.0),
            request_id: Some("r-1".into()),
            seq: Some(42),
            ..SolveRequest::default()
        }
    }

    fn rejection(request: &SolveRequest) -> (String, &'static str) {
        match request.validate(DIMS, Limits::default()) {
            Ok(valid) => panic!("accepted {valid:?}"),
            Err(err) => (err.to_string(), err.code()),
        }
    }

    #[test]
    fn documented_example_parses_and_validates() {
        let body = r#"{
          "problem": "ball-and-beam",
          "state": [0.1, 0.0, 0.0],
          "reference": [0.52, 0.0, 0.0],
          "horizons": [6, 7, 8, 22],
          "deadline_ms": 45,
          "request_id": "r-1",
          "seq": 42
        }"#;
        let parsed: SolveRequest = serde_json::from_str(body).unwrap();
        assert_eq!(parsed, request());

        let valid = parsed.validate(DIMS, Limits::default()).unwrap();
        assert_eq!(valid.state(), &[0.1, 0.0, 0.0]);
        assert_eq!(valid.reference(), Some(&[0.52, 0.0, 0.0][..]));
        assert_eq!(valid.horizons(), &[6, 7, 8, 22]);
        assert_eq!(valid.deadline_ms(), Some(45.0));
        assert_eq!(valid.request_id(), Some("r-1"));
        assert_eq!(valid.seq(), Some(42));
    }

    #[test]
    fn unknown_fields_are_ignored() {
        let body = r#"{"problem": "p", "state": [1], "horizons": [1], "future_flag": true}"#;
        let parsed: SolveRequest = serde_json::from_str(body).unwrap();
        assert_eq!(parsed.problem.as_deref(), Some("p"));
    }

    #[test]
    fn missing_required_fields_fail_in_serde() {
        let err = serde_json::from_str::<SolveRequest>(r#"{"problem": "p", "horizons": [1]}"#)
            .unwrap_err();
        assert!(err.to_string().contains("missing field `state`"), "{err}");
        let err =
            serde_json::from_str::<SolveRequest>(r#"{"problem": "p", "state": [1]}"#).unwrap_err();
        assert!(
            err.to_string().contains("missing field `horizons`"),
            "{err}"
        );
    }

    #[test]
    fn absent_options_are_not_serialized() {
        let minimal = SolveRequest {
            problem: Some("p".into()),
            state: vec![1.0],
            horizons: vec![1],
            ..SolveRequest::default()
        };
        let json = serde_json::to_string(&minimal).unwrap();
        assert_eq!(json, r#"{"problem":"p","state":[1.0],"horizons":[1]}"#);
    }

    #[test]
    fn inline_spec_is_accepted_instead_of_a_name() {
        let spec = serde_json::json!({"name": "inline", "dt": 0.1});
        let inline = SolveRequest {
            problem: None,
            spec: Some(spec.clone()),
            ..request()
        };
        assert_eq!(inline.problem_ref(), Ok(ProblemRef::Inline(&spec)));
        assert!(inline.validate(DIMS, Limits::default()).is_ok());
    }

    #[test]
    fn problem_and_spec_are_exclusive() {
        let neither = SolveRequest {
            problem: None,
            ..request()
        };
        let (message, code) = rejection(&neither);
        assert_eq!(code, "missing_field");
        assert!(message.contains("`problem`") && message.contains("`spec`"));

        let both = SolveRequest {
            spec: Some(serde_json::json!({})),
            ..request()
        };
        let (message, code) = rejection(&both);
        assert_eq!(code, "conflicting_fields");
        assert!(message.contains("`problem`") && message.contains("`spec`"));
    }

    #[test]
    fn state_of_wrong_length_is_rejected() {
        let bad = SolveRequest {
            state: vec![0.0; 4],
            ..request()
        };
        assert_eq!(
            rejection(&bad),
            ("state has length 4, expected 3".into(), "invalid_dimension")
        );
    }

    #[test]
    fn non_finite_state_is_rejected_by_index() {
        let bad = SolveRequest {
            state: vec![0.0, 0.0, f64::NAN],
            ..request()
        };
        assert_eq!(
            rejection(&bad),
            ("state[2] is not finite".into(), "non_finite")
        );
    }

    #[test]
    fn reference_is_checked_like_the_state() {
        let short = SolveRequest {
            reference: Some(vec![0.0]),
            ..request()
        };
        assert_eq!(
            rejection(&short),
            (
                "reference has length 1, expected 3".into(),
                "invalid_dimension"
            )
        );
        let infinite = SolveRequest {
            reference: Some(vec![f64::INFINITY, 0.0, 0.0]),
            ..request()
        };
        assert_eq!(
            rejection(&infinite),
            ("reference[0] is not finite".into(), "non_finite")
        );
        let absent = SolveRequest {
            reference: None,
            ..request()
        };
        assert!(absent.validate(DIMS, Limits::default()).is_ok());
    }

    #[test]
    fn horizons_are_bounded() {
        let empty = SolveRequest {
            horizons: vec![],
            ..request()
        };
        assert_eq!(
            rejection(&empty),
            ("horizons must not be empty".into(), "invalid_horizon")
        );

        let zero = SolveRequest {
            horizons: vec![5, 0],
            ..request()
        };
        assert_eq!(
            rejection(&zero),
            (
                "horizons[1] is 0, expected 1..=200".into(),
                "invalid_horizon"
            )
        );

        let above = SolveRequest {
            horizons: vec![201],
            ..request()
        };
        assert_eq!(
            rejection(&above),
            (
                "horizons[0] is 201, expected 1..=200".into(),
                "invalid_horizon"
            )
        );

        let at_max = SolveRequest {
            horizons: vec![1, 200],
            ..request()
        };
        assert!(at_max.validate(DIMS, Limits::default()).is_ok());
    }

    #[test]
    fn number_of_horizons_is_bounded() {
        let limits = Limits {
            max_horizon: 10,
            max_horizons: 2,
        };
        let three = SolveRequest {
            horizons: vec![1, 2, 3],
            ..request()
        };
        let err = three.validate(DIMS, limits).unwrap_err();
        assert_eq!(err.code(), "too_many_horizons");
        assert_eq!(
            err.to_string(),
            "horizons has 3 entries, at most 2 are allowed"
        );
        let two = SolveRequest {
            horizons: vec![1, 10],
            ..request()
        };
        assert!(two.validate(DIMS, limits).is_ok());
    }

    #[test]
    fn deadline_must_be_finite_and_non_negative() {
        for deadline_ms in [-1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let bad = SolveRequest {
                deadline_ms: Some(deadline_ms),
                ..request()
            };
            let (message, code) = rejection(&bad);
            assert_eq!(code, "invalid_deadline");
            assert!(message.starts_with("deadline_ms is "), "{message}");
        }
        for deadline_ms in [None, Some(0.0), Some(1e6)] {
            let ok = SolveRequest {
                deadline_ms,
                ..request()
            };
            assert!(ok.validate(DIMS, Limits::default()).is_ok());
        }
    }

    #[test]
    fn initial_inputs_are_rows_of_m_finite_inputs_up_to_the_longest_horizon() {
        let with = |rows: Vec<Vec<f64>>| SolveRequest {
            initial_inputs: Some(Rows::from(rows)),
            ..request()
        };
        let ok = with(vec![vec![1.0], vec![-2.0]]).validate(DIMS, Limits::default());
        assert_eq!(ok.unwrap().initial_inputs().map(Rows::len), Some(2));
        for (rows, field) in [
            (
                vec![vec![1.0, 2.0]],
                "initial_inputs[0] has length 2, expected 1",
            ),
            (
                vec![vec![0.0], vec![f64::NAN]],
                "initial_inputs[1][0] is not finite",
            ),
            (vec![], "initial_inputs has length 0, expected 1"),
        ] {
            let (message, _) = rejection(&with(rows));
            assert_eq!(message, field);
        }
        let limits = Limits {
            max_horizon: 3,
            ..Limits::default()
        };
        let short = |rows| SolveRequest {
            horizons: vec![1, 3],
            ..with(rows)
        };
        let err = short(vec![vec![0.0]; 4])
            .validate(DIMS, limits)
            .unwrap_err();
        assert_eq!(err.to_string(), "initial_inputs has length 4, expected 3");
        assert!(short(vec![vec![0.0]; 3]).validate(DIMS, limits).is_ok());
        let none = request().validate(DIMS, Limits::default()).unwrap();
        assert!(none.initial_inputs().is_none());
    }

    #[test]
    fn a_linear_problem_ignores_initial_inputs_and_bounds_only_their_size() {
        let with = |rows: Vec<Vec<f64>>| SolveRequest {
            initial_inputs: Some(Rows::from(rows)),
            ..request()
        };
        let limits = Limits {
            max_horizon: 3,
            ..Limits::default()
        };
        let short = |rows| SolveRequest {
            horizons: vec![1, 3],
            ..with(rows)
        };
        // What `validate` refuses for a problem that uses them, a linear one ignores.
        for rows in [
            vec![vec![1.0, 2.0]],
            vec![vec![0.0], vec![f64::NAN]],
            vec![vec![0.0], vec![]],
            vec![],
            vec![vec![f64::INFINITY; 5]; 3],
        ] {
            let request = short(rows.clone());
            assert!(request.validate(DIMS, limits).is_err(), "{rows:?}");
            let valid = request.validate_linear(DIMS, limits).unwrap();
            assert!(valid.initial_inputs().is_none(), "{rows:?}");
            assert_eq!(
                valid,
                short(vec![vec![0.0]])
                    .validate_linear(DIMS, limits)
                    .unwrap()
            );
        }
        // Rows that fit are ignored too.
        let fits = short(vec![vec![0.5]; 3]);
        assert!(
            fits.validate(DIMS, limits)
                .unwrap()
                .initial_inputs()
                .is_some()
        );
        assert!(
            fits.validate_linear(DIMS, limits)
                .unwrap()
                .initial_inputs()
                .is_none()
        );
        // Their number is bounded for every problem: the same error either way.
        let long = short(vec![vec![0.0]; 4]);
        for err in [
            long.validate(DIMS, limits).unwrap_err(),
            long.validate_linear(DIMS, limits).unwrap_err(),
        ] {
            assert_eq!(err.to_string(), "initial_inputs has length 4, expected 3");
            assert_eq!(err.code(), "invalid_dimension");
        }
        // The rest of the request is checked as by `validate`.
        let bad_state = SolveRequest {
            state: vec![0.0; 2],
            ..with(vec![vec![1.0, 2.0]])
        };
        assert_eq!(
            bad_state
                .validate_linear(DIMS, Limits::default())
                .unwrap_err()
                .to_string(),
            "state has length 2, expected 3"
        );
        let plain = request();
        assert_eq!(
            plain.validate_linear(DIMS, Limits::default()),
            plain.validate(DIMS, Limits::default())
        );
    }

    #[test]
    fn default_limits_are_the_documented_ones() {
        assert_eq!(
            Limits::default(),
            Limits {
                max_horizon: 200,
                max_horizons: 64
            }
        );
    }
}
