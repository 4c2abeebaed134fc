//! The real binary on a free loopback port, driven by `mpc-client`: the API's
//! routes, the bearer token, the per-request log line (without the key), `PORT`, and
//! graceful shutdown on SIGTERM.

use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mpc_client::{Client, ClientConfig, ClientError};
use mpc_protocol::{SolveRequest, Status};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

const KEY: &str = "e2e-secret-key-5f3a";

struct Server {
    child: Child,
    url: String,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Server {
    /// Starts the binary and waits for its "listening on" line.
    async fn start(args: &[&str], env: &[(&str, &str)]) -> Self {
        let mut command = Command::new(env!("CARGO_BIN_EXE_mpc-function"));
        command
            .args(args)
            .env_remove("MPC_API_KEY")
            .env_remove("PORT")
            .env_remove("AWS_LAMBDA_RUNTIME_API")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true);
        for (k, v) in env {
            command.env(k, v);
        }
        let mut child = command.spawn().expect("start mpc-function");
        let stdout = child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let (url_tx, url_rx) = tokio::sync::oneshot::channel();
        let sink = Arc::clone(&lines);
        // Keep reading stdout for the whole run so the pipe never fills up.
        tokio::spawn(async move {
            let mut url_tx = Some(url_tx);
            let mut reader = BufReader::new(stdout).lines();
            while let Ok(Some(line)) = reader.next_line().await {
                if let Some(url) = line.strip_prefix("mpc-function: listening on ") {
                    if let Some(tx) = url_tx.take() {
                        let _ = tx.send(url.to_owned());
                    }
                }
                sink.lock().unwrap().push(line);
            }
        });
        let url = tokio::time::timeout(Duration::from_secs(60), url_rx)
            .await
            .expect("server did not start within 60 s")
            .expect("server exited before listening");
        Self { child, url, lines }
    }

    fn client(&self, api_key: Option<&str>) -> Client {
        Client::new(ClientConfig {
            api_key: api_key.map(str::to_owned),
            timeout: Duration::from_secs(60),
            ..ClientConfig::new(self.url.clone())
        })
        .unwrap()
    }

    /// Sends SIGTERM and waits for the exit; returns whether it exited successfully.
    async fn terminate(mut self) -> (bool, Vec<String>) {
        let pid = self.child.id().expect("still running").to_string();
        let status = std::process::Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap();
        assert!(status.success());
        let exit = tokio::time::timeout(Duration::from_secs(20), self.child.wait())
            .await
            .expect("no exit within 20 s of SIGTERM")
            .unwrap();
        // Let the reader drain the last lines.
        tokio::time::sleep(Duration::from_millis(100)).await;
        let lines = self.lines.lock().unwrap().clone();
        (exit.success(), lines)
    }
}

fn paper_example() -> SolveRequest {
    SolveRequest {
        problem: Some("paper-example".into()),
        state: vec![3.0, 0.15],
        horizons: vec![8, 9, 10],
        request_id: Some("e2e".into()),
        ..SolveRequest::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_serves_the_api_with_a_key() {
    let server = Server::start(&["--listen", "127.0.0.1:0", "--api-key", KEY], &[]).await;
    let client = server.client(Some(KEY));
    assert!(client.health().await.unwrap().is_ok());
    assert_eq!(
        client.problems().await.unwrap().problems.len(),
        plant_model::catalog::NAMES.len()
    );
    let response = client.solve(&paper_example()).await.unwrap();
    let statuses: Vec<Status> = response.results.iter().map(|r| r.status).collect();
    assert_eq!(
        statuses,
        [Status::Infeasible, Status::Optimal, Status::Optimal]
    );
    assert_eq!(response.request_id.as_deref(), Some("e2e"));

    // The binary continues a plan whose terminal constraint is inactive with the LQR
    // instead of solving the longer horizon: alpha = (-1, 0.16) is in the terminal set.
    let inside = SolveRequest {
        state: vec![-1.0, 0.16],
        horizons: vec![1, 5],
        ..paper_example()
    };
    let response = client.solve(&inside).await.unwrap();
    assert!(response.results[0].iterations > 0);
    assert_eq!(response.results[1].status, Status::Optimal);
    assert_eq!(response.results[1].iterations, 0, "{response:?}");

    // Health stays open; everything else needs the key.
    assert!(server.client(None).health().await.unwrap().is_ok());
    for key in [None, Some("wrong")] {
        match server.client(key).solve(&paper_example()).await {
            Err(ClientError::Status { status, code, .. }) => {
                assert_eq!((status, code.as_str()), (401, "unauthorized"));
            }
            other => panic!("expected 401, got {other:?}"),
        }
    }
    // A rejection from the server comes back as the API's JSON error body.
    let bad = SolveRequest {
        state: vec![0.0],
        ..paper_example()
    };
    match client.solve(&bad).await {
        Err(ClientError::Status { status, code, .. }) => {
            assert_eq!((status, code.as_str()), (422, "invalid_dimension"));
        }
        other => panic!("expected 422, got {other:?}"),
    }

    let (success, lines) = server.terminate().await;
    assert!(success, "exit after SIGTERM: {lines:?}");
    let requests: Vec<&String> = lines.iter().filter(|l| l.contains(" method=")).collect();
    assert_eq!(requests.len(), 8, "one log line per request: {lines:?}");
    assert!(requests.iter().any(|l| l.contains("status=401")));
    assert!(
        requests
            .iter()
            .any(|l| l.contains("path=\"/v1/solve\" status=200") && l.contains("solve_us="))
    );
    assert!(
        lines
            .iter()
            .all(|l| !l.contains(KEY) && !l.contains("wrong")),
        "the key must never be logged: {lines:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn port_variable_selects_the_port_on_all_interfaces() {
    let port = {
        let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        probe.local_addr().unwrap().port()
    };
    let port = port.to_string();
    let server = Server::start(&["--quiet"], &[("PORT", &port)]).await;
    assert_eq!(server.url, format!("http://0.0.0.0:{port}"));
    let client = Client::new(ClientConfig::new(format!("http://127.0.0.1:{port}"))).unwrap();
    assert!(client.health().await.unwrap().is_ok());
    let (success, lines) = server.terminate().await;
    assert!(success);
    assert!(
        lines.iter().all(|l| !l.contains(" method=")),
        "--quiet logs no requests: {lines:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_lets_an_in_flight_request_finish() {
    // One worker thread, Clarabel (the slower solver) and every horizon solved: 64
    // horizons of 137..200 steps take well over 100 ms even in release (distinct: a
    // repeated horizon is solved once).
    let server = Server::start(
        &[
            "--listen",
            "127.0.0.1:0",
            "--timeout-ms",
            "60000",
            "--threads",
            "1",
            "--solver",
            "clarabel",
            "--solve-every-horizon",
        ],
        &[],
    )
    .await;
    let client = server.client(None);
    let slow = SolveRequest {
        problem: Some("ball-and-beam".into()),
        state: vec![0.1, 0.0, 0.0],
        horizons: (137..=200).collect(),
        ..SolveRequest::default()
    };
    let in_flight = tokio::spawn(async move { client.solve(&slow).await });
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (success, lines) = server.terminate().await;
    let response = in_flight
        .await
        .unwrap()
        .expect("in-flight request answered");
    assert_eq!(response.results.len(), 64);
    assert!(response.results.iter().all(|r| r.status == Status::Optimal));
    assert!(success, "{lines:?}");
    // The request really was in flight: the server logged the shutdown before it
    // logged the request's completion.
    let position = |needle: &str| lines.iter().position(|l| l.contains(needle));
    let shutdown = position("shutting down").expect("shutdown logged");
    let solved = position("path=\"/v1/solve\"").expect("request logged");
    assert!(shutdown < solved, "{lines:?}");
}

/// The inline request of `spec` from the zero state, horizons 6 and 10.
fn inline(spec: serde_json::Value) -> SolveRequest {
    let states = spec["dynamics"]["states"]
        .as_array()
        .map_or_else(|| spec["A"].as_array().map_or(0, Vec::len), Vec::len);
    serde_json::from_value(serde_json::json!({
        "spec": spec, "state": vec![0.0; states], "horizons": [6, 10],
    }))
    .unwrap()
}

/// The catalog's nonlinear ball and beam with `substeps` integrator steps per sample
/// (1000: about half a minute of design).
fn substeps_spec(substeps: u32) -> serde_json::Value {
    let mut spec =
        serde_json::to_value(plant_model::catalog::raw("ball-and-beam-nonlinear").unwrap())
            .unwrap();
    spec["name"] = format!("substeps-{substeps}").into();
    spec["dynamics"]["integrator"]["substeps"] = substeps.into();
    spec
}

/// Sends `count` normal requests one after another while `busy` is not finished;
/// returns every status (200 as `Ok`).
async fn normal_requests_meanwhile<T>(
    client: &Client,
    busy: &tokio::task::JoinHandle<T>,
) -> Vec<Result<(), ClientError>> {
    let mut answers = Vec::new();
    while !busy.is_finished() {
        answers.push(client.solve(&paper_example()).await.map(|_| ()));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    answers
}

/// Three distinct costly inline specs: two 20- and 19-state chains whose terminal sets
/// take seconds, and a nonlinear spec with 1000 sub-steps (half a minute).
fn costly_requests() -> Vec<SolveRequest> {
    vec![
        inline(test_support::linear_chain_spec(20)),
        inline(test_support::linear_chain_spec(19)),
        inline(substeps_spec(1000)),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn costly_inline_specs_do_not_starve_normal_requests_and_are_answered_with_why() {
    let server = Server::start(&["--listen", "127.0.0.1:0", "--quiet"], &[]).await;
    let client = server.client(None);
    let costly = costly_requests();
    let started = std::time::Instant::now();
    let busy = {
        let client = server.client(None);
        tokio::spawn(async move {
            let mut answers = Vec::new();
            let handles: Vec<_> = costly
                .into_iter()
                .map(|request| {
                    let client = client.clone();
                    tokio::spawn(async move { client.solve(&request).await })
                })
                .collect();
            for handle in handles {
                answers.push(handle.await.unwrap());
            }
            answers
        })
    };
    let normal = normal_requests_meanwhile(&client, &busy).await;
    let costly = busy.await.unwrap();
    assert!(normal.len() >= 10, "{} normal requests", normal.len());
    assert!(normal.iter().all(Result::is_ok), "{normal:?}");
    // Each costly request got a clear answer within the server-side timeout: 422 when
    // its design ran out of budget (or was refused at once), 503 when it waited longer.
    for answer in &costly {
        match answer {
            Err(ClientError::Status {
                status,
                code,
                message,
            }) => {
                assert!(
                    (*status == 422 && code == "invalid_spec" && message.contains("budget"))
                        || (*status == 503 && (code == "timeout" || code == "overloaded")),
                    "{status} {code}: {message}"
                );
            }
            other => panic!("a costly spec was answered {other:?}"),
        }
    }
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    // A refusal for the budget is kept: asked again, that spec is answered at once.
    let refused = costly
        .iter()
        .position(|answer| matches!(answer, Err(ClientError::Status { status: 422, .. })))
        .expect("one design ran out of its budget");
    let again = std::time::Instant::now();
    let err = client.solve(&costly_requests()[refused]).await.unwrap_err();
    assert!(
        matches!(&err, ClientError::Status { status: 422, message, .. } if message.contains("time budget of 2000 ms")),
        "{err}"
    );
    assert!(
        again.elapsed() < Duration::from_millis(500),
        "{:?}",
        again.elapsed()
    );
    assert!(client.health().await.unwrap().is_ok());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_solves_run_beside_normal_requests() {
    // A 50-state chain loaded at start-up (no terminal set), asked for N = 200 twice at
    // once: heavy requests, solved on the heavy lane.
    let dir = std::env::temp_dir().join(format!("mpc-e2e-heavy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut spec = test_support::linear_chain_spec(50);
    spec["name"] = "chain-50".into();
    spec["terminal"] = "none".into();
    // Fifty decoupled stable modes (0.5..0.99), each driven by the input: the chain's
    // couplings alone make its DARE too ill-conditioned at 50 states.
    let a: Vec<Vec<f64>> = (0..50)
        .map(|i| {
            (0..50)
                .map(|j| {
                    if i == j {
                        0.5 + 0.01 * f64::from(i)
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    spec["A"] = serde_json::json!(a);
    spec["B"] = serde_json::json!(vec![[0.1]; 50]);
    let path = dir.join("chain-50.json");
    std::fs::write(&path, spec.to_string()).unwrap();
    let server = Server::start(
        &[
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--problems",
            path.to_str().unwrap(),
            "--timeout-ms",
            "60000",
        ],
        &[],
    )
    .await;
    let client = server.client(None);
    let heavy = SolveRequest {
        problem: Some("chain-50".into()),
        state: vec![0.5; 50],
        horizons: vec![200, 199],
        ..SolveRequest::default()
    };
    let busy = {
        let client = server.client(None);
        tokio::spawn(async move {
            let (a, b) = tokio::join!(client.solve(&heavy), client.solve(&heavy));
            (a.map(|_| ()), b.map(|_| ()))
        })
    };
    tokio::time::sleep(Duration::from_millis(50)).await;
    let normal = normal_requests_meanwhile(&client, &busy).await;
    let (a, b) = busy.await.unwrap();
    assert!(a.is_ok() && b.is_ok(), "{a:?} {b:?}");
    assert!(!normal.is_empty());
    assert!(normal.iter().all(Result::is_ok), "{normal:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expressions_that_overflowed_a_worker_stack_are_422_and_the_server_lives_on() {
    // The attacks that aborted the process (exit 134) through one worker's 2 MiB stack.
    let server = Server::start(&["--listen", "127.0.0.1:0"], &[]).await;
    let client = server.client(None);
    for (what, f0) in [
        (
            "2000 parentheses",
            format!("{}v{}", "(".repeat(2000), ")".repeat(2000)),
        ),
        ("20 000 signs", format!("{}v", "-".repeat(20_000))),
        ("10 000 powers", format!("v{}", "^1".repeat(10_000))),
        (
            "10 000 sines",
            format!("{}v{}", "sin(".repeat(10_000), ")".repeat(10_000)),
        ),
    ] {
        let mut spec = substeps_spec(4);
        spec["dynamics"]["f"][0] = f0.into();
        match client.solve(&inline(spec)).await {
            Err(ClientError::Status { status, code, .. }) => {
                assert_eq!((status, code.as_str()), (422, "invalid_spec"), "{what}");
            }
            other => panic!("{what}: {other:?}"),
        }
        assert!(client.health().await.unwrap().is_ok(), "{what}: alive");
    }
    assert!(client.solve(&paper_example()).await.is_ok());
    let (clean, _) = server.terminate().await;
    assert!(clean);
}

#[test]
fn a_problems_spec_past_the_startup_budget_stops_the_start_with_exit_2() {
    let dir = std::env::temp_dir().join(format!("mpc-e2e-budget-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("slow.json");
    std::fs::write(&path, substeps_spec(1000).to_string()).unwrap();
    let started = std::time::Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .args(["--listen", "127.0.0.1:0", "--startup-design-budget-s", "1"])
        .arg("--problems")
        .arg(&path)
        .env_remove("AWS_LAMBDA_RUNTIME_API")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("slow.json") && stderr.contains("budget"),
        "{stderr}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "{:?}",
        started.elapsed()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_problems_spec_nested_past_the_limit_stops_the_start_with_exit_2() {
    let dir = std::env::temp_dir().join(format!("mpc-e2e-deep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("deep.json");
    let mut spec = substeps_spec(4);
    spec["dynamics"]["f"][0] = format!("{}v{}", "(".repeat(10_000), ")".repeat(10_000)).into();
    std::fs::write(&path, spec.to_string()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .args(["--listen", "127.0.0.1:0"])
        .arg("--problems")
        .arg(&path)
        .env_remove("AWS_LAMBDA_RUNTIME_API")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    for w in ["deep.json", "dynamics.f[0]", "levels deep"] {
        assert!(stderr.contains(w), "{w:?} not in {stderr}");
    }
    assert!(stderr.len() < 1000, "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A spec file beside a harness scenario (copied from `harness/scenarios/`).
fn spec_and_scenario_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("mpc-e2e-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut spec =
        serde_json::to_value(plant_model::catalog::raw("paper-example").unwrap()).unwrap();
    spec["name"] = "beside-a-scenario".into();
    std::fs::write(dir.join("a-spec.json"), spec.to_string()).unwrap();
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../harness/scenarios/assisted-shortest.toml");
    std::fs::copy(scenario, dir.join("b-scenario.toml")).unwrap();
    dir
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_problems_directory_skips_a_scenario_with_one_line_and_loads_the_spec() {
    let dir = spec_and_scenario_dir("skip");
    let server = Server::start(
        &[
            "--listen",
            "127.0.0.1:0",
            "--problems",
            dir.to_str().unwrap(),
        ],
        &[],
    )
    .await;
    let listed: Vec<String> = server
        .client(None)
        .problems()
        .await
        .unwrap()
        .problems
        .into_iter()
        .map(|p| p.name)
        .collect();
    assert!(
        listed.contains(&"beside-a-scenario".to_owned()),
        "{listed:?}"
    );
    let (ok, lines) = server.terminate().await;
    assert!(ok, "{lines:?}");
    let skipped: Vec<&String> = lines.iter().filter(|l| l.contains("skipped")).collect();
    assert_eq!(skipped.len(), 1, "{lines:?}");
    assert!(
        skipped[0].starts_with("mpc-function: skipped ")
            && skipped[0].contains("b-scenario.toml")
            && skipped[0].contains("harness scenario"),
        "{}",
        skipped[0]
    );
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("mpc-function: loaded beside-a-scenario from")),
        "{lines:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_scenario_given_as_the_problems_file_stops_the_start_with_exit_2_and_one_line() {
    let dir = spec_and_scenario_dir("scenario-file");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .args(["--listen", "127.0.0.1:0"])
        .arg("--problems")
        .arg(dir.join("b-scenario.toml"))
        .env_remove("AWS_LAMBDA_RUNTIME_API")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("mpc-function: cannot load --problems: ")
            && stderr.contains("b-scenario.toml: not a spec but a harness scenario"),
        "{stderr}"
    );
    // A directory of scenarios only: no spec, and the files that are not are named.
    std::fs::remove_file(dir.join("a-spec.json")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .args(["--listen", "127.0.0.1:0"])
        .arg("--problems")
        .arg(&dir)
        .env_remove("AWS_LAMBDA_RUNTIME_API")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("no .json or .toml spec files found (not specs: b-scenario.toml)"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_broken_spec_in_a_problems_directory_is_named_with_its_error_once() {
    let dir = spec_and_scenario_dir("broken");
    std::fs::write(
        dir.join("c-broken.toml"),
        "name = \"x\"\ndt = 0.1\nQ = [[1.0]\n",
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-function"))
        .args(["--listen", "127.0.0.1:0"])
        .arg("--problems")
        .arg(&dir)
        .env_remove("AWS_LAMBDA_RUNTIME_API")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("c-broken.toml"), "{stderr}");
    assert_eq!(stderr.matches("TOML parse error").count(), 1, "{stderr}");
    assert_eq!(stderr.matches("c-broken.toml").count(), 1, "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_client_is_cut_off_and_the_connection_cap_holds_new_ones_back() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let server = Server::start(
        &[
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--header-read-timeout-ms",
            "500",
            "--max-connections",
            "2",
        ],
        &[],
    )
    .await;
    let addr = server.url.trim_start_matches("http://").to_owned();
    // Two connections that send half a request head and stall: they hold both places.
    let mut stalled = Vec::new();
    for _ in 0..2 {
        let mut stream = tokio::net::TcpStream::connect(&addr).await.unwrap();
        stream
            .write_all(b"GET /health HTTP/1.1\r\nHost: x\r\n")
            .await
            .unwrap();
        stalled.push(stream);
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    // A third is not served while they are open...
    let quick = Client::new(ClientConfig {
        timeout: Duration::from_millis(200),
        ..ClientConfig::new(server.url.clone())
    })
    .unwrap();
    assert!(quick.health().await.is_err(), "served beyond the cap");
    // ...and the stalled ones are closed after the header-read timeout, which frees
    // the places.
    let cut = std::time::Instant::now();
    for stream in &mut stalled {
        let mut buf = Vec::new();
        let read = tokio::time::timeout(Duration::from_secs(5), stream.read_to_end(&mut buf)).await;
        assert!(read.is_ok(), "a stalled connection stayed open");
    }
    assert!(
        cut.elapsed() < Duration::from_secs(2),
        "{:?}",
        cut.elapsed()
    );
    assert!(server.client(None).health().await.unwrap().is_ok());
}
