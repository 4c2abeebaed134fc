//! Property tests: every wire type survives a JSON round trip bit for bit, and validation
//! accepts exactly the requests that fit their problem.

use mpc_protocol::{
    ErrorBody, HealthResponse, HorizonResult, Limits, ProblemDims, ProblemSummary,
    ProblemsResponse, Rows, SolveRequest, SolveResponse, Status,
};
use proptest::prelude::*;

/// Any finite f64, of either sign, including subnormals and zero.
fn finite() -> impl Strategy<Value = f64> {
    prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO
}

fn vector(len: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(finite(), len)
}

fn matrix(rows: usize, cols: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    prop::collection::vec(vector(cols), rows)
}

fn dims() -> impl Strategy<Value = ProblemDims> {
    (1..6usize, 1..4usize).prop_map(|(states, inputs)| ProblemDims { states, inputs })
}

/// An inline spec: opaque JSON, here shaped like a problem spec.
fn spec(states: usize) -> impl Strategy<Value = serde_json::Value> {
    ("[a-z-]{1,12}", 1e-4..1.0f64, matrix(states, states))
        .prop_map(|(name, dt, a)| serde_json::json!({ "name": name, "dt": dt, "A": a }))
}

/// A request that fits `dims` and the default limits.
fn valid_request(dims: ProblemDims) -> impl Strategy<Value = SolveRequest> {
    let problem = prop_oneof![
        "[a-z0-9-]{1,20}".prop_map(|name| (Some(name), None)),
        spec(dims.states).prop_map(|spec| (None, Some(spec))),
    ];
    (
        problem,
        vector(dims.states),
        prop::option::of(vector(dims.states)),
        prop::collection::vec(1..=Limits::DEFAULT_MAX_HORIZON, 1..=8),
        prop::option::of(0.0..1e4f64),
        prop::option::of(any::<String>()),
        prop::option::of(any::<u64>()),
        prop::option::of("sha256:[0-9a-f]{64}"),
        prop::option::of((1..=8usize).prop_flat_map(move |rows| matrix(rows, dims.inputs))),
    )
        .prop_map(
            |(
                (problem, spec),
                state,
                reference,
                horizons,
                deadline_ms,
                request_id,
                seq,
                fingerprint,
                initial_inputs,
            )| {
                SolveRequest {
                    problem,
                    spec,
                    state,
                    reference,
                    horizons,
                    deadline_ms,
                    request_id,
                    seq,
                    fingerprint,
                    initial_inputs: initial_inputs.map(Rows::from),
                }
            },
        )
}

fn dims_and_request() -> impl Strategy<Value = (ProblemDims, SolveRequest)> {
    dims().prop_flat_map(|dims| (Just(dims), valid_request(dims)))
}

fn status() -> impl Strategy<Value = Status> {
    prop_oneof![
        Just(Status::Optimal),
        Just(Status::Infeasible),
        Just(Status::Skipped),
        Just(Status::Failed),
    ]
}

/// `Some` value of `strategy` when `present`, else always `None`.
fn present_if<S>(present: bool, strategy: S) -> BoxedStrategy<Option<S::Value>>
where
    S: Strategy + 'static,
    S::Value: Clone,
{
    if present {
        strategy.prop_map(Some).boxed()
    } else {
        Just(None).boxed()
    }
}

/// A result whose plan (when optimal) fits `dims`; other statuses carry no plan.
fn horizon_result(dims: ProblemDims) -> impl Strategy<Value = HorizonResult> {
    (1..12usize, status()).prop_flat_map(move |(horizon, status)| {
        let plan = status == Status::Optimal;
        (
            present_if(plan, finite()),
            present_if(plan, matrix(horizon, dims.inputs)),
            present_if(plan, matrix(horizon + 1, dims.states)),
            any::<u32>(),
            any::<u64>(),
            present_if(status == Status::Failed, ".{0,40}"),
        )
            .prop_map(
                move |(cost, inputs, states, iterations, solve_time_us, message)| HorizonResult {
                    horizon: u32::try_from(horizon).unwrap_or(u32::MAX),
                    status,
                    cost,
                    inputs: inputs.map(Rows::from),
                    states: states.map(Rows::from),
                    iterations,
                    solve_time_us,
                    message,
                },
            )
    })
}

fn dims_and_response() -> impl Strategy<Value = (ProblemDims, SolveResponse)> {
    dims().prop_flat_map(|dims| {
        (
            Just(dims),
            (
                prop::option::of(any::<String>()),
                prop::option::of(any::<u64>()),
                "[a-z-]{1,20}",
                prop::option::of("sha256:[0-9a-f]{64}"),
                prop::collection::vec(horizon_result(dims), 0..6),
                any::<u64>(),
            )
                .prop_map(
                    |(request_id, seq, problem, fingerprint, results, total_time_us)| {
                        SolveResponse {
                            request_id,
                            seq,
                            problem,
                            fingerprint,
                            results,
                            total_time_us,
                        }
                    },
                ),
        )
    })
}

fn round_trip<T>(value: &T) -> T
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let json = serde_json::to_string(value).expect("wire types always serialize");
    serde_json::from_str(&json).expect("serialized JSON parses back")
}

proptest! {
    #[test]
    fn solve_request_round_trips((_, request) in dims_and_request()) {
        prop_assert_eq!(round_trip(&request), request);
    }

    #[test]
    fn solve_response_round_trips((_, response) in dims_and_response()) {
        prop_assert_eq!(round_trip(&response), response);
    }

    #[test]
    fn generated_plans_validate((dims, response) in dims_and_response()) {
        for result in &response.results {
            prop_assert_eq!(result.validate_plan(dims), Ok(()));
        }
    }

    #[test]
    fn requests_that_fit_validate((dims, request) in dims_and_request()) {
        let valid = request.validate(dims, Limits::default());
        prop_assert!(valid.is_ok(), "{:?}", valid);
        let valid = valid.unwrap_or_else(|err| unreachable!("{err}"));
        prop_assert_eq!(valid.state(), request.state.as_slice());
        prop_assert_eq!(valid.reference(), request.reference.as_deref());
        prop_assert_eq!(valid.horizons(), request.horizons.as_slice());
        prop_assert_eq!(valid.deadline_ms(), request.deadline_ms);
        prop_assert_eq!(valid.request_id(), request.request_id.as_deref());
        prop_assert_eq!(valid.seq(), request.seq);
    }

    #[test]
    fn a_non_finite_state_entry_is_named(
        (dims, request) in dims_and_request(),
        index in any::<prop::sample::Index>(),
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
    ) {
        let index = index.index(dims.states);
        let mut request = request;
        request.state[index] = bad;
        let err = request.validate(dims, Limits::default()).unwrap_err();
        prop_assert_eq!(err.code(), "non_finite");
        prop_assert_eq!(err.to_string(), format!("state[{index}] is not finite"));
    }

    #[test]
    fn a_horizon_out_of_range_is_rejected(
        (dims, request) in dims_and_request(),
        index in any::<prop::sample::Index>(),
        bad in prop_oneof![Just(0u32), (Limits::DEFAULT_MAX_HORIZON + 1)..],
    ) {
        let mut request = request;
        let index = index.index(request.horizons.len());
        request.horizons[index] = bad;
        let err = request.validate(dims, Limits::default()).unwrap_err();
        prop_assert_eq!(err.code(), "invalid_horizon");
        let expected = format!("horizons[{index}] is {bad}, expected 1..=");
        prop_assert!(err.to_string().starts_with(&expected), "{}", err);
    }

    #[test]
    fn error_body_round_trips(code in "[a-z_]{1,20}", message in any::<String>()) {
        let body = ErrorBody::new(code, message);
        prop_assert_eq!(round_trip(&body), body);
    }

    #[test]
    fn problems_response_round_trips(
        problems in prop::collection::vec(
            (
                "[a-z-]{1,20}",
                1..10usize,
                1..10usize,
                1..10usize,
                1e-4..10.0f64,
                prop_oneof![Just("invariant".to_owned()), Just("none".to_owned())],
                prop::option::of(any::<String>()),
            )
                .prop_map(|(name, states, inputs, outputs, dt, terminal, description)| {
                    ProblemSummary { name, states, inputs, outputs, dt, terminal, description }
                }),
            0..4,
        )
    ) {
        let response = ProblemsResponse { problems };
        prop_assert_eq!(round_trip(&response), response);
    }
}

#[test]
fn health_response_round_trips() {
    let ok = HealthResponse::ok();
    assert_eq!(round_trip(&ok), ok);
}
