//! Lambda mode: the real binary talks to a fake Lambda Runtime API on loopback. The fake
//! hands out API Gateway HTTP API v2 (Function URL) events and a raw invocation, and the
//! test checks the responses the function posts back, with an API key configured.

use std::collections::VecDeque;
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use mpc_protocol::{ErrorBody, HealthResponse, SolveResponse, Status};
use serde_json::{Value, json};
use tokio::sync::mpsc;

/// What the function posted back: `(request id, "response" | "error", body)`.
type Posted = (String, String, Value);

#[derive(Clone)]
struct FakeRuntime {
    events: Arc<Mutex<VecDeque<(String, Value)>>>,
    posted: mpsc::UnboundedSender<Posted>,
}

async fn next(State(fake): State<FakeRuntime>) -> Response {
    let event = fake.events.lock().unwrap().pop_front();
    let Some((id, event)) = event else {
        // No more work: a real Runtime API long-polls; the test kills the function.
        std::future::pending::<()>().await;
        unreachable!()
    };
    let deadline_ms = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis()
        + 30_000;
    let mut headers = HeaderMap::new();
    headers.insert(
        "lambda-runtime-aws-request-id",
        HeaderValue::from_str(&id).unwrap(),
    );
    headers.insert(
        "lambda-runtime-deadline-ms",
        HeaderValue::from_str(&deadline_ms.to_string()).unwrap(),
    );
    headers.insert(
        "lambda-runtime-invoked-function-arn",
        HeaderValue::from_static("arn:aws:lambda:us-east-1:123456789012:function:mpc"),
    );
    headers.insert(
        "lambda-runtime-trace-id",
        HeaderValue::from_static("Root=1-5e1b4151-5ac6c58f5e4ba1f1f2f7e7e1"),
    );
    (headers, axum::Json(event)).into_response()
}

async fn respond(
    State(fake): State<FakeRuntime>,
    Path((id, kind)): Path<(String, String)>,
    body: Bytes,
) -> StatusCode {
    let value = serde_json::from_slice(&body)
        .unwrap_or(Value::String(String::from_utf8_lossy(&body).into_owned()));
    let _ = fake.posted.send((id, kind, value));
    StatusCode::ACCEPTED
}

async fn init_error(State(fake): State<FakeRuntime>, body: Bytes) -> StatusCode {
    let text = String::from_utf8_lossy(&body).into_owned();
    let _ = fake
        .posted
        .send(("init".into(), "error".into(), Value::String(text)));
    StatusCode::ACCEPTED
}

const KEY: &str = "lambda-test-key";

/// An API Gateway HTTP API v2 / Function URL event, with the bearer token.
fn http_event(method: &str, path: &str, body: Option<&str>) -> Value {
    let mut event = http_event_without_key(method, path, body);
    event["headers"]["authorization"] = Value::String(format!("Bearer {KEY}"));
    event
}

fn http_event_without_key(method: &str, path: &str, body: Option<&str>) -> Value {
    let mut event = json!({
        "version": "2.0",
        "routeKey": "$default",
        "rawPath": path,
        "rawQueryString": "",
        "headers": {
            "content-type": "application/json",
            "host": "abc123.lambda-url.us-east-1.on.aws",
            "user-agent": "lambda-test"
        },
        "requestContext": {
            "accountId": "123456789012",
            "apiId": "abc123",
            "domainName": "abc123.lambda-url.us-east-1.on.aws",
            "domainPrefix": "abc123",
            "http": {
                "method": method,
                "path": path,
                "protocol": "HTTP/1.1",
                "sourceIp": "127.0.0.1",
                "userAgent": "lambda-test"
            },
            "requestId": "req",
            "routeKey": "$default",
            "stage": "$default",
            "time": "12/Mar/2024:19:03:58 +0000",
            "timeEpoch": 1_710_270_238_000_i64
        },
        "isBase64Encoded": false
    });
    if let Some(body) = body {
        event["body"] = Value::String(body.to_owned());
    }
    event
}

const SOLVE: &str = r#"{"problem":"paper-example","state":[3.0,0.15],"horizons":[8,9],"seq":5}"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lambda_events_are_served_by_the_router() {
    let events = VecDeque::from([
        (
            "id-solve".to_owned(),
            http_event("POST", "/v1/solve", Some(SOLVE)),
        ),
        (
            "id-bad".to_owned(),
            http_event(
                "POST",
                "/v1/solve",
                Some(r#"{"problem":"paper-example","state":[1],"horizons":[3]}"#),
            ),
        ),
        (
            "id-health".to_owned(),
            http_event_without_key("GET", "/health", None),
        ),
        (
            "id-no-key".to_owned(),
            http_event_without_key("POST", "/v1/solve", Some(SOLVE)),
        ),
        (
            "id-events-over-http".to_owned(),
            http_event("POST", "/events", Some(SOLVE)),
        ),
        (
            "id-raw".to_owned(),
            serde_json::from_str::<Value>(SOLVE).unwrap(),
        ),
    ]);
    let count = events.len();
    let (posted_tx, mut posted_rx) = mpsc::unbounded_channel();
    let fake = FakeRuntime {
        events: Arc::new(Mutex::new(events)),
        posted: posted_tx,
    };
    let runtime_api = Router::new()
        .route("/2018-06-01/runtime/invocation/next", get(next))
        .route("/2018-06-01/runtime/invocation/{id}/{kind}", post(respond))
        .route("/2018-06-01/runtime/init/error", post(init_error))
        .with_state(fake);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, runtime_api).await });

    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .env("AWS_LAMBDA_RUNTIME_API", addr.to_string())
        .env("AWS_LAMBDA_FUNCTION_NAME", "mpc")
        .env("AWS_LAMBDA_FUNCTION_MEMORY_SIZE", "1024")
        .env("AWS_LAMBDA_FUNCTION_VERSION", "$LATEST")
        .env("MPC_API_KEY", KEY)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .kill_on_drop(true)
        .spawn()
        .unwrap();

    let mut posted = Vec::new();
    for _ in 0..count {
        let item = tokio::time::timeout(Duration::from_secs(60), posted_rx.recv())
            .await
            .expect("the function posted no response within 60 s")
            .unwrap();
        posted.push(item);
    }
    child.kill().await.unwrap();

    let find = |id: &str| -> &Value {
        let (_, kind, body) = posted
            .iter()
            .find(|(i, _, _)| i == id)
            .unwrap_or_else(|| panic!("no response for {id}: {posted:?}"));
        assert_eq!(kind, "response", "{id}: {body}");
        body
    };
    let http_body = |id: &str, status: u64| -> String {
        let response = find(id);
        assert_eq!(response["statusCode"], status, "{id}: {response}");
        assert_eq!(response["isBase64Encoded"], false, "{id}: {response}");
        assert_eq!(
            response["headers"]["content-type"], "application/json",
            "{id}: {response}"
        );
        response["body"].as_str().unwrap().to_owned()
    };

    let solved: SolveResponse = serde_json::from_str(&http_body("id-solve", 200)).unwrap();
    assert_eq!(solved.seq, Some(5));
    let statuses: Vec<Status> = solved.results.iter().map(|r| r.status).collect();
    assert_eq!(statuses, [Status::Infeasible, Status::Optimal]);

    let error: ErrorBody = serde_json::from_str(&http_body("id-bad", 422)).unwrap();
    assert_eq!(error.error.code, "invalid_dimension");

    let health: HealthResponse = serde_json::from_str(&http_body("id-health", 200)).unwrap();
    assert!(health.is_ok());

    let error: ErrorBody = serde_json::from_str(&http_body("id-no-key", 401)).unwrap();
    assert_eq!(error.error.code, "unauthorized");
    // Only a raw invocation reaches /events; over HTTP it is an unknown route.
    let error: ErrorBody = serde_json::from_str(&http_body("id-events-over-http", 404)).unwrap();
    assert_eq!(error.error.code, "not_found");

    // A raw invocation (authorized by IAM, no bearer token) is answered with the solve
    // response itself.
    let raw: SolveResponse = serde_json::from_value(find("id-raw").clone()).unwrap();
    assert_eq!(raw.results.len(), 2);
    assert_eq!(raw.results[1].inputs, solved.results[1].inputs);
}

#[tokio::test]
async fn lambda_mode_without_its_environment_fails_clearly() {
    let output = tokio::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .env("AWS_LAMBDA_RUNTIME_API", "127.0.0.1:9")
        .env_remove("AWS_LAMBDA_FUNCTION_NAME")
        .env_remove("AWS_LAMBDA_FUNCTION_MEMORY_SIZE")
        .env_remove("AWS_LAMBDA_FUNCTION_VERSION")
        .output()
        .await
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("AWS_LAMBDA_FUNCTION_NAME"), "{stderr}");
}
