//! Inline specs whose expressions are past `plant_model::expr`'s limits ("Limits": depth,
//! terms, text, terms per spec) are answered 422 `invalid_spec` naming the expression,
//! the column and the limit, through the router as a client posts them; at the limits
//! they are designed and solved. And a model that is NaN on part of its bounds is never
//! planned `optimal` there: the plan is rolled out by the tape of `f`, NaN where the
//! model is.

use std::sync::OnceLock;

use axum::Router;
use axum::body::{Body, to_bytes};
use axum::http::{Request, StatusCode, header};
use mpc_function::{AppOptions, AppState, Engine, EngineConfig, app};
use mpc_protocol::{ErrorBody, SolveResponse, Status};
use plant_model::catalog;
use plant_model::expr::{MAX_DEPTH, MAX_SPEC_TERMS, MAX_TERMS, MAX_TEXT_BYTES};
use tower::ServiceExt;

/// One engine per test binary, with the catalog (as `tests/http.rs`).
fn engine() -> Engine {
    static ENGINE: OnceLock<Engine> = OnceLock::new();
    ENGINE
        .get_or_init(|| Engine::with_catalog(EngineConfig::default()).unwrap())
        .clone()
}

fn router() -> Router {
    app(AppState::new(
        engine(),
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    ))
}

/// The answer to posting `{"spec": spec, "state": state, "horizons": [10]}`.
async fn post_inline(spec: &serde_json::Value, state: [f64; 3]) -> (StatusCode, Vec<u8>) {
    let body = serde_json::json!({"spec": spec, "state": state, "horizons": [10]}).to_string();
    let request = Request::post("/v1/solve")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body))
        .unwrap();
    let response = router().oneshot(request).await.unwrap();
    let status = response.status();
    let body = to_bytes(response.into_body(), usize::MAX).await.unwrap();
    (status, body.to_vec())
}

/// The ball and beam with `f[0] = text` (as JSON).
fn with_f0(text: &str) -> serde_json::Value {
    let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.name = "untrusted".into();
    raw.dynamics.as_mut().unwrap().f[0] = text.to_owned();
    serde_json::to_value(raw).unwrap()
}

/// Posts `spec` and asserts 422 `invalid_spec` whose message holds every one of `words`.
async fn assert_invalid_spec(spec: &serde_json::Value, words: &[&str]) {
    let (status, body) = post_inline(spec, [0.0; 3]).await;
    let text = String::from_utf8_lossy(&body).into_owned();
    assert_eq!(status.as_u16(), 422, "{}", &text[..text.len().min(400)]);
    let error: ErrorBody = serde_json::from_slice(&body).unwrap();
    assert_eq!(error.error.code, "invalid_spec", "{text}");
    for w in words {
        assert!(
            error.error.message.contains(w),
            "{w:?} not in {:?}",
            error.error.message
        );
    }
}

#[tokio::test]
async fn expressions_past_the_limits_are_422_naming_the_column_and_the_limit() {
    let depth = format!("nested more than {MAX_DEPTH} levels deep");
    let terms = format!("more than {MAX_TERMS} terms");
    let bytes = format!("more than the limit of {MAX_TEXT_BYTES} bytes");
    let cases: Vec<(String, String, String)> = vec![
        // 2000 nested parentheses: refused at the `v` on level 129.
        (
            format!("{}v{}", "(".repeat(2000), ")".repeat(2000)),
            format!("at column {}: ", MAX_DEPTH + 1),
            depth.clone(),
        ),
        (
            format!("{}(v)", "-".repeat(MAX_DEPTH - 1)),
            format!("at column {}: ", MAX_DEPTH + 1),
            depth.clone(),
        ),
        (
            format!("v{}", "^1".repeat(MAX_DEPTH)),
            format!("at column {}: ", 2 * MAX_DEPTH + 1),
            depth.clone(),
        ),
        (
            format!(
                "{}r{}",
                "sin(".repeat(MAX_DEPTH + 5),
                ")".repeat(MAX_DEPTH + 5)
            ),
            format!("at column {}: ", 4 * MAX_DEPTH + 1),
            depth.clone(),
        ),
        (
            format!("v{}", "+0".repeat(MAX_DEPTH)),
            format!("at column {}: ", 2 * MAX_DEPTH),
            depth.clone(),
        ),
        // 20 000 unary minus signs, 10 000 `^1`: too many terms to be parsed.
        (
            format!("{}v", "-".repeat(20_000)),
            format!("at column {}: ", MAX_TERMS + 1),
            terms.clone(),
        ),
        (
            format!("v{}", "^1".repeat(10_000)),
            format!("at column {}: ", MAX_TERMS + 1),
            terms.clone(),
        ),
        // 100 000 `+0`: the text is too long.
        (
            format!("v{}", "+0".repeat(100_000)),
            format!("at column {}: ", MAX_TEXT_BYTES + 1),
            bytes,
        ),
    ];
    for (text, column, limit) in cases {
        assert_invalid_spec(&with_f0(&text), &["dynamics.f[0]", &column, &limit]).await;
    }
}

#[tokio::test]
async fn the_terms_of_a_spec_past_the_limit_are_422_naming_the_expression() {
    // 3 841 terms in each of the model's and the plant's expressions (grouped by
    // parentheses, 95 levels deep): past 16 384 at the plant's second.
    let group = format!("+(0{})", "+0".repeat(31));
    let big = format!("v{}", group.repeat(60));
    let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.name = "untrusted-total".into();
    let mut dynamics = raw.dynamics.clone().unwrap();
    dynamics.f = vec![big.clone(), big.clone(), big.clone()];
    raw.dynamics = Some(dynamics.clone());
    raw.plant = Some(plant_model::spec::RawPlant {
        a: None,
        b: None,
        dynamics: Some(dynamics),
    });
    let words = [
        "plant.dynamics.f[1]",
        &format!("more than the limit of {MAX_SPEC_TERMS} for one spec"),
    ];
    assert_invalid_spec(&serde_json::to_value(raw).unwrap(), &words).await;
}

#[tokio::test]
async fn expressions_at_the_limits_are_designed_and_solved() {
    for text in [
        format!(
            "{}v{}",
            "(".repeat(MAX_DEPTH - 1),
            ")".repeat(MAX_DEPTH - 1)
        ),
        format!("{}(v)", "-".repeat(MAX_DEPTH - 2)),
        format!("v{}", "^1".repeat(MAX_DEPTH - 1)),
        format!("v{}", "+0".repeat(MAX_DEPTH - 1)),
        format!("v{}", " ".repeat(MAX_TEXT_BYTES - 1)),
    ] {
        let (status, body) = post_inline(&with_f0(&text), [0.1, 0.0, 0.0]).await;
        let shown = String::from_utf8_lossy(&body[..body.len().min(400)]).into_owned();
        assert_eq!(status, StatusCode::OK, "{}...: {shown}", &text[..8]);
        let response: SolveResponse = serde_json::from_slice(&body).unwrap();
        assert_eq!(response.results.len(), 1);
        assert_eq!(response.results[0].status, Status::Optimal, "{shown}");
    }
}

/// The ball and beam with `f[0] = v + 0*sqrt(0.01 - r^2)`: `v` where `|r| <= 0.1`, NaN
/// where `|r| > 0.1`, inside its bounds `|r| <= 0.55`.
fn nan_beyond_a_tenth(terminal: &str) -> serde_json::Value {
    let mut spec = with_f0("v + 0*sqrt(0.01 - r^2)");
    spec["name"] = serde_json::json!(format!("nan-beyond-a-tenth-{terminal}"));
    spec["terminal"] = serde_json::json!(terminal);
    spec
}

#[tokio::test]
async fn a_model_that_is_nan_is_never_planned_optimal_there() {
    // With a terminal set, the robust design over the bounds meets the NaN (its
    // enclosure no longer takes 0 * NaN for 0): the spec is refused.
    assert_invalid_spec(&nan_beyond_a_tenth("invariant"), &["`terminal`"]).await;
    // Without one, the SQP rolls its plan out by the tape of `f`: NaN from r = 0.3,
    // so no plan is `optimal` (the tape said `v` there before, and planned).
    let spec = nan_beyond_a_tenth("none");
    let (status, body) = post_inline(&spec, [0.3, 0.0, 0.0]).await;
    let shown = String::from_utf8_lossy(&body).into_owned();
    assert_eq!(status, StatusCode::OK, "{shown}");
    let response: SolveResponse = serde_json::from_slice(&body).unwrap();
    let result = &response.results[0];
    assert_ne!(result.status, Status::Optimal, "{shown}");
    assert!(result.inputs.is_none(), "{shown}");
    // Where the model is finite all along, it is solved.
    let (status, body) = post_inline(&spec, [0.02, 0.0, 0.0]).await;
    let shown = String::from_utf8_lossy(&body).into_owned();
    assert_eq!(status, StatusCode::OK, "{shown}");
    let response: SolveResponse = serde_json::from_slice(&body).unwrap();
    assert_eq!(response.results[0].status, Status::Optimal, "{shown}");
}
