//! The HTTP transport against a small loopback server: what arrives in time is
//! returned, nothing blocks past the deadline, and an unreachable, slow, failing or
//! garbage-returning function only means fewer arrivals.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use controller_fmu::core::{Config, Controller, Mode, Node, Outgoing};
use controller_fmu::transport::{HttpConfig, HttpTransport, Transport};
use mpc_function::{Engine, EngineConfig};
use mpc_protocol::{HorizonResult, SolveRequest, SolveResponse, Status};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// Scheduling slack allowed past a deadline on a loaded machine. The property under
/// test is "returns at the deadline, not when the slow server answers" (seconds later).
const SLACK: Duration = Duration::from_millis(150);

/// What the test server does with one request.
#[derive(Debug, Clone)]
enum Reply {
    Json(String),
    Status(u16, String),
    Delay(Duration, Box<Reply>),
    /// Close the connection without answering.
    Hangup,
    /// Keep the connection open and never answer.
    Silent,
}

type Handler = Arc<dyn Fn(&SolveRequest) -> Reply + Send + Sync>;

/// Every request the server received, with its `Authorization` header.
type Log = Arc<Mutex<Vec<(SolveRequest, Option<String>)>>>;

/// A minimal HTTP/1.1 server on 127.0.0.1 (keep-alive, Content-Length bodies only).
struct Server {
    addr: SocketAddr,
    requests: Log,
    _runtime: tokio::runtime::Runtime,
}

impl Server {
    fn start(handler: Handler) -> Server {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let listener = runtime.block_on(TcpListener::bind("127.0.0.1:0")).unwrap();
        let addr = listener.local_addr().unwrap();
        let requests = Arc::new(Mutex::new(Vec::new()));
        let log = Arc::clone(&requests);
        runtime.spawn(async move {
            loop {
                let Ok((stream, _)) = listener.accept().await else {
                    return;
                };
                tokio::spawn(serve(stream, Arc::clone(&handler), Arc::clone(&log)));
            }
        });
        Server {
            addr,
            requests,
            _runtime: runtime,
        }
    }

    fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
}

async fn serve(mut stream: TcpStream, handler: Handler, log: Log) {
    let mut buf = Vec::new();
    loop {
        let Some(end) = read_head(&mut stream, &mut buf).await else {
            return;
        };
        let head = String::from_utf8_lossy(&buf[..end]).to_string();
        let header = |name: &str| {
            head.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.trim()
                    .eq_ignore_ascii_case(name)
                    .then(|| v.trim().to_owned())
            })
        };
        let len: usize = header("content-length")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let auth = header("authorization");
        buf.drain(..end + 4);
        while buf.len() < len {
            let mut chunk = [0u8; 4096];
            match stream.read(&mut chunk).await {
                Ok(0) | Err(_) => return,
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
            }
        }
        let body: Vec<u8> = buf.drain(..len).collect();
        let request: SolveRequest = serde_json::from_slice(&body).unwrap();
        log.lock().unwrap().push((request.clone(), auth));
        let mut reply = handler(&request);
        loop {
            match reply {
                Reply::Delay(d, next) => {
                    tokio::time::sleep(d).await;
                    reply = *next;
                }
                Reply::Hangup => return,
                Reply::Silent => {
                    tokio::time::sleep(Duration::from_secs(30)).await;
                    return;
                }
                Reply::Json(body) => {
                    if respond(&mut stream, 200, &body).await.is_err() {
                        return;
                    }
                    break;
                }
                Reply::Status(code, body) => {
                    if respond(&mut stream, code, &body).await.is_err() {
                        return;
                    }
                    break;
                }
            }
        }
    }
}

async fn read_head(stream: &mut TcpStream, buf: &mut Vec<u8>) -> Option<usize> {
    loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            return Some(i);
        }
        let mut chunk = [0u8; 4096];
        match stream.read(&mut chunk).await {
            Ok(0) | Err(_) => return None,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
        }
    }
}

async fn respond(stream: &mut TcpStream, code: u16, body: &str) -> std::io::Result<()> {
    let text = format!(
        "HTTP/1.1 {code} X\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(text.as_bytes()).await
}

/// An `infeasible` answer for every horizon asked (shape only; the transport does not
/// validate).
fn infeasible(request: &SolveRequest) -> String {
    let response = SolveResponse {
        request_id: request.request_id.clone(),
        seq: request.seq,
        problem: request.problem.clone().unwrap_or_default(),
        fingerprint: None,
        results: request
            .horizons
            .iter()
            .map(|&horizon| HorizonResult {
                horizon,
                status: Status::Infeasible,
                cost: None,
                inputs: None,
                states: None,
                iterations: 1,
                solve_time_us: 1,
                message: None,
            })
            .collect(),
        total_time_us: 1,
    };
    serde_json::to_string(&response).unwrap()
}

fn request(horizon: u32, seq: u64) -> Outgoing {
    Outgoing {
        node: Node::Cloud,
        request: SolveRequest {
            problem: Some("paper-example".into()),
            state: vec![1.0, 0.0],
            horizons: vec![horizon],
            seq: Some(seq),
            ..SolveRequest::default()
        },
    }
}

/// Horizon h picks the server's behaviour, so one per-horizon exchange tries them all.
fn by_horizon(request: &SolveRequest) -> Reply {
    match request.horizons[0] {
        1 => Reply::Json(infeasible(request)),
        2 => Reply::Delay(
            Duration::from_secs(3),
            Box::new(Reply::Json(infeasible(request))),
        ),
        3 => Reply::Json("this is not json".into()),
        4 => Reply::Status(
            500,
            r#"{"error":{"code":"internal","message":"boom"}}"#.into(),
        ),
        5 => Reply::Hangup,
        6 => Reply::Json(r#"{"results": 7}"#.into()),
        _ => Reply::Silent,
    }
}

#[test]
fn only_good_answers_in_time_arrive_and_the_deadline_holds() {
    let server = Server::start(Arc::new(by_horizon));
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(server.url()),
        api_key: Some("test-key".into()),
        ..HttpConfig::default()
    })
    .unwrap();
    let deadline = Duration::from_millis(300);
    let start = Instant::now();
    let arrived = transport.exchange((1..=7).map(|h| request(h, 1)).collect(), deadline);
    let elapsed = start.elapsed();
    assert!(elapsed <= deadline + SLACK, "took {elapsed:?}");
    assert_eq!(arrived.len(), 1, "{arrived:?}");
    assert_eq!(arrived[0].node, Node::Cloud);
    assert_eq!(arrived[0].response.results[0].horizon, 1);
    assert_eq!(arrived[0].response.seq, Some(1));
    let stats = *transport.stats();
    assert_eq!((stats.sent, stats.arrived), (7, 1));
    // Slow and silent are late; garbage, 500, hang-up and wrong shape are errors.
    assert_eq!((stats.late, stats.errors), (2, 4), "{stats:?}");
    assert!(transport.last_error().is_some());
    // All seven reached the server, with the key.
    let log = server.requests.lock().unwrap();
    assert_eq!(log.len(), 7);
    assert!(
        log.iter()
            .all(|(_, auth)| auth.as_deref() == Some("Bearer test-key"))
    );
}

#[test]
fn late_answers_do_not_leak_into_the_next_exchange() {
    let server = Server::start(Arc::new(|r: &SolveRequest| {
        if r.seq == Some(1) {
            Reply::Delay(
                Duration::from_millis(400),
                Box::new(Reply::Json(infeasible(r))),
            )
        } else {
            Reply::Json(infeasible(r))
        }
    }));
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(server.url()),
        ..HttpConfig::default()
    })
    .unwrap();
    let first = transport.exchange(vec![request(1, 1)], Duration::from_millis(100));
    assert!(first.is_empty());
    // The first answer would be ready 200 ms into this exchange; it was aborted.
    let second = transport.exchange(vec![request(1, 2)], Duration::from_millis(500));
    assert_eq!(second.len(), 1);
    assert_eq!(second[0].response.seq, Some(2));
    assert_eq!(transport.stats().late, 1);
}

#[test]
fn an_unreachable_function_means_no_arrivals_within_the_deadline() {
    // A port that was just free: connections are refused.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(format!("http://{addr}")),
        ..HttpConfig::default()
    })
    .unwrap();
    let deadline = Duration::from_millis(200);
    let start = Instant::now();
    let arrived = transport.exchange((1..=5).map(|h| request(h, 1)).collect(), deadline);
    assert!(arrived.is_empty());
    assert!(
        start.elapsed() <= deadline + SLACK,
        "took {:?}",
        start.elapsed()
    );
    assert_eq!(transport.stats().errors + transport.stats().late, 5);

    // A server that accepts and never answers: back at the deadline.
    let silent = Server::start(Arc::new(|_: &SolveRequest| Reply::Silent));
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(silent.url()),
        ..HttpConfig::default()
    })
    .unwrap();
    let start = Instant::now();
    assert!(transport.exchange(vec![request(1, 1)], deadline).is_empty());
    let elapsed = start.elapsed();
    assert!(
        elapsed >= deadline && elapsed <= deadline + SLACK,
        "took {elapsed:?}"
    );
    assert_eq!(transport.stats().late, 1);
}

#[test]
fn requests_for_a_node_without_url_are_dropped_unsent() {
    let mut transport = HttpTransport::new(HttpConfig::default()).unwrap();
    let mut edge = request(3, 1);
    edge.node = Node::Edge;
    let start = Instant::now();
    assert!(
        transport
            .exchange(vec![request(3, 1), edge], Duration::from_secs(5))
            .is_empty()
    );
    assert!(start.elapsed() < Duration::from_secs(1));
    assert_eq!(transport.stats().no_endpoint, 2);
    assert_eq!(transport.stats().sent, 0);
}

#[test]
fn bad_endpoints_are_rejected_at_construction() {
    for (config, needle) in [
        (
            HttpConfig {
                cloud_url: Some("not a url".into()),
                ..HttpConfig::default()
            },
            "cloud_url endpoint",
        ),
        (
            HttpConfig {
                edge_url: Some("ftp://example.invalid".into()),
                ..HttpConfig::default()
            },
            "edge_url endpoint",
        ),
        (
            HttpConfig {
                cloud_url: Some("http://127.0.0.1:1".into()),
                api_key: Some("bad\nkey".into()),
                ..HttpConfig::default()
            },
            "api_key",
        ),
    ] {
        let err = HttpTransport::new(config).unwrap_err().to_string();
        assert!(err.contains(needle), "{needle}: {err}");
        assert!(!err.contains("bad\nkey"));
    }
    let debug = format!(
        "{:?}",
        HttpConfig {
            api_key: Some("s3cret".into()),
            ..HttpConfig::default()
        }
    );
    assert!(!debug.contains("s3cret"), "{debug}");
}

/// The controller driven over real HTTP: assisted while the function answers, then
/// transition and local when it goes silent, each sample back by its deadline.
#[test]
fn controller_over_http_falls_back_when_the_function_goes_silent() {
    let engine = Arc::new(Engine::with_catalog(EngineConfig::default()).unwrap());
    let silent = Arc::new(AtomicBool::new(false));
    let server = {
        let (engine, silent) = (Arc::clone(&engine), Arc::clone(&silent));
        Server::start(Arc::new(move |r: &SolveRequest| {
            if silent.load(Ordering::SeqCst) {
                Reply::Silent
            } else {
                Reply::Json(serde_json::to_string(&engine.solve(r).unwrap()).unwrap())
            }
        }))
    };
    let design = engine.design("paper-example").unwrap();
    let mut controller = Controller::new(
        design,
        Config {
            cloud: true,
            horizons: vec![4, 6, 8, 10],
            ..Config::new("paper-example")
        },
    )
    .unwrap();
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(server.url()),
        ..HttpConfig::default()
    })
    .unwrap();
    let mut step = |deadline: Duration| {
        // Regulating from a fixed measurement is enough to exercise the modes.
        let outgoing = controller.begin_step(&[2.0, 0.05], 0.0).unwrap();
        let start = Instant::now();
        let arrived = transport.exchange(outgoing, deadline);
        let elapsed = start.elapsed();
        assert!(elapsed <= deadline + SLACK, "took {elapsed:?}");
        let output = controller.finish_step(arrived).clone();
        assert!(output.u.iter().all(|u| u.is_finite() && u.abs() <= 1.75));
        output
    };
    // Generous while answering: a debug-build solve on a busy machine.
    for _ in 0..3 {
        let out = step(Duration::from_secs(5));
        assert_eq!((out.mode, out.horizon), (Mode::Assisted, 4));
    }
    silent.store(true, Ordering::SeqCst);
    let modes: Vec<Mode> = (0..6)
        .map(|_| step(Duration::from_millis(60)).mode)
        .collect();
    assert_eq!(
        modes,
        [
            Mode::Transition,
            Mode::Transition,
            Mode::Transition,
            Mode::Local,
            Mode::Local,
            Mode::Local
        ]
    );
}
