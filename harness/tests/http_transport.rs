//! The in-process function and the real HTTP function (the `mpc-function` router on
//! loopback) give the same trajectory for a zero-latency scenario.

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::{harness, harness_ok};

use harness::backend::{Backend, Http, InProcess};
use harness::output::trajectory_csv;
use harness::scenario::Scenario;
use harness::sim::{self, Fate, Problems, RunOptions};
use mpc_function::{AppOptions, AppState, Engine};

/// Serves the function's router on 127.0.0.1 (a free port) until the runtime drops.
fn start_function(problems: Option<&std::path::Path>) -> (tokio::runtime::Runtime, String) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let listener = rt
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let engine = Engine::with_catalog(Default::default()).unwrap();
    if let Some(path) = problems {
        engine.load_problems(path).unwrap();
    }
    let state = AppState::new(
        engine,
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    );
    rt.spawn(mpc_function::serve(
        listener,
        state,
        std::future::pending::<()>(),
        Duration::from_secs(1),
    ));
    (rt, url)
}

/// The paper's example at a 0.5 s period: over HTTP the loopback round trip (of a
/// debug build, on a busy machine) is added to the simulated time, and 500 ms leaves it
/// room, so that the comparison is about the answers, not about the machine's speed.
const SLOW_SPEC: &str = r#"{
  "name": "slow-example", "dt": 0.5,
  "A": [[0.9752, 1.4544], [-0.0327, 0.9315]], "B": [[0.0248], [0.0327]],
  "Q": [[10, 0], [0, 10]], "R": [[1]],
  "x_min": [-5, -0.2], "x_max": [5, 0.2], "u_min": [-1.75], "u_max": [1.75]
}"#;

#[test]
fn in_process_and_http_give_the_same_trajectory() {
    let dir = std::env::temp_dir().join(format!("harness-http-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("slow-example.json");
    std::fs::write(&spec, SLOW_SPEC).unwrap();
    let (_server, url) = start_function(Some(&spec));
    // No simulated delay and no simulated execution time.
    let text = format!(
        r#"
name = "zero-latency"
problem = "{}"
duration_s = 15.0
[plant]
x0 = [3.0, 0.15]
[reference]
steps = [{{ t_s = 8.0, value = 1.0 }}]
[controller]
horizons = "5,9,12,20"
[cloud]
latency = {{ kind = "fixed", ms = 0.0 }}
exec = {{ kind = "fixed", ms = 0.0 }}
"#,
        spec.display()
    );
    let scenario = Scenario::from_toml(&text, "zero-latency", std::path::Path::new(".")).unwrap();
    let engine = Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine.clone());
    let local: Arc<dyn Backend> = Arc::new(InProcess::new(engine));
    let remote: Arc<dyn Backend> = Arc::new(Http::new(&url, None).unwrap());
    let run = |cloud: &Arc<dyn Backend>| {
        sim::run(
            &scenario,
            &problems,
            &RunOptions {
                seed: 1,
                realtime: false,
                cloud: Arc::clone(cloud),
                edge: Arc::clone(cloud),
            },
        )
        .unwrap()
    };
    let a = run(&local);
    let b = run(&remote);
    assert!(a.reproducible && !b.reproducible);
    assert!(
        b.invocations
            .iter()
            .all(|i| i.fate == Fate::Delivered && i.rtt_ms.is_some()),
        "{:?}",
        b.invocations.iter().find(|i| i.fate != Fate::Delivered)
    );
    assert_eq!(trajectory_csv(&a), trajectory_csv(&b));
    // The MPC was in use, and its horizons changed along the way.
    let mut used: Vec<u32> = a
        .rows
        .iter()
        .map(|r| r.horizon)
        .filter(|&h| h > 0)
        .collect();
    assert!(used.len() > 20, "{used:?}");
    used.dedup();
    assert!(used.len() > 1, "{used:?}");
}

#[test]
fn an_unreachable_function_only_means_local_control() {
    // A port nothing listens on: every invocation fails, the controller stays local.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let scenario = Scenario::builtin("assisted-shortest")
        .unwrap()
        .with_override("duration_s", toml::Value::Float(0.5))
        .unwrap();
    let engine = Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine);
    let remote: Arc<dyn Backend> = Arc::new(Http::new(&url, None).unwrap());
    let run = sim::run(
        &scenario,
        &problems,
        &RunOptions {
            seed: 1,
            realtime: false,
            cloud: Arc::clone(&remote),
            edge: remote,
        },
    )
    .unwrap();
    assert!(
        run.invocations
            .iter()
            .all(|i| matches!(i.fate, Fate::Failed(_) | Fate::Late))
    );
    assert!(run.rows.iter().all(|r| r.horizon == 0));
}

#[test]
fn probe_records_a_trace_that_the_trace_model_replays() {
    let (_server, url) = start_function(None);
    let dir = std::env::temp_dir().join(format!("harness-probe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("trace.csv");
    let out = harness_ok(&[
        "probe",
        &url,
        "--count",
        "40",
        "--interval-ms",
        "1",
        "--out",
        trace.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(String::from_utf8_lossy(&out.stdout).contains("40 probes, 0 failed"));
    // stderr is a pipe here, not a terminal: a progress line per tenth, not per probe.
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(
        (5..=11).contains(&lines.len()),
        "{} lines: {stderr}",
        lines.len()
    );
    assert_eq!(lines.last(), Some(&"harness: probe 40/40 (100%): probe 39"));
    let rtts = harness::trace::read_column(&trace, "rtt_ms").unwrap();
    assert_eq!(rtts.len(), 40);
    assert!(rtts.iter().all(|&r| r > 0.0 && r < 2000.0), "{rtts:?}");

    // Replayed in file order, wrapping around.
    let text = format!(
        "name = \"replay\"\nproblem = \"ball-and-beam\"\nduration_s = 0.5\n[controller]\nhorizons = \"6\"\n\
         [cloud]\nlatency = {{ kind = \"trace\", file = \"{}\" }}\n",
        trace.display()
    );
    let scenario = Scenario::from_toml(&text, "replay", std::path::Path::new(".")).unwrap();
    let engine = Engine::with_catalog(Default::default()).unwrap();
    let run = sim::run(
        &scenario,
        &Problems::new(engine.clone()),
        &RunOptions::in_process(&engine, 1),
    )
    .unwrap();
    let drawn: Vec<f64> = run.invocations.iter().map(|i| i.latency_ms).collect();
    assert_eq!(drawn.len(), 10);
    for (i, d) in drawn.iter().enumerate() {
        assert_eq!(*d, rtts[i % rtts.len()]);
    }

    // An unreachable URL is a one-line failure (exit 1: nothing wrong with the input).
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let dead = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let dead_csv = dir.join("dead.csv");
    let out = harness(&[
        "probe",
        &dead,
        "--count",
        "1",
        "--out",
        dead_csv.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("does not answer /health"), "{err}");
}

#[test]
fn run_and_paper_against_a_dead_endpoint_fail_at_once() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let dead = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let dir = std::env::temp_dir().join(format!("harness-dead-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    for args in [
        [
            "run",
            "assisted-shortest",
            "--function-url",
            &dead,
            "--out",
            d,
        ],
        ["paper", "--quiet", "--edge-url", &dead, "--out", d],
    ] {
        let out = harness(&args);
        // Exit 1: the input is fine, the endpoint is down.
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("does not answer /health"), "{err}");
        assert!(!dir.join("table1.csv").exists());
    }
}
