//! Sending a sample's requests and collecting the answers by a deadline.
//!
//! [`Transport`] is what a driver of the [`Controller`](crate::core::Controller) needs:
//! hand over the [`Outgoing`] requests of [`begin_step`](crate::core::Controller::begin_step)
//! and get back, within a wall-time budget, the [`Arrived`] responses for
//! [`finish_step`](crate::core::Controller::finish_step). [`HttpTransport`] does it over
//! HTTP with [`mpc_client`] on a background tokio runtime, so the caller (an FMU's
//! `fmi2DoStep`, a real-time loop) needs no runtime of its own.
//!
//! ```no_run
//! use std::time::Duration;
//!
//! use controller_fmu::transport::{HttpConfig, HttpTransport, Transport};
//!
//! let mut transport = HttpTransport::new(HttpConfig {
//!     cloud_url: Some("http://127.0.0.1:8080".to_owned()),
//!     ..HttpConfig::default()
//! })?;
//! // Nothing to send: returns at once. With requests, returns by the deadline at most.
//! let arrived = transport.exchange(Vec::new(), Duration::from_millis(45));
//! assert!(arrived.is_empty());
//! # Ok::<(), controller_fmu::transport::TransportError>(())
//! ```
//!
//! An unreachable, slow or garbage-returning function only means fewer arrivals (the
//! controller then runs in transition or local mode); [`TransportStats`] counts why.

use std::fmt;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use mpc_client::{Client, ClientConfig, ClientError};
use tokio::runtime::Runtime;

use crate::core::{Arrived, Node, Outgoing};

/// Sends a sample's requests and collects the responses that arrive in time.
pub trait Transport: Send {
    /// Sends the requests and returns what arrived within `deadline` of wall time.
    /// Never blocks past it, but blocks the calling thread until then: call it from a
    /// plain thread (the FMU's), or through `spawn_blocking` inside an async runtime.
    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived>;

    /// Requests that failed (connection, HTTP error, bad body; not lateness) so far.
    fn failed_requests(&self) -> u64 {
        0
    }

    /// The last such failure, for logs (never contains an API key).
    fn last_error(&self) -> Option<&str> {
        None
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived> {
        (**self).exchange(outgoing, deadline)
    }

    fn failed_requests(&self) -> u64 {
        (**self).failed_requests()
    }

    fn last_error(&self) -> Option<&str> {
        (**self).last_error()
    }
}

/// Where [`HttpTransport`] sends requests.
#[derive(Clone, Default, PartialEq, Eq)]
pub struct HttpConfig {
    /// Base URL of the cloud function; `None`: requests for [`Node::Cloud`] are dropped.
    pub cloud_url: Option<String>,
    /// Base URL of the edge node; `None`: requests for [`Node::Edge`] are dropped.
    pub edge_url: Option<String>,
    /// Sent to both as `Authorization: Bearer <key>`; never printed.
    pub api_key: Option<String>,
}

impl fmt::Debug for HttpConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("HttpConfig")
            .field("cloud_url", &self.cloud_url)
            .field("edge_url", &self.edge_url)
            .field("api_key", &self.api_key.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

/// Why an [`HttpTransport`] could not be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// A URL or the API key is unusable.
    #[error("{node} endpoint: {source}")]
    Client {
        /// `cloud_url` or `edge_url`.
        node: &'static str,
        /// What the client said.
        source: ClientError,
    },
    /// The background runtime could not start.
    #[error("cannot start the HTTP runtime: {0}")]
    Runtime(String),
}

/// Counters of an [`HttpTransport`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TransportStats {
    /// Requests sent.
    pub sent: u64,
    /// Responses returned in time.
    pub arrived: u64,
    /// Requests still unanswered at the deadline (aborted, or timed out in the client).
    pub late: u64,
    /// Requests that failed in time: refused, reset, non-2xx status, undecodable body.
    pub errors: u64,
    /// Requests for a node without a URL (dropped unsent).
    pub no_endpoint: u64,
}

/// [`Transport`] over HTTP: each request is its own concurrent `POST /v1/solve` on a
/// background tokio runtime (one worker thread; the work is waiting on sockets), with
/// connections kept alive between samples. Requests still running at the deadline are
/// aborted, so nothing from an earlier sample can arrive later.
#[derive(Debug)]
pub struct HttpTransport {
    runtime: Option<Runtime>,
    cloud: Option<Client>,
    edge: Option<Client>,
    stats: TransportStats,
    last_error: Option<String>,
}

/// What a request task reports back.
type Report = (Node, Result<mpc_protocol::SolveResponse, ClientError>);

impl HttpTransport {
    /// A transport to the configured endpoints. Makes no request.
    ///
    /// # Errors
    ///
    /// [`TransportError::Client`] for an unusable URL or API key,
    /// [`TransportError::Runtime`] if the background thread cannot start.
    pub fn new(config: HttpConfig) -> Result<HttpTransport, TransportError> {
        let client = |url: &Option<String>, node: &'static str| {
            url.as_ref()
                .map(|url| {
                    Client::new(ClientConfig {
                        api_key: config.api_key.clone(),
                        ..ClientConfig::new(url.clone())
                    })
                    .map_err(|source| TransportError::Client { node, source })
                })
                .transpose()
        };
        let cloud = client(&config.cloud_url, "cloud_url")?;
        let edge = client(&config.edge_url, "edge_url")?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("controller-http")
            .enable_io()
            .enable_time()
            .build()
            .map_err(|err| TransportError::Runtime(err.to_string()))?;
        Ok(HttpTransport {
            runtime: Some(runtime),
            cloud,
            edge,
            stats: TransportStats::default(),
            last_error: None,
        })
    }

    /// Counters since creation.
    #[must_use]
    pub fn stats(&self) -> &TransportStats {
        &self.stats
    }
}

impl Transport for HttpTransport {
    fn failed_requests(&self) -> u64 {
        self.stats.errors
    }

    fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived> {
        let start = Instant::now();
        let Some(runtime) = &self.runtime else {
            return Vec::new();
        };
        if outgoing.is_empty() || deadline.is_zero() {
            self.stats.late += outgoing.len() as u64;
            return Vec::new();
        }
        let until = start + deadline;
        let (tx, rx) = mpsc::channel::<Report>();
        let mut tasks = Vec::with_capacity(outgoing.len());
        for Outgoing { node, request } in outgoing {
            let client = match node {
                Node::Cloud => self.cloud.clone(),
                Node::Edge => self.edge.clone(),
            };
            let Some(client) = client else {
                self.stats.no_endpoint += 1;
                continue;
            };
            let tx = tx.clone();
            tasks.push(runtime.spawn(async move {
                let result = client.solve_with_timeout(&request, deadline).await;
                // The receiver is gone once the deadline has passed; a late answer is
                // dropped with it.
                let _ = tx.send((node, result));
            }));
        }
        drop(tx);
        self.stats.sent += tasks.len() as u64;
        let mut arrived = Vec::with_capacity(tasks.len());
        let mut open = tasks.len();
        while open > 0 {
            let now = Instant::now();
            if now >= until {
                break;
            }
            match rx.recv_timeout(until - now) {
                Ok((node, Ok(response))) => {
                    open -= 1;
                    self.stats.arrived += 1;
                    arrived.push(Arrived { node, response });
                }
                Ok((_, Err(ClientError::Timeout))) => {
                    // The client's own timeout (the same deadline) fired first: late.
                    open -= 1;
                    self.stats.late += 1;
                }
                Ok((_, Err(err))) => {
                    open -= 1;
                    self.stats.errors += 1;
                    self.last_error = Some(err.to_string());
                }
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => break,
            }
        }
        self.stats.late += open as u64;
        for task in tasks {
            // A no-op for finished tasks; cancels the request of a late one.
            task.abort();
        }
        arrived
    }
}

impl Drop for HttpTransport {
    fn drop(&mut self) {
        // From a plain thread (an FMI host calling fmi2FreeInstance, which may unload
        // the library right after) wait briefly for the worker to stop, so no thread
        // of ours outlives the instance. Inside another runtime's context a blocking
        // shutdown would panic: let the worker go in the background there.
        if let Some(runtime) = self.runtime.take() {
            if tokio::runtime::Handle::try_current().is_ok() {
                runtime.shutdown_background();
            } else {
                runtime.shutdown_timeout(std::time::Duration::from_millis(100));
            }
        }
    }
}
