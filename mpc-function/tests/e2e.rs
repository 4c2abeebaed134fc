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
