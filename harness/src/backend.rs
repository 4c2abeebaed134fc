//! Who answers the requests: the very same [`Engine::solve`] handler as the HTTP
//! function, called in process (the default, no sockets), or a real function over HTTP.
//!
//! A backend only produces answers; *when* they arrive is the simulator's business. In
//! process, the request's `deadline_ms` is removed before the call: the handler would
//! measure it on the wall clock of this machine (busy with other scenarios), which
//! would make runs irreproducible; on the simulated clock lateness is decided by the
//! latency and execution-time models instead. Over HTTP the request goes out as the
//! controller made it, and the measured round trip is reported with the answer.

use std::fmt;
use std::time::{Duration, Instant};

use mpc_client::{Client, ClientConfig, ClientError};
use mpc_function::Engine;
use mpc_protocol::{SolveRequest, SolveResponse};
use rayon::prelude::*;

/// An answer to one request.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The function's response.
    pub response: SolveResponse,
    /// Measured wall-clock round trip, ms (HTTP only).
    pub rtt_ms: Option<f64>,
}

/// Why a request got no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Failure {
    /// The function answered with an error status (the request was rejected).
    #[error("rejected: HTTP {status} {code}: {message}")]
    Rejected {
        /// HTTP status.
        status: u16,
        /// Error code.
        code: String,
        /// Message.
        message: String,
    },
    /// No answer within the time allowed (HTTP).
    #[error("timed out")]
    Timeout,
    /// The connection failed or the body was not a response (HTTP).
    #[error("transport: {0}")]
    Transport(String),
}

/// Answers requests.
pub trait Backend: Send + Sync + fmt::Debug {
    /// Answers `requests` (concurrently where it can), in order. `timeout` bounds the
    /// wall time a real endpoint may take.
    fn answer(
        &self,
        requests: Vec<SolveRequest>,
        timeout: Duration,
    ) -> Vec<Result<Answer, Failure>>;

    /// Prepares for a run before the simulated clock starts (see [`Http`]); a no-op in
    /// process.
    fn warm_up(&self, _problem: &str, _states: usize, _horizons: &[u32]) {}

    /// For the report: `in-process` or the URL.
    fn describe(&self) -> String;

    /// True when the same requests always get the same answers (in process).
    fn reproducible(&self) -> bool;
}

/// The in-process function: [`Engine::solve`] on this thread (and rayon's).
#[derive(Debug, Clone)]
pub struct InProcess {
    engine: Engine,
}

impl InProcess {
    /// Wraps an engine.
    pub fn new(engine: Engine) -> InProcess {
        InProcess { engine }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    fn one(&self, mut request: SolveRequest) -> Result<Answer, Failure> {
        request.deadline_ms = None;
        self.engine
            .solve(&request)
            .map(|response| Answer {
                response,
                rtt_ms: None,
            })
            .map_err(|e| Failure::Rejected {
                status: e.status,
                code: e.code,
                message: e.message,
            })
    }
}

impl Backend for InProcess {
    fn answer(
        &self,
        requests: Vec<SolveRequest>,
        _timeout: Duration,
    ) -> Vec<Result<Answer, Failure>> {
        if requests.len() <= 1 {
            return requests.into_iter().map(|r| self.one(r)).collect();
        }
        // Per-horizon fan-out: the invocations are independent, as on separate FaaS
        // instances; rayon keeps the order of the results.
        requests.into_par_iter().map(|r| self.one(r)).collect()
    }

    fn describe(&self) -> String {
        "in-process".into()
    }

    fn reproducible(&self) -> bool {
        true
    }
}

/// A real function over HTTP, with a small runtime of its own.
pub struct Http {
    url: String,
    client: Client,
    runtime: tokio::runtime::Runtime,
}

impl fmt::Debug for Http {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Http")
            .field("url", &self.url)
            .finish_non_exhaustive()
    }
}

/// Why an HTTP backend could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum HttpSetupError {
    /// The URL or key is unusable.
    #[error("function URL {url}: {source}")]
    Client {
        /// URL.
        url: String,
        /// Why.
        source: ClientError,
    },
    /// The runtime could not start.
    #[error("cannot start the HTTP runtime: {0}")]
    Runtime(std::io::Error),
}

impl Http {
    /// A backend for the function at `url` (e.g. `http://127.0.0.1:8080`).
    pub fn new(url: &str, api_key: Option<String>) -> Result<Http, HttpSetupError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(HttpSetupError::Runtime)?;
        let client = {
            // reqwest builds its connection pool inside the runtime.
            let _guard = runtime.enter();
            Client::new(ClientConfig {
                api_key,
                ..ClientConfig::new(url)
            })
            .map_err(|source| HttpSetupError::Client {
                url: url.to_string(),
                source,
            })?
        };
        Ok(Http {
            url: url.to_string(),
            client,
            runtime,
        })
    }

    /// The shared client (for `harness probe`).
    pub fn client(&self) -> &Client {
        &self.client
    }

    /// Runs a future on the backend's runtime.
    pub fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.runtime.block_on(f)
    }
}

fn failure(e: ClientError) -> Failure {
    match e {
        ClientError::Timeout => Failure::Timeout,
        ClientError::Status {
            status,
            code,
            message,
        } => Failure::Rejected {
            status,
            code,
            message,
        },
        other => Failure::Transport(other.to_string()),
    }
}

impl Backend for Http {
    /// Opens the connection and has the function build its solver of every horizon
    /// (one solve each at the origin, answers discarded), so that the first samples do
    /// not pay a TCP handshake and solver set-up that a long-running loop would not see.
    /// Cold starts are modelled by a node's `cold_start` instead. Failures are ignored
    /// here: they show in the run.
    fn warm_up(&self, problem: &str, states: usize, horizons: &[u32]) {
        let requests = horizons
            .iter()
            .map(|&h| SolveRequest {
                problem: Some(problem.to_string()),
                state: vec![0.0; states],
                horizons: vec![h],
                ..SolveRequest::default()
            })
            .collect();
        let _ = self.answer(requests, Duration::from_secs(10));
    }

    fn answer(
        &self,
        requests: Vec<SolveRequest>,
        timeout: Duration,
    ) -> Vec<Result<Answer, Failure>> {
        let timeout = timeout.max(Duration::from_millis(1));
        self.runtime.block_on(async {
            // Spawned at once, so they are in flight together; awaited in order.
            let handles: Vec<_> = requests
                .into_iter()
                .map(|request| {
                    let client = self.client.clone();
                    tokio::spawn(async move {
                        let start = Instant::now();
                        let result = client.solve_with_timeout(&request, timeout).await;
                        let rtt_ms = start.elapsed().as_secs_f64() * 1000.0;
                        result.map(|response| Answer {
                            response,
                            rtt_ms: Some(rtt_ms),
                        })
                    })
                })
                .collect();
            let mut out = Vec::with_capacity(handles.len());
            for handle in handles {
                out.push(match handle.await {
                    Ok(result) => result.map_err(failure),
                    Err(e) => Err(Failure::Transport(format!("client task failed: {e}"))),
                });
            }
            out
        })
    }

    fn describe(&self) -> String {
        self.url.clone()
    }

    fn reproducible(&self) -> bool {
        false
    }
}
