//! Solving through HTTP equals solving in-process: same statuses, and bit-identical
//! costs, inputs and states (the protocol's JSON round-trips f64 exactly), for random
//! states, references and horizon lists.

mod common;

use std::sync::OnceLock;

use axum::body::{Body, to_bytes};
use axum::http::{Request, StatusCode, header};
use common::engine;
use mpc_function::{AppOptions, AppState, app};
use mpc_protocol::{HorizonResult, SolveRequest, SolveResponse};
use proptest::prelude::*;
use tower::ServiceExt;

fn runtime() -> &'static tokio::runtime::Runtime {
    static RUNTIME: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RUNTIME.get_or_init(|| {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    })
}

fn over_http(request: &SolveRequest) -> SolveResponse {
    let router = app(AppState::new(
        engine(),
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    ));
    let http = Request::post("/v1/solve")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(serde_json::to_vec(request).unwrap()))
        .unwrap();
    runtime().block_on(async {
        let response = router.oneshot(http).await.unwrap();
        assert_eq!(response.status(), StatusCode::OK);
        let body = to_bytes(response.into_body(), usize::MAX).await.unwrap();
        serde_json::from_slice(&body).unwrap()
    })
}

/// A result without its timing, which differs between any two solves.
fn untimed(result: &HorizonResult) -> HorizonResult {
    HorizonResult {
        solve_time_us: 0,
        ..result.clone()
    }
}

fn ball_and_beam() -> impl Strategy<Value = SolveRequest> {
    (
        -0.55..0.55f64,
        -2.0..2.0f64,
        -0.78..0.78f64,
        prop_oneof![Just(None), (-0.5..0.5f64).prop_map(Some)],
        prop::collection::vec(1u32..=30, 1..6),
    )
        .prop_map(|(p, v, angle, reference, horizons)| SolveRequest {
            problem: Some("ball-and-beam".into()),
            state: vec![p, v, angle],
            reference: reference.map(|r| vec![r, 0.0, 0.0]),
            horizons,
            seq: Some(1),
            ..SolveRequest::default()
        })
}

fn paper_example() -> impl Strategy<Value = SolveRequest> {
    (
        -5.0..5.0f64,
        -0.2..0.2f64,
        prop::collection::vec(1u32..=25, 1..6),
    )
        .prop_map(|(x1, x2, horizons)| SolveRequest {
            problem: Some("paper-example".into()),
            state: vec![x1, x2],
            horizons,
            ..SolveRequest::default()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn http_equals_in_process(request in prop_oneof![ball_and_beam(), paper_example()]) {
        let local = engine().solve(&request).unwrap();
        let remote = over_http(&request);
        prop_assert_eq!(&remote.problem, &local.problem);
        prop_assert_eq!(remote.seq, local.seq);
        let local: Vec<HorizonResult> = local.results.iter().map(untimed).collect();
        let remote: Vec<HorizonResult> = remote.results.iter().map(untimed).collect();
        prop_assert_eq!(remote, local);
    }
}
