//! The HTTP API documented in `mpc-function/README.md` ("Endpoints") is the one served:
//! the request example is solved by the real engine and answered as the response
//! example says, the field tables list exactly the wire types' fields, the error table
//! lists every code of `mpc_protocol::code` with the status the router answers, and the
//! limits are the defaults of the code.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use axum::body::{Body, to_bytes};
use axum::http::{Request, header};
use common::engine;
use mpc_function::http::parse_solve_request;
use mpc_function::{ApiKey, AppOptions, AppState, EngineConfig, app};
use mpc_protocol::{
    ErrorBody, HorizonResult, Limits, ProblemDims, ProblemsResponse, Rows, SolveRequest,
    SolveResponse, Status,
};
use plant_model::catalog;
use tower::ServiceExt;

const README: &str = include_str!("../README.md");
/// The source of `mpc_protocol::code`, read to list every code it defines.
const ERROR_RS: &str = include_str!("../protocol/src/error.rs");
/// The crate docs of `mpc-protocol`, which have an error table too.
const PROTOCOL_LIB_RS: &str = include_str!("../protocol/src/lib.rs");

/// The text of the README section that starts with the heading line `heading`, up to
/// the next heading of the same or a higher level.
fn section(heading: &str) -> &'static str {
    let level = heading.split(' ').next().unwrap_or("").len();
    let start = README
        .find(&format!("\n{heading}\n"))
        .unwrap_or_else(|| panic!("README.md has no heading {heading:?}"));
    let body = &README[start + heading.len() + 2..];
    let end = body
        .lines()
        .scan(0usize, |offset, line| {
            let at = *offset;
            *offset += line.len() + 1;
            Some((at, line))
        })
        .find(|(_, line)| {
            let hashes = line.chars().take_while(|&c| c == '#').count();
            hashes > 0 && hashes <= level && line[hashes..].starts_with(' ')
        })
        .map_or(body.len(), |(at, _)| at);
    &body[..end]
}

fn only_json_block(heading: &str) -> String {
    let found = test_support::fenced_blocks(section(heading), "json");
    assert_eq!(found.len(), 1, "{heading}: expected one ```json block");
    found.into_iter().next().unwrap_or_default()
}

/// The first column (a `code` span) and the other cells of every row of the tables in
/// `text`.
fn table_rows(text: &str) -> Vec<(String, Vec<String>)> {
    text.lines()
        .filter_map(|line| line.strip_prefix("| `"))
        .filter_map(|rest| {
            let (key, rest) = rest.split_once('`')?;
            let cells = rest
                .split('|')
                .skip(1)
                .map(|c| c.trim().to_owned())
                .collect();
            Some((key.to_owned(), cells))
        })
        .collect()
}

fn keys_of(value: &serde_json::Value) -> BTreeSet<String> {
    value
        .as_object()
        .expect("an object")
        .keys()
        .cloned()
        .collect()
}

fn request_example() -> String {
    only_json_block("### `POST /v1/solve`: the request")
}

fn response_example() -> SolveResponse {
    let text = only_json_block("### `POST /v1/solve`: the response");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("README response example: {e}"))
}

fn close(a: &Rows, b: &Rows, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: row count");
    for (i, (ra, rb)) in a.iter().zip(b.iter()).enumerate() {
        assert_eq!(ra.len(), rb.len(), "{what}[{i}]");
        for (j, (x, y)) in ra.iter().zip(rb).enumerate() {
            assert!(
                (x - y).abs() <= 1e-6,
                "{what}[{i}][{j}]: README {x}, solved {y}"
            );
        }
    }
}

#[test]
fn the_request_example_is_solved_as_the_response_example_says() {
    let request = parse_solve_request(request_example().as_bytes())
        .unwrap_or_else(|e| panic!("README request example is rejected: {e}"));
    let solved = engine().solve(&request).unwrap();
    let documented = response_example();
    let update = "update the response example of mpc-function/README.md";
    assert_eq!(solved.request_id, documented.request_id, "{update}");
    assert_eq!(solved.seq, documented.seq, "{update}");
    assert_eq!(solved.problem, documented.problem, "{update}");
    assert_eq!(solved.fingerprint, documented.fingerprint, "{update}");
    assert_eq!(solved.results.len(), documented.results.len(), "{update}");
    for (got, doc) in solved.results.iter().zip(&documented.results) {
        let h = got.horizon;
        assert_eq!(got.horizon, doc.horizon, "{update}");
        assert_eq!(got.status, doc.status, "N = {h}: {update}");
        assert_eq!(got.message, doc.message, "N = {h}: {update}");
        // Iteration counts and times are the solver's, not the API's: they may change
        // with the solver (the README says so); only whether a solve ran must agree.
        assert_eq!(
            got.iterations > 0,
            doc.iterations > 0,
            "N = {h}: iterations {} (README {}): {update}",
            got.iterations,
            doc.iterations
        );
        match (got.cost, doc.cost) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-6, "N = {h}: cost {a} vs {b}"),
            (a, b) => assert_eq!(a, b, "N = {h}: cost, {update}"),
        }
        for (what, a, b) in [
            ("inputs", &got.inputs, &doc.inputs),
            ("states", &got.states, &doc.states),
        ] {
            match (a, b) {
                (Some(a), Some(b)) => close(b, a, &format!("N = {h}: {what}")),
                (a, b) => assert_eq!(a.is_some(), b.is_some(), "N = {h}: {what}, {update}"),
            }
        }
        doc.validate_plan(ProblemDims {
            states: 2,
            inputs: 1,
        })
        .unwrap();
    }
    // What the README says about the example: the first state and the optimal plan.
    let optimal = &documented.results[1];
    assert_eq!(optimal.status, Status::Optimal);
    assert_eq!(
        &optimal.states.as_ref().unwrap()[0],
        request.state.as_slice()
    );
    assert_eq!(documented.results[0].status, Status::Infeasible);
}

#[tokio::test]
async fn the_request_example_is_answered_over_http() {
    let router = app(AppState::new(engine(), quiet()));
    let (status, body) = send(router, solve(&request_example())).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let response: SolveResponse = serde_json::from_slice(&body).unwrap();
    assert_eq!(response.results.len(), response_example().results.len());
}

#[test]
fn the_field_tables_list_exactly_the_wire_fields() {
    let rows = |s: &str| -> BTreeSet<String> {
        table_rows(section(s)).into_iter().map(|(k, _)| k).collect()
    };
    let full_request = SolveRequest {
        problem: Some(String::new()),
        spec: Some(serde_json::json!({})),
        state: vec![],
        reference: Some(vec![]),
        horizons: vec![],
        deadline_ms: Some(0.0),
        request_id: Some(String::new()),
        seq: Some(0),
        fingerprint: Some(String::new()),
        initial_inputs: Some(Rows::new()),
    };
    assert_eq!(
        rows("### `POST /v1/solve`: the request"),
        keys_of(&serde_json::to_value(&full_request).unwrap()),
        "the request table of mpc-function/README.md"
    );
    let result = HorizonResult {
        horizon: 1,
        status: Status::Optimal,
        cost: Some(0.0),
        inputs: Some(Rows::new()),
        states: Some(Rows::new()),
        iterations: 0,
        solve_time_us: 0,
        message: Some(String::new()),
    };
    let response = SolveResponse {
        request_id: Some(String::new()),
        seq: Some(0),
        problem: String::new(),
        fingerprint: Some(String::new()),
        results: vec![result.clone()],
        total_time_us: 0,
    };
    let mut documented = rows("### `POST /v1/solve`: the response");
    let mut wire = keys_of(&serde_json::to_value(&response).unwrap());
    wire.extend(keys_of(&serde_json::to_value(&result).unwrap()));
    // The status table of the same section lists the statuses.
    for status in [
        Status::Optimal,
        Status::Infeasible,
        Status::Skipped,
        Status::Failed,
    ] {
        assert!(documented.remove(status.as_str()), "status {status}");
    }
    assert_eq!(
        documented, wire,
        "the response tables of mpc-function/README.md"
    );
}

#[test]
fn the_problems_and_error_examples_are_what_the_function_sends() {
    let text = only_json_block("### `GET /health` and `GET /v1/problems`");
    let listed: ProblemsResponse = serde_json::from_str(&text).unwrap();
    assert_eq!(listed.problems[..], engine().problems().problems[..1]);
    let text = only_json_block("### Errors");
    let example: ErrorBody = serde_json::from_str(&text).unwrap();
    let request =
        parse_solve_request(br#"{"problem": "paper-example", "state": [0], "horizons": [1]}"#)
            .unwrap();
    let err = engine().solve(&request).unwrap_err();
    assert_eq!(err.body(), example);
}

/// Every code defined in `mpc_protocol::code`, read from its source so that a new
/// code cannot be added without documenting it.
fn defined_codes() -> BTreeSet<String> {
    let module = ERROR_RS
        .split("pub mod code {")
        .nth(1)
        .expect("error.rs defines `pub mod code`");
    let module = &module[..module.find("\n}").expect("the end of `mod code`")];
    let codes: BTreeSet<String> = module
        .lines()
        .filter_map(|line| line.trim().strip_prefix("pub const "))
        .filter_map(|rest| rest.split('"').nth(1))
        .map(str::to_owned)
        .collect();
    // The constants the test knows by name are among them.
    for code in [
        mpc_protocol::code::INVALID_DIMENSION,
        mpc_protocol::code::TIMEOUT,
    ] {
        assert!(codes.contains(code), "{code}");
    }
    codes
}

fn documented_statuses() -> BTreeMap<String, u16> {
    table_rows(section("### Errors"))
        .into_iter()
        .map(|(code, cells)| {
            let status = cells[0]
                .parse()
                .unwrap_or_else(|_| panic!("{code}: status {:?}", cells[0]));
            (code, status)
        })
        .collect()
}

fn quiet() -> AppOptions {
    AppOptions {
        log_requests: false,
        ..AppOptions::default()
    }
}

fn solve(body: &str) -> Request<Body> {
    Request::post("/v1/solve")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body.to_owned()))
        .unwrap()
}

async fn send(router: axum::Router, request: Request<Body>) -> (u16, Vec<u8>) {
    let response = router.oneshot(request).await.unwrap();
    let status = response.status().as_u16();
    let body = to_bytes(response.into_body(), usize::MAX).await.unwrap();
    (status, body.to_vec())
}

#[tokio::test]
async fn the_error_table_lists_every_code_with_the_status_answered() {
    let documented = documented_statuses();
    let defined = defined_codes();
    assert_eq!(
        documented.keys().cloned().collect::<BTreeSet<_>>(),
        defined,
        "the error table of mpc-function/README.md and mpc_protocol::code differ"
    );

    let options = |f: fn(&mut AppOptions)| {
        let mut o = quiet();
        f(&mut o);
        o
    };
    let get = |path: &str| Request::get(path).body(Body::empty()).unwrap();
    let many: Vec<u32> = (1..=65).collect();
    let mut slow_spec = serde_json::to_value(catalog::raw("ball-and-beam").unwrap()).unwrap();
    slow_spec["name"] = "slow-to-design".into();
    let slow = serde_json::json!({"spec": slow_spec, "state": [0, 0, 0], "horizons": [3]});
    let good = r#"{"problem":"paper-example","state":[0,0],"horizons":[3]}"#;
    // One request per code that a client can cause, with the options that cause it.
    let cases: Vec<(&str, AppOptions, Request<Body>)> = vec![
        ("malformed_json", quiet(), solve("not json")),
        (
            "missing_field",
            quiet(),
            solve(r#"{"problem":"paper-example","horizons":[3]}"#),
        ),
        (
            "invalid_field",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[0,"x"],"horizons":[3]}"#),
        ),
        (
            "conflicting_fields",
            quiet(),
            solve(r#"{"problem":"paper-example","spec":{},"state":[0,0],"horizons":[3]}"#),
        ),
        (
            "unauthorized",
            options(|o| o.api_key = ApiKey::new("k3y")),
            solve(good),
        ),
        (
            "unknown_problem",
            quiet(),
            solve(r#"{"problem":"nope","state":[0,0],"horizons":[3]}"#),
        ),
        ("not_found", quiet(), get("/v2/solve")),
        ("method_not_allowed", quiet(), get("/v1/solve")),
        (
            "payload_too_large",
            options(|o| o.body_limit_bytes = 16),
            solve(good),
        ),
        (
            "unsupported_media_type",
            quiet(),
            Request::post("/v1/solve")
                .header(header::CONTENT_TYPE, "text/plain")
                .body(Body::from(good))
                .unwrap(),
        ),
        (
            "invalid_dimension",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[0],"horizons":[3]}"#),
        ),
        (
            "non_finite",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[NaN,0],"horizons":[3]}"#),
        ),
        (
            "invalid_horizon",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[0,0],"horizons":[0]}"#),
        ),
        (
            "too_many_horizons",
            quiet(),
            solve(
                &serde_json::json!({"problem": "paper-example", "state": [0, 0], "horizons": many})
                    .to_string(),
            ),
        ),
        (
            "invalid_deadline",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[0,0],"horizons":[3],"deadline_ms":-1}"#),
        ),
        (
            "invalid_spec",
            quiet(),
            solve(r#"{"spec":{"name":"x"},"state":[0,0],"horizons":[3]}"#),
        ),
        (
            "invalid_reference",
            quiet(),
            solve(r#"{"problem":"paper-example","state":[0,0],"reference":[1,1],"horizons":[3]}"#),
        ),
        (
            "timeout",
            options(|o| o.timeout = Duration::from_millis(1)),
            solve(&slow.to_string()),
        ),
    ];
    let mut covered = BTreeSet::new();
    for (code, options, request) in cases {
        let (status, body) = send(app(AppState::new(engine(), options)), request).await;
        let text = String::from_utf8_lossy(&body);
        let error: ErrorBody =
            serde_json::from_slice(&body).unwrap_or_else(|e| panic!("{code}: {e}: {text}"));
        assert_eq!(error.error.code, code, "{text}");
        assert_eq!(
            Some(&status),
            documented.get(code),
            "{code}: the README's status differs from the one answered"
        );
        covered.insert(code.to_owned());
    }
    // `overloaded`: one design thread and no queue; while it designs one inline spec, a
    // second is refused at once.
    {
        let engine = mpc_function::Engine::with_catalog(EngineConfig {
            design_threads: 1,
            design_queue: 0,
            ..EngineConfig::default()
        })
        .unwrap();
        let router = app(AppState::new(engine, quiet()));
        let busy = |states: usize| {
            serde_json::json!({
                "spec": test_support::linear_chain_spec(states),
                "state": vec![0.0; states],
                "horizons": [3],
            })
            .to_string()
        };
        let first = tokio::spawn(send(router.clone(), solve(&busy(20))));
        tokio::time::sleep(Duration::from_millis(200)).await;
        let (status, body) = send(router, solve(&busy(19))).await;
        let text = String::from_utf8_lossy(&body);
        let error: ErrorBody =
            serde_json::from_slice(&body).unwrap_or_else(|e| panic!("{e}: {text}"));
        assert_eq!(error.error.code, "overloaded", "{text}");
        assert_eq!(Some(&status), documented.get("overloaded"), "{text}");
        covered.insert("overloaded".to_owned());
        first.abort();
    }
    // The crate docs of mpc-protocol list the same codes with the same statuses.
    let crate_docs: String = PROTOCOL_LIB_RS
        .lines()
        .filter_map(|line| line.strip_prefix("//! "))
        .collect::<Vec<_>>()
        .join("\n");
    let crate_docs = crate_docs
        .split("# Error codes")
        .nth(1)
        .expect("mpc-protocol's crate docs have `# Error codes`");
    let crate_table: BTreeMap<String, u16> = table_rows(crate_docs)
        .into_iter()
        .map(|(code, cells)| (code, cells[0].parse().unwrap_or(0)))
        .collect();
    assert_eq!(
        crate_table, documented,
        "the error tables of mpc-protocol's crate docs and mpc-function/README.md differ"
    );
    // `internal` is a bug that no request can cause on purpose.
    assert_eq!(documented.get("internal"), Some(&500));
    covered.insert("internal".to_owned());
    assert_eq!(covered, defined, "a code without a request that causes it");
}

#[test]
fn the_limits_are_the_defaults_of_the_code() {
    let rows = table_rows(section("### Limits"));
    // (flag, documented default)
    let defaults: BTreeMap<String, String> = section("### Limits")
        .lines()
        .filter(|line| {
            line.starts_with("| ") && !line.starts_with("| limit") && !line.starts_with("|--")
        })
        .map(|line| {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            (cells[3].to_owned(), cells[2].to_owned())
        })
        .collect();
    assert!(
        rows.is_empty(),
        "the limits table starts with the limit, not a code span"
    );
    let config = EngineConfig::default();
    assert_eq!(AppOptions::DEFAULT_BODY_LIMIT_BYTES, 1 << 20);
    assert_eq!(defaults["`--body-limit-bytes`"], "1 MiB");
    assert_eq!(
        defaults["`--max-horizon`"],
        Limits::DEFAULT_MAX_HORIZON.to_string()
    );
    assert_eq!(
        defaults["`--max-horizons`"],
        Limits::DEFAULT_MAX_HORIZONS.to_string()
    );
    assert_eq!(
        defaults["`--max-inline-states`"],
        config.max_inline_states.to_string()
    );
    assert_eq!(
        defaults["(library: `EngineConfig::inline_cache`)"],
        config.inline_cache.to_string()
    );
    assert_eq!(
        defaults["`--timeout-ms`"],
        format!("{} ms", AppOptions::DEFAULT_TIMEOUT.as_millis())
    );
    assert_eq!(
        defaults["`--inline-design-budget-ms`"],
        format!("{} ms", config.inline_design_budget.as_millis())
    );
    assert_eq!(
        defaults["`--design-queue`"],
        config.design_queue.to_string()
    );
    assert_eq!(
        defaults["`--startup-design-budget-s`"],
        format!("{} s", config.startup_design_budget.as_secs())
    );
    assert_eq!(defaults["`--heavy-queue`"], config.heavy_queue.to_string());
    assert_eq!(
        defaults["`--header-read-timeout-ms`"].replace(' ', ""),
        format!("{}ms", AppOptions::DEFAULT_HEADER_READ_TIMEOUT.as_millis())
    );
    assert_eq!(
        defaults["`--max-connections`"],
        AppOptions::DEFAULT_MAX_CONNECTIONS.to_string()
    );
}

/// The top-level README's curl example of the function: its request is solved with the
/// statuses, messages and costs of the answer it shows.
#[test]
fn the_top_level_readmes_curl_example_is_answered_as_it_shows() {
    const TOP: &str = include_str!("../../README.md");
    let section = TOP
        .split("\n## The MPC function\n")
        .nth(1)
        .and_then(|rest| rest.split("\n## ").next())
        .expect("README.md has a section \"The MPC function\"");
    let request = section
        .split("-d '")
        .nth(1)
        .and_then(|rest| rest.split('\'').next())
        .expect("the section's curl sends a body with -d '...'");
    let answer = section
        .split("```text\n")
        .nth(1)
        .and_then(|rest| rest.split("```").next())
        .expect("the section shows the answer in a text block");
    let request = parse_solve_request(request.as_bytes()).unwrap();
    let solved = engine().solve(&request).unwrap();
    let update = "update the answer of the curl example in README.md";
    let shown: Vec<&str> = answer.split("{\"horizon\":").skip(1).collect();
    assert_eq!(shown.len(), solved.results.len(), "{update}");
    for (got, text) in solved.results.iter().zip(shown) {
        let h = got.horizon;
        let status = serde_json::to_string(&got.status).unwrap();
        assert!(
            text.starts_with(&format!("{h},\"status\":{status}")),
            "N = {h} is {status}: {update}"
        );
        if let Some(message) = &got.message {
            assert!(
                text.contains(&format!("\"message\":{}", serde_json::json!(message))),
                "N = {h}: message {message:?}, {update}"
            );
        }
        if let Some(cost) = got.cost {
            assert!(
                text.contains(&format!("\"cost\":{cost}")),
                "N = {h}: cost {cost}, {update}"
            );
        }
    }
    assert!(
        answer.contains(&format!("\"problem\":\"{}\"", solved.problem)),
        "{update}"
    );
}
