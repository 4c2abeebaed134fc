//! The router without a socket (`oneshot`): every rejection class of the issue with its
//! status code and JSON error, authentication, and the routes of the API.

use std::sync::OnceLock;
use std::time::Duration;

use axum::Router;
use axum::body::{Body, to_bytes};
use axum::http::{Request, StatusCode, header};
use mpc_function::{ApiKey, AppOptions, AppState, Engine, EngineConfig, app};
use mpc_protocol::{ErrorBody, ProblemsResponse, SolveResponse, Status};
use plant_model::catalog;
use tower::ServiceExt;

/// One engine per test binary: designing the catalog is the slow part.
fn engine() -> Engine {
    static ENGINE: OnceLock<Engine> = OnceLock::new();
    ENGINE
        .get_or_init(|| Engine::with_catalog(EngineConfig::default()).unwrap())
        .clone()
}

fn quiet() -> AppOptions {
    AppOptions {
        log_requests: false,
        ..AppOptions::default()
    }
}

fn router(options: AppOptions) -> Router {
    app(AppState::new(engine(), options))
}

fn post(path: &str, content_type: Option<&str>, body: impl Into<Body>) -> Request<Body> {
    let mut builder = Request::post(path);
    if let Some(ct) = content_type {
        builder = builder.header(header::CONTENT_TYPE, ct);
    }
    builder.body(body.into()).unwrap()
}

fn solve_json(body: &str) -> Request<Body> {
    post("/v1/solve", Some("application/json"), body.to_owned())
}

async fn send(router: Router, request: Request<Body>) -> (StatusCode, Vec<u8>) {
    let response = router.oneshot(request).await.unwrap();
    let status = response.status();
    let content_type = response
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap().to_owned());
    let body = to_bytes(response.into_body(), usize::MAX).await.unwrap();
    assert_eq!(
        content_type.as_deref(),
        Some("application/json"),
        "every response is JSON"
    );
    (status, body.to_vec())
}

/// Sends and asserts an error response with `status` and `code`; returns the message.
async fn rejected(router: Router, request: Request<Body>, status: u16, code: &str) -> String {
    let (got, body) = send(router, request).await;
    let text = String::from_utf8_lossy(&body).into_owned();
    assert_eq!(got.as_u16(), status, "{text}");
    let error: ErrorBody = serde_json::from_slice(&body).unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(error.error.code, code, "{text}");
    assert!(!error.error.message.is_empty());
    error.error.message
}

const GOOD: &str =
    r#"{"problem":"paper-example","state":[3.0,0.15],"horizons":[8,9],"seq":7,"request_id":"r-1"}"#;

#[tokio::test]
async fn health_is_ok() {
    let request = Request::get("/health").body(Body::empty()).unwrap();
    let (status, body) = send(router(quiet()), request).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(body, br#"{"status":"ok"}"#);
}

#[tokio::test]
async fn problems_lists_the_catalog() {
    let request = Request::get("/v1/problems").body(Body::empty()).unwrap();
    let (status, body) = send(router(quiet()), request).await;
    assert_eq!(status, StatusCode::OK);
    let list: ProblemsResponse = serde_json::from_slice(&body).unwrap();
    let names: Vec<&str> = list.problems.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, catalog::NAMES);
}

#[tokio::test]
async fn solve_answers_the_paper_example_and_echoes_ids() {
    let (status, body) = send(router(quiet()), solve_json(GOOD)).await;
    assert_eq!(status, StatusCode::OK);
    let response: SolveResponse = serde_json::from_slice(&body).unwrap();
    assert_eq!(response.seq, Some(7));
    assert_eq!(response.request_id.as_deref(), Some("r-1"));
    assert_eq!(response.problem, "paper-example");
    let statuses: Vec<Status> = response.results.iter().map(|r| r.status).collect();
    assert_eq!(statuses, [Status::Infeasible, Status::Optimal]);
}

#[tokio::test]
async fn lambda_invoke_path_takes_any_content_type() {
    for content_type in [None, Some("application/x-www-form-urlencoded")] {
        let request = post(
            "/2015-03-31/functions/mpc/invocations",
            content_type,
            GOOD.to_owned(),
        );
        let (status, body) = send(router(quiet()), request).await;
        assert_eq!(status, StatusCode::OK);
        let response: SolveResponse = serde_json::from_slice(&body).unwrap();
        assert_eq!(response.results.len(), 2);
    }
}

#[tokio::test]
async fn events_route_serves_only_raw_lambda_invocations() {
    // Raw Lambda events arrive at /events, which only exists in Lambda mode...
    let request = post("/events", Some("application/json"), GOOD.to_owned());
    rejected(router(quiet()), request, 404, "not_found").await;
    let lambda = || {
        router(AppOptions {
            lambda_pass_through: true,
            api_key: ApiKey::new("k3y"),
            ..quiet()
        })
    };
    // ...and only for requests the Lambda adapter made from a raw event; those were
    // authorized by IAM and need no bearer token.
    let mut raw = post("/events", Some("application/json"), GOOD.to_owned());
    raw.extensions_mut()
        .insert(lambda_http::request::RequestContext::PassThrough);
    assert_eq!(send(lambda(), raw).await.0, StatusCode::OK);
    // An HTTP request that merely has this path is still subject to the key, and then
    // not a raw invocation.
    let request = post("/events", Some("application/json"), GOOD.to_owned());
    rejected(lambda(), request, 401, "unauthorized").await;
    let mut keyed = post("/events", Some("application/json"), GOOD.to_owned());
    keyed
        .headers_mut()
        .insert(header::AUTHORIZATION, "Bearer k3y".parse().unwrap());
    rejected(lambda(), keyed, 404, "not_found").await;
}

#[tokio::test]
async fn malformed_json_is_400() {
    for body in [
        r#"{"problem": "paper-example", "state": [1, 2"#,
        "{]",
        "hello",
    ] {
        rejected(router(quiet()), solve_json(body), 400, "malformed_json").await;
    }
}

#[tokio::test]
async fn wrong_or_missing_content_type_is_415() {
    for content_type in [
        Some("text/plain"),
        Some("application/x-www-form-urlencoded"),
        None,
    ] {
        let request = post("/v1/solve", content_type, GOOD.to_owned());
        let message = rejected(router(quiet()), request, 415, "unsupported_media_type").await;
        assert!(message.contains("application/json"), "{message}");
    }
    let request = post(
        "/v1/solve",
        Some("application/json; charset=utf-8"),
        GOOD.to_owned(),
    );
    assert_eq!(send(router(quiet()), request).await.0, StatusCode::OK);
}

#[tokio::test]
async fn missing_field_is_400() {
    let body = r#"{"problem":"paper-example","horizons":[5]}"#;
    let message = rejected(router(quiet()), solve_json(body), 400, "missing_field").await;
    assert!(message.contains("state"), "{message}");
    let body = r#"{"state":[0,0],"horizons":[5]}"#;
    let message = rejected(router(quiet()), solve_json(body), 400, "missing_field").await;
    assert!(message.contains("problem"), "{message}");
}

#[tokio::test]
async fn both_problem_and_spec_is_400() {
    let spec = serde_json::to_string(&catalog::raw("paper-example").unwrap()).unwrap();
    let body =
        format!(r#"{{"problem":"paper-example","spec":{spec},"state":[0,0],"horizons":[5]}}"#);
    rejected(
        router(quiet()),
        solve_json(&body),
        400,
        "conflicting_fields",
    )
    .await;
}

#[tokio::test]
async fn wrong_type_is_400_naming_the_field() {
    let body = r#"{"problem":"paper-example","state":[0,"x"],"horizons":[5]}"#;
    let message = rejected(router(quiet()), solve_json(body), 400, "invalid_field").await;
    assert!(message.starts_with("state[1]"), "{message}");
    let body = r#"{"problem":"paper-example","state":[0,0],"horizons":["5"]}"#;
    let message = rejected(router(quiet()), solve_json(body), 400, "invalid_field").await;
    assert!(message.starts_with("horizons[0]"), "{message}");
    // A number that is no horizon is out of range, like N = 0: 422.
    for horizon in ["-5", "2.5", "4294967296"] {
        let body = format!(r#"{{"problem":"paper-example","state":[0,0],"horizons":[{horizon}]}}"#);
        let message = rejected(router(quiet()), solve_json(&body), 422, "invalid_horizon").await;
        assert!(message.starts_with("horizons[0]"), "{message}");
    }
}

#[tokio::test]
async fn unknown_problem_is_404() {
    let body = r#"{"problem":"no-such","state":[0,0],"horizons":[5]}"#;
    let message = rejected(router(quiet()), solve_json(body), 404, "unknown_problem").await;
    assert!(message.contains("no-such"), "{message}");
}

#[tokio::test]
async fn wrong_dimensions_are_422() {
    let body = r#"{"problem":"paper-example","state":[0,0,0],"horizons":[5]}"#;
    let message = rejected(router(quiet()), solve_json(body), 422, "invalid_dimension").await;
    assert_eq!(message, "state has length 3, expected 2");
    let body = r#"{"problem":"paper-example","state":[0,0],"reference":[1],"horizons":[5]}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_dimension").await;
}

#[tokio::test]
async fn nan_and_infinity_are_422() {
    for body in [
        r#"{"problem":"paper-example","state":[NaN,0],"horizons":[5]}"#,
        r#"{"problem":"paper-example","state":[0,Infinity],"horizons":[5]}"#,
        r#"{"problem":"paper-example","state":[0,-Infinity],"horizons":[5]}"#,
        r#"{"problem":"paper-example","state":[0,0],"reference":[1e400,0],"horizons":[5]}"#,
    ] {
        rejected(router(quiet()), solve_json(body), 422, "non_finite").await;
    }
}

#[tokio::test]
async fn horizon_zero_or_above_the_maximum_is_422() {
    let body = r#"{"problem":"paper-example","state":[0,0],"horizons":[5,0]}"#;
    let message = rejected(router(quiet()), solve_json(body), 422, "invalid_horizon").await;
    assert_eq!(message, "horizons[1] is 0, expected 1..=200");
    let body = r#"{"problem":"paper-example","state":[0,0],"horizons":[201]}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_horizon").await;
    let body = r#"{"problem":"paper-example","state":[0,0],"horizons":[]}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_horizon").await;
}

#[tokio::test]
async fn too_many_horizons_is_422() {
    let horizons = vec!["3"; 65].join(",");
    let body = format!(r#"{{"problem":"paper-example","state":[0,0],"horizons":[{horizons}]}}"#);
    rejected(router(quiet()), solve_json(&body), 422, "too_many_horizons").await;
}

#[tokio::test]
async fn negative_deadline_is_422() {
    let body = r#"{"problem":"paper-example","state":[0,0],"horizons":[3],"deadline_ms":-1}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_deadline").await;
}

#[tokio::test]
async fn non_equilibrium_reference_is_422() {
    let body = r#"{"problem":"paper-example","state":[0,0],"reference":[1,1],"horizons":[3]}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_reference").await;
}

#[tokio::test]
async fn body_too_large_is_413() {
    // Above the default limit of 1 MiB: whitespace keeps it valid JSON otherwise.
    let padding = " ".repeat(AppOptions::DEFAULT_BODY_LIMIT_BYTES);
    let body = format!("{{{padding}{}", &GOOD[1..]);
    rejected(router(quiet()), solve_json(&body), 413, "payload_too_large").await;
    let small = AppOptions {
        body_limit_bytes: 64,
        ..quiet()
    };
    rejected(
        router(small.clone()),
        solve_json(GOOD),
        413,
        "payload_too_large",
    )
    .await;
    let request = post("/2015-03-31/functions/f/invocations", None, GOOD.to_owned());
    rejected(router(small), request, 413, "payload_too_large").await;
}

#[tokio::test]
async fn bad_spec_is_422_naming_the_field() {
    let mut spec = serde_json::to_value(catalog::raw("paper-example").unwrap()).unwrap();
    spec["B"] = serde_json::json!([[1.0, 2.0, 3.0]]);
    let body = serde_json::json!({"spec": spec, "state": [0, 0], "horizons": [3]}).to_string();
    let message = rejected(router(quiet()), solve_json(&body), 422, "invalid_spec").await;
    assert!(message.contains("`B`"), "{message}");
    let body = r#"{"spec":{"name":"x"},"state":[0,0],"horizons":[3]}"#;
    rejected(router(quiet()), solve_json(body), 422, "invalid_spec").await;
}

/// A 100-state inline spec is a 40 KB request whose design would take gigabytes and
/// minutes; it is refused before any design work, naming the limit.
#[tokio::test]
async fn oversized_inline_spec_is_422_before_its_design() {
    let n = 100;
    let matrix = |diag: f64| {
        (0..n)
            .map(|i| (0..n).map(|j| if i == j { diag } else { 0.0 }).collect())
            .collect::<Vec<Vec<f64>>>()
    };
    let spec = serde_json::json!({
        "name": "huge", "dt": 0.05,
        "A": matrix(0.5), "B": matrix(1.0), "Q": matrix(1.0), "R": matrix(1.0),
        "x_min": vec![-1.0; n], "x_max": vec![1.0; n],
        "u_min": vec![-1.0; n], "u_max": vec![1.0; n],
    });
    let body = serde_json::json!({"spec": spec, "state": vec![0.0; n], "horizons": [3]});
    let message = rejected(
        router(quiet()),
        solve_json(&body.to_string()),
        422,
        "invalid_spec",
    )
    .await;
    assert!(
        message.contains("100 states") && message.contains("at most 20"),
        "{message}"
    );
}

#[tokio::test]
async fn unknown_route_is_404_and_wrong_method_405() {
    let request = Request::get("/v2/solve").body(Body::empty()).unwrap();
    rejected(router(quiet()), request, 404, "not_found").await;
    let request = Request::get("/v1/solve").body(Body::empty()).unwrap();
    rejected(router(quiet()), request, 405, "method_not_allowed").await;
}

#[tokio::test]
async fn api_key_is_required_except_for_health() {
    let keyed = || {
        router(AppOptions {
            api_key: ApiKey::new("k3y"),
            ..quiet()
        })
    };
    let message = rejected(keyed(), solve_json(GOOD), 401, "unauthorized").await;
    assert!(message.contains("missing"), "{message}");
    let request = Request::get("/v1/problems").body(Body::empty()).unwrap();
    rejected(keyed(), request, 401, "unauthorized").await;
    let request = Request::post("/2015-03-31/functions/f/invocations")
        .body(Body::from(GOOD))
        .unwrap();
    rejected(keyed(), request, 401, "unauthorized").await;

    for wrong in ["Bearer k3", "Bearer k3y2", "Basic k3y", "k3y"] {
        let mut request = solve_json(GOOD);
        request
            .headers_mut()
            .insert(header::AUTHORIZATION, wrong.parse().unwrap());
        let response = keyed().oneshot(request).await.unwrap();
        assert_eq!(response.status(), StatusCode::UNAUTHORIZED, "{wrong}");
        assert_eq!(response.headers()[header::WWW_AUTHENTICATE], "Bearer");
        let body = to_bytes(response.into_body(), usize::MAX).await.unwrap();
        let error: ErrorBody = serde_json::from_slice(&body).unwrap();
        assert_eq!(error.error.code, "unauthorized");
        assert_eq!(error.error.message, "wrong API key");
    }

    let mut request = solve_json(GOOD);
    request
        .headers_mut()
        .insert(header::AUTHORIZATION, "Bearer k3y".parse().unwrap());
    assert_eq!(send(keyed(), request).await.0, StatusCode::OK);
    let request = Request::get("/health").body(Body::empty()).unwrap();
    assert_eq!(send(keyed(), request).await.0, StatusCode::OK);
}

#[tokio::test]
async fn a_request_past_the_server_timeout_is_503() {
    // A fresh inline spec is designed (terminal set by LPs) before solving: that takes
    // well over a millisecond.
    let mut spec = serde_json::to_value(catalog::raw("ball-and-beam").unwrap()).unwrap();
    spec["name"] = "slow-to-design".into();
    let body = serde_json::json!({"spec": spec, "state": [0, 0, 0], "horizons": [3]}).to_string();
    let fast = AppOptions {
        timeout: Duration::from_millis(1),
        ..quiet()
    };
    let message = rejected(router(fast), solve_json(&body), 503, "timeout").await;
    assert!(message.contains("1 ms"), "{message}");
}

#[tokio::test]
async fn a_linear_problem_ignores_initial_inputs_within_their_size_bound() {
    // Rows of the wrong length and a NaN-free but meaningless start: ignored (200).
    let ignored = r#"{"problem":"paper-example","state":[3.0,0.15],"horizons":[9],"initial_inputs":[[1,2,3]]}"#;
    let (status, body) = send(router(quiet()), solve_json(ignored)).await;
    assert_eq!(status, StatusCode::OK, "{}", String::from_utf8_lossy(&body));
    // Beyond --max-horizon rows they are refused even so: untrusted input is bounded.
    let rows = vec![vec![0.0]; 201];
    let too_many = serde_json::json!({
        "problem": "paper-example", "state": [3.0, 0.15], "horizons": [9], "initial_inputs": rows,
    })
    .to_string();
    let message = rejected(
        router(quiet()),
        solve_json(&too_many),
        422,
        "invalid_dimension",
    )
    .await;
    assert!(message.contains("initial_inputs"), "{message}");
}
