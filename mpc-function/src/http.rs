//! The HTTP face of the [`Engine`]: axum router, JSON rejections,
//! bearer-token check, per-request log line, server-side timeout and graceful shutdown.
//!
//! | method and path                                  | auth | body             |
//! |--------------------------------------------------|------|------------------|
//! | `GET /health`                                    | open |                  |
//! | `GET /v1/problems`                               | key  |                  |
//! | `POST /v1/solve`                                 | key  | `SolveRequest`   |
//! | `POST /2015-03-31/functions/{name}/invocations`  | key  | `SolveRequest`   |
//! | `POST /events` (raw Lambda invocations only)     | IAM  | `SolveRequest`   |
//!
//! `/v1/solve` requires `Content-Type: application/json` (or a `+json` type), else 415.
//! The Lambda Invoke path accepts any content type, as the Lambda Invoke API does: its
//! body is the event, a solve request. `/events` is where `lambda_http` routes a raw
//! (non-HTTP) invocation event, so `aws lambda invoke` with a solve request works too;
//! such a call was authorized by AWS IAM and needs no bearer token, while an HTTP event
//! (Function URL, API Gateway) for `/events` is an unknown route.
//!
//! Every response that is not 200 carries an [`mpc_protocol::ErrorBody`]; see
//! [`mpc_protocol::code`] for the codes.

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use std::{fmt, io};

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, FromRequest, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use mpc_protocol::{HealthResponse, SolveRequest, path};
use subtle::ConstantTimeEq;

use mpc_protocol::code;

use crate::engine::Engine;
use crate::error::ApiError;
use crate::schedule::micros;

/// A bearer token. Its `Debug` output is redacted, so it never reaches a log.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// A key; `None` if it is empty or not a valid HTTP header value (it must be sent as
    /// one).
    #[must_use]
    pub fn new(key: impl Into<String>) -> Option<Self> {
        let key = key.into();
        let usable = !key.is_empty() && HeaderValue::from_str(&format!("Bearer {key}")).is_ok();
        usable.then_some(Self(key))
    }

    /// Whether an `Authorization` header value is `Bearer <this key>`. The token is
    /// compared in constant time (for a given length), so timing reveals at most its length.
    fn accepts(&self, authorization: Option<&HeaderValue>) -> bool {
        let Some(value) = authorization else {
            return false;
        };
        let bytes = value.as_bytes();
        let Some((scheme, token)) = bytes.split_at_checked(7) else {
            return false;
        };
        scheme.eq_ignore_ascii_case(b"bearer ") && bool::from(token.ct_eq(self.0.as_bytes()))
    }
}

impl fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ApiKey(<redacted>)")
    }
}

/// Options of the HTTP layer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AppOptions {
    /// When set, every route but `/health` requires `Authorization: Bearer <key>`.
    pub api_key: Option<ApiKey>,
    /// Largest request body accepted; larger ones get 413.
    pub body_limit_bytes: usize,
    /// Server-side limit on one request, from arrival to response; past it, 503. Keep it
    /// below the platform's own timeout so the client gets a JSON answer.
    pub timeout: Duration,
    /// One line per request on stdout.
    pub log_requests: bool,
    /// Serve `POST /events`, where `lambda_http` routes raw (non-HTTP) invocations.
    pub lambda_pass_through: bool,
    /// [`serve`] closes a connection that has not sent a complete request head within
    /// this time. hyper starts the timer whenever it waits for a head, so it also bounds
    /// how long a kept-alive connection may stay idle before its next request. Must be
    /// above zero. Not used in Lambda mode (no connections).
    pub header_read_timeout: Duration,
    /// Most connections [`serve`] holds open at once (at least 1). At the cap it stops
    /// accepting: new connections wait in the kernel's listen backlog, holding no
    /// descriptor of the process, until an open one closes. Not used in Lambda mode.
    pub max_connections: usize,
}

impl AppOptions {
    /// Default of [`AppOptions::body_limit_bytes`]: 1 MiB.
    pub const DEFAULT_BODY_LIMIT_BYTES: usize = 1 << 20;
    /// Default of [`AppOptions::timeout`]: below AWS Lambda's default of 3 s.
    pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(2500);
    /// Default of [`AppOptions::header_read_timeout`]: 10 s. A client's request head
    /// arrives within one round trip, and the function's clients send one every sample
    /// (50 ms at 20 Hz), so only a stalled or hostile client, or a controller that
    /// stopped asking, waits that long; four times the request timeout.
    pub const DEFAULT_HEADER_READ_TIMEOUT: Duration = Duration::from_secs(10);
    /// The largest default of [`AppOptions::max_connections`]; see
    /// [`AppOptions::default_max_connections`].
    pub const DEFAULT_MAX_CONNECTIONS: usize = 1024;

    /// Default of [`AppOptions::max_connections`]: [`Self::DEFAULT_MAX_CONNECTIONS`], or
    /// half the process's soft limit of open descriptors (`RLIMIT_NOFILE`, read from
    /// `/proc/self/limits`) when that is lower, so that connections never take the
    /// descriptors that files and the runtime need. Where the limit cannot be read,
    /// [`Self::DEFAULT_MAX_CONNECTIONS`].
    #[must_use]
    pub fn default_max_connections() -> usize {
        max_connections_for(open_files_limit())
    }
}

impl Default for AppOptions {
    fn default() -> Self {
        Self {
            api_key: None,
            body_limit_bytes: Self::DEFAULT_BODY_LIMIT_BYTES,
            timeout: Self::DEFAULT_TIMEOUT,
            log_requests: true,
            lambda_pass_through: false,
            header_read_timeout: Self::DEFAULT_HEADER_READ_TIMEOUT,
            max_connections: Self::default_max_connections(),
        }
    }
}

/// [`AppOptions::default_max_connections`] for a soft descriptor limit (`None`: unknown
/// or unlimited).
fn max_connections_for(open_files: Option<u64>) -> usize {
    let ceiling = AppOptions::DEFAULT_MAX_CONNECTIONS;
    open_files.map_or(ceiling, |limit| {
        usize::try_from(limit / 2).map_or(ceiling, |half| half.clamp(1, ceiling))
    })
}

/// The process's soft limit of open descriptors (`RLIMIT_NOFILE`), from
/// `/proc/self/limits`; `None` where there is no such file (not Linux) or the limit is
/// `unlimited`.
#[must_use]
pub fn open_files_limit() -> Option<u64> {
    std::fs::read_to_string("/proc/self/limits")
        .ok()
        .as_deref()
        .and_then(soft_open_files_limit)
}

/// The soft limit of the `Max open files` row of a `/proc/<pid>/limits` text.
fn soft_open_files_limit(limits: &str) -> Option<u64> {
    limits
        .lines()
        .find_map(|line| line.strip_prefix("Max open files"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|soft| soft.parse().ok())
}

/// What the router serves with: the engine and the HTTP options.
#[derive(Debug, Clone)]
pub struct AppState {
    /// The handler of every solve.
    pub engine: Engine,
    /// Options of the HTTP layer.
    pub options: Arc<AppOptions>,
}

impl AppState {
    /// State serving `engine` with `options`.
    #[must_use]
    pub fn new(engine: Engine, options: AppOptions) -> Self {
        Self {
            engine,
            options: Arc::new(options),
        }
    }
}

/// When the request arrived (set by the outermost layer): deadlines count from here.
#[derive(Debug, Clone, Copy)]
struct Received(Instant);

/// What a solve leaves in the response for the log line.
#[derive(Debug, Clone, Default)]
struct SolveLog {
    problem: String,
    horizons: usize,
    solve_us: u64,
}

/// What an error leaves in the response for the log line.
#[derive(Debug, Clone)]
struct ErrorCode(String);

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::BAD_REQUEST);
        let mut response = (status, axum::Json(self.body())).into_response();
        if status == StatusCode::UNAUTHORIZED {
            response
                .headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response.extensions_mut().insert(ErrorCode(self.code));
        response
    }
}

/// The function's router: every route of the HTTP API (`mpc-function/README.md`), with
/// rejections as JSON.
pub fn app(state: AppState) -> Router {
    let options = Arc::clone(&state.options);
    let mut protected = Router::new()
        .route(path::PROBLEMS, get(problems))
        .route(path::SOLVE, post(solve))
        .route("/2015-03-31/functions/{name}/invocations", post(invoke));
    if options.lambda_pass_through {
        protected = protected.route(RAW_INVOCATION_PATH, post(raw_invocation));
    }
    if options.api_key.is_some() {
        protected = protected.route_layer(middleware::from_fn_with_state(state.clone(), auth));
    }
    Router::new()
        .route(path::HEALTH, get(health))
        .merge(protected)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(options.body_limit_bytes))
        .layer(middleware::from_fn_with_state(state.clone(), timeout))
        .layer(middleware::from_fn_with_state(state.clone(), log))
        .with_state(state)
}

async fn health() -> axum::Json<HealthResponse> {
    axum::Json(HealthResponse::ok())
}

async fn problems(State(state): State<AppState>) -> Response {
    axum::Json(state.engine.problems()).into_response()
}

async fn not_found(request: Request) -> ApiError {
    ApiError::new(
        404,
        code::NOT_FOUND,
        format!("no route for {} {}", request.method(), request.uri().path()),
    )
}

async fn method_not_allowed(request: Request) -> ApiError {
    ApiError::new(
        405,
        code::METHOD_NOT_ALLOWED,
        format!(
            "method {} is not allowed on {}",
            request.method(),
            request.uri().path()
        ),
    )
}

/// Where `lambda_http` routes a raw (non-HTTP) invocation event.
const RAW_INVOCATION_PATH: &str = "/events";

/// Whether `lambda_http` made this request from a raw invocation event (not from an HTTP
/// event, whose path a client chooses; only the adapter sets request extensions).
fn is_raw_invocation(extensions: &axum::http::Extensions) -> bool {
    matches!(
        extensions.get::<lambda_http::request::RequestContext>(),
        Some(lambda_http::request::RequestContext::PassThrough)
    )
}

async fn auth(State(state): State<AppState>, request: Request, next: Next) -> Response {
    // A raw invocation came through the Lambda Invoke API, which AWS IAM authorized;
    // it carries no headers to hold a bearer token.
    if is_raw_invocation(request.extensions()) {
        return next.run(request).await;
    }
    let accepted = state
        .options
        .api_key
        .as_ref()
        .is_none_or(|key| key.accepts(request.headers().get(header::AUTHORIZATION)));
    if accepted {
        next.run(request).await
    } else {
        let message = if request.headers().contains_key(header::AUTHORIZATION) {
            "wrong API key"
        } else {
            "missing `Authorization: Bearer <key>` header"
        };
        ApiError::new(401, code::UNAUTHORIZED, message).into_response()
    }
}

async fn timeout(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let limit = state.options.timeout;
    match tokio::time::timeout(limit, next.run(request)).await {
        Ok(response) => response,
        Err(_) => ApiError::new(
            503,
            code::TIMEOUT,
            format!(
                "the request took longer than the server-side timeout of {} ms",
                limit.as_millis()
            ),
        )
        .into_response(),
    }
}

async fn log(State(state): State<AppState>, mut request: Request, next: Next) -> Response {
    let received = Instant::now();
    request.extensions_mut().insert(Received(received));
    if !state.options.log_requests {
        return next.run(request).await;
    }
    let method = request.method().clone();
    // The path only: a query string could carry anything. Never the headers (the key).
    let path = request.uri().path().to_owned();
    let response = next.run(request).await;
    let total_us = micros(received.elapsed());
    let unix_ms = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let mut line = format!(
        "ts_ms={unix_ms} method={method} path={path:?} status={} total_us={total_us}",
        response.status().as_u16()
    );
    if let Some(solve) = response.extensions().get::<SolveLog>() {
        line.push_str(&format!(
            " problem={:?} horizons={} solve_us={}",
            solve.problem, solve.horizons, solve.solve_us
        ));
    }
    if let Some(ErrorCode(code)) = response.extensions().get::<ErrorCode>() {
        line.push_str(&format!(" error={code}"));
    }
    println!("{line}");
    response
}

/// `POST /v1/solve`: a JSON solve request.
async fn solve(
    State(state): State<AppState>,
    received: Option<axum::Extension<Received>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    if let Err(err) = check_json_content_type(&headers) {
        return err.into_response();
    }
    respond(state, received, body).await
}

/// `POST /events` in Lambda mode: a raw invocation whose payload is a solve request.
/// An HTTP event that merely has this path is answered 404, like any unknown route.
async fn raw_invocation(
    State(state): State<AppState>,
    received: Option<axum::Extension<Received>>,
    request: Request,
) -> Response {
    if !is_raw_invocation(request.extensions()) {
        return not_found(request).await.into_response();
    }
    let body = Bytes::from_request(request, &state).await;
    respond(state, received, body).await
}

/// `POST /2015-03-31/functions/{name}/invocations`: the body is a solve request whatever
/// its declared content type.
async fn invoke(
    State(state): State<AppState>,
    received: Option<axum::Extension<Received>>,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    respond(state, received, body).await
}

async fn respond(
    state: AppState,
    received: Option<axum::Extension<Received>>,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let received = received.map_or_else(Instant::now, |r| r.0.0);
    let result = match body {
        Err(rejection) => Err(body_rejection(&rejection)),
        Ok(bytes) => match parse_solve_request(&bytes) {
            Err(err) => Err(err),
            Ok(request) => solve_on_workers(&state.engine, request, received).await,
        },
    };
    match result {
        Ok(response) => {
            let log = SolveLog {
                problem: response.problem.clone(),
                horizons: response.results.len(),
                solve_us: response.results.iter().map(|r| r.solve_time_us).sum(),
            };
            let mut http = axum::Json(response).into_response();
            http.extensions_mut().insert(log);
            http
        }
        Err(err) => err.into_response(),
    }
}

/// Runs the solve without blocking an async worker ([`Engine::solve_async`]).
async fn solve_on_workers(
    engine: &Engine,
    request: SolveRequest,
    received: Instant,
) -> Result<mpc_protocol::SolveResponse, ApiError> {
    engine.solve_async(request, received).await
}

fn check_json_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    let unsupported = |found: &str| {
        ApiError::new(
            415,
            code::UNSUPPORTED_MEDIA_TYPE,
            format!("expected `Content-Type: application/json`, found {found}"),
        )
    };
    let Some(value) = headers.get(header::CONTENT_TYPE) else {
        return Err(unsupported("no Content-Type"));
    };
    let text = value.to_str().unwrap_or("");
    let essence = text
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let is_json = essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"));
    if is_json {
        Ok(())
    } else {
        Err(unsupported(&format!("{text:?}")))
    }
}

fn body_rejection(rejection: &BytesRejection) -> ApiError {
    if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            413,
            code::PAYLOAD_TOO_LARGE,
            "the request body is larger than the server's limit",
        )
    } else {
        ApiError::new(
            400,
            code::MALFORMED_JSON,
            format!("cannot read the request body: {}", rejection.body_text()),
        )
    }
}

/// Spellings that other JSON writers use for non-finite numbers (Python's `json` writes
/// `NaN`, `Infinity`, `-Infinity`), compared case-insensitively.
const NON_FINITE_TOKENS: [&str; 9] = [
    "nan",
    "-nan",
    "+nan",
    "infinity",
    "-infinity",
    "+infinity",
    "inf",
    "-inf",
    "+inf",
];

/// Parses a solve request, mapping `serde_json`'s errors onto the API's error codes by
/// their category ([`serde_json::error::Category`]), their position and the path of the
/// field, never by their message text: a syntax error at a `NaN`/`Infinity` token or at a
/// number beyond the `f64` range is 422 `non_finite`, any other syntax or end-of-input
/// error 400 `malformed_json`; a data error at the top-level object (a required field is
/// absent) 400 `missing_field`, at a number inside `horizons` (negative, fractional or
/// beyond `u32`) 422 `invalid_horizon`, anywhere else (a wrong JSON type) 400
/// `invalid_field`. Messages name the field's path.
pub fn parse_solve_request(bytes: &[u8]) -> Result<SolveRequest, ApiError> {
    use serde_json::error::Category;
    use serde_path_to_error::Segment;

    let mut de = serde_json::Deserializer::from_slice(bytes);
    let parsed = serde_path_to_error::deserialize::<_, SolveRequest>(&mut de)
        .map_err(|e| {
            let path = e.path().clone();
            (Some(path), e.into_inner())
        })
        .and_then(|request| de.end().map(|()| request).map_err(|e| (None, e)));
    let (path, err) = match parsed {
        Ok(request) => return Ok(request),
        Err(e) => e,
    };
    let path_text = path.as_ref().map(ToString::to_string).filter(|p| p != ".");
    let at = path_text
        .as_ref()
        .map_or_else(String::new, |p| format!("{p}: "));
    match err.classify() {
        Category::Data => {
            let segments: Vec<&Segment> =
                path.as_ref().map_or_else(Vec::new, |p| p.iter().collect());
            // Where the error is, in the document (which is valid JSON: no syntax error).
            let document: Option<serde_json::Value> = serde_json::from_slice(bytes).ok();
            let value = document.as_ref().and_then(|doc| {
                segments.iter().try_fold(doc, |v, segment| match segment {
                    Segment::Map { key } => v.get(key.as_str()),
                    Segment::Seq { index } => v.get(*index),
                    _ => None,
                })
            });
            let in_horizons = matches!(segments.first(), Some(Segment::Map { key }) if key == "horizons")
                && segments.len() == 2;
            if in_horizons && value.is_some_and(serde_json::Value::is_number) {
                return Err(ApiError::new(
                    422,
                    code::INVALID_HORIZON,
                    format!("{at}{err}; a horizon is an integer N >= 1"),
                ));
            }
            if segments.is_empty() && value.is_some_and(serde_json::Value::is_object) {
                return Err(ApiError::new(
                    400,
                    code::MISSING_FIELD,
                    format!("{at}{err}"),
                ));
            }
            Err(ApiError::new(
                400,
                code::INVALID_FIELD,
                format!("{at}{err}"),
            ))
        }
        Category::Syntax | Category::Eof | Category::Io => {
            let index = byte_index(bytes, err.line(), err.column());
            if at_non_finite_token(bytes, index) || at_out_of_range_number(bytes, index) {
                return Err(ApiError::new(
                    422,
                    code::NON_FINITE,
                    format!(
                        "{at}non-finite number (NaN, Infinity or out of f64 range) at line {} column {}; \
                         JSON numbers must be finite",
                        err.line(),
                        err.column()
                    ),
                ));
            }
            Err(ApiError::new(
                400,
                code::MALFORMED_JSON,
                format!("malformed JSON: {err}"),
            ))
        }
    }
}

/// Whether a JSON number that parses to an infinite `f64` ends at (or spans) `index`.
fn at_out_of_range_number(bytes: &[u8], index: usize) -> bool {
    let in_number = |b: &u8| b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E');
    let mut end = index.min(bytes.len());
    while end < bytes.len() && in_number(&bytes[end]) {
        end += 1;
    }
    let mut start = end;
    while start > 0 && in_number(&bytes[start - 1]) {
        start -= 1;
    }
    std::str::from_utf8(&bytes[start..end])
        .ok()
        .and_then(|text| text.parse::<f64>().ok())
        .is_some_and(f64::is_infinite)
}

/// Index of the byte at a 1-based (line, column) position, as `serde_json` reports the
/// character it choked on.
fn byte_index(bytes: &[u8], line: usize, column: usize) -> usize {
    let mut line_start = 0;
    for _ in 1..line {
        match bytes[line_start..].iter().position(|&b| b == b'\n') {
            Some(pos) => line_start += pos + 1,
            None => return bytes.len(),
        }
    }
    (line_start + column.saturating_sub(1)).min(bytes.len())
}

/// Whether the byte at `index` lies in a bare word such as `NaN` or `-Infinity`.
fn at_non_finite_token(bytes: &[u8], index: usize) -> bool {
    let in_word = |b: &u8| b.is_ascii_alphabetic() || *b == b'-' || *b == b'+';
    let mut start = index.min(bytes.len());
    while start > 0 && in_word(&bytes[start - 1]) {
        start -= 1;
    }
    let len = bytes[start..].iter().take_while(|b| in_word(b)).count();
    let word = &bytes[start..start + len];
    NON_FINITE_TOKENS
        .iter()
        .any(|token| word.eq_ignore_ascii_case(token.as_bytes()))
}

/// Serves `state` on `listener` until `shutdown` completes, then stops accepting and
/// lets in-flight requests finish for at most `grace`.
///
/// Each connection is a hyper HTTP/1 connection with
/// [`AppOptions::header_read_timeout`]; at most [`AppOptions::max_connections`] are open
/// at once, and while that many are, no connection is accepted (the kernel holds new
/// ones in the listen backlog). On shutdown the listener is closed (connections still in
/// its backlog are reset), idle connections are closed at once and busy ones after
/// their response.
///
/// # Errors
///
/// None so far: a failed `accept` is retried (after 1 s when it is not the peer's
/// doing, such as the process being out of descriptors), as `axum::serve` did.
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
    grace: Duration,
) -> io::Result<()> {
    let header_read_timeout = state.options.header_read_timeout;
    let slots = Arc::new(tokio::sync::Semaphore::new(
        state
            .options
            .max_connections
            .clamp(1, tokio::sync::Semaphore::MAX_PERMITS),
    ));
    let router = app(state);
    // `true` once shutdown began: every connection then shuts down gracefully.
    let (stopping_tx, stopping_rx) = tokio::sync::watch::channel(false);
    // Every connection holds a receiver; the sender is closed when all are gone.
    let (open_tx, open_rx) = tokio::sync::watch::channel(());
    let mut shutdown = std::pin::pin!(shutdown);
    loop {
        let slot = tokio::select! {
            biased;
            () = &mut shutdown => break,
            slot = Arc::clone(&slots).acquire_owned() => slot,
        };
        let Ok(slot) = slot else {
            unreachable!("the connection semaphore is never closed")
        };
        let accepted = tokio::select! {
            biased;
            () = &mut shutdown => break,
            accepted = listener.accept() => accepted,
        };
        match accepted {
            Ok((stream, _)) => {
                tokio::spawn(serve_connection(
                    stream,
                    router.clone(),
                    header_read_timeout,
                    stopping_rx.clone(),
                    (open_rx.clone(), slot),
                ));
            }
            Err(e) if is_peer_error(&e) => {}
            Err(e) => {
                eprintln!("mpc-function: cannot accept a connection ({e}); retrying in 1 s");
                tokio::select! {
                    () = &mut shutdown => break,
                    () = tokio::time::sleep(Duration::from_secs(1)) => {}
                }
            }
        }
    }
    drop(listener);
    let _ = stopping_tx.send(true);
    drop(open_rx);
    if tokio::time::timeout(grace, open_tx.closed()).await.is_err() {
        eprintln!(
            "mpc-function: in-flight requests did not finish within {} s; stopping",
            grace.as_secs()
        );
    }
    Ok(())
}

/// An `accept` error caused by the peer (it went away before it was accepted): the next
/// connection can be accepted at once.
fn is_peer_error(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionRefused
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::ConnectionReset
    )
}

/// Serves one connection until it closes: the client closes it, a request head does not
/// arrive within `header_read_timeout`, an error, or shutdown (`stopping`) once it is
/// idle. `_open` (the drain's receiver and the connection's slot under the cap) is
/// released when it ends.
async fn serve_connection(
    stream: tokio::net::TcpStream,
    router: Router,
    header_read_timeout: Duration,
    mut stopping: tokio::sync::watch::Receiver<bool>,
    _open: (
        tokio::sync::watch::Receiver<()>,
        tokio::sync::OwnedSemaphorePermit,
    ),
) {
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(header_read_timeout);
    let connection = builder.serve_connection(
        hyper_util::rt::TokioIo::new(stream),
        hyper_util::service::TowerToHyperService::new(router),
    );
    let mut connection = std::pin::pin!(connection);
    tokio::select! {
        // A header-read timeout, a malformed request or a reset: nothing to answer.
        _ = connection.as_mut() => return,
        // Also when `serve` is gone (the sender dropped): shut down too.
        _ = stopping.wait_for(|&stopping| stopping) => {}
    }
    connection.as_mut().graceful_shutdown();
    let _ = connection.await;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rejection(body: &str) -> (u16, String, String) {
        let err = parse_solve_request(body.as_bytes()).unwrap_err();
        (err.status, err.code, err.message)
    }

    #[test]
    fn valid_request_parses() {
        let r = parse_solve_request(br#"{"problem":"p","state":[1,2],"horizons":[3]}"#).unwrap();
        assert_eq!(r.state, [1.0, 2.0]);
    }

    #[test]
    fn numeric_horizons_out_of_u32_range_are_422() {
        for body in [
            r#"{"problem":"p","state":[0],"horizons":[4294967296]}"#,
            r#"{"problem":"p","state":[0],"horizons":[3, -1]}"#,
            r#"{"problem":"p","state":[0],"horizons":[2.5]}"#,
        ] {
            let (status, code, message) = rejection(body);
            assert_eq!((status, code.as_str()), (422, "invalid_horizon"), "{body}");
            assert!(message.starts_with("horizons["), "{message}");
        }
        let (status, code, _) = rejection(r#"{"problem":"p","state":[0],"horizons":["6"]}"#);
        assert_eq!((status, code.as_str()), (400, "invalid_field"));
    }

    #[test]
    fn non_finite_tokens_are_422() {
        for body in [
            r#"{"problem":"p","state":[NaN, 0],"horizons":[3]}"#,
            r#"{"problem":"p","state":[0, -Infinity],"horizons":[3]}"#,
            r#"{"problem":"p","state":[Infinity],"horizons":[3]}"#,
            "{\"problem\":\"p\",\n\"state\":[0,\n  NaN],\"horizons\":[3]}",
            r#"{"problem":"p","state":[1e999],"horizons":[3]}"#,
            r#"{"problem":"p","state":[0],"deadline_ms":NaN,"horizons":[3]}"#,
        ] {
            let (status, code, message) = rejection(body);
            assert_eq!(
                (status, code.as_str()),
                (422, "non_finite"),
                "{body}: {message}"
            );
        }
    }

    #[test]
    fn other_syntax_errors_are_400_malformed() {
        for body in [
            r#"{"problem":"p","state":[0,"#,
            r#"{"problem":"p","state":[Nope],"horizons":[3]}"#,
            r#"{"problem":"NaN","state":[0] "horizons":[3]}"#,
            r#"{"problem":"p","state":[0],"horizons":[3]} trailing"#,
            "",
            "not json",
        ] {
            let (status, code, message) = rejection(body);
            assert_eq!(
                (status, code.as_str()),
                (400, "malformed_json"),
                "{body}: {message}"
            );
        }
    }

    #[test]
    fn missing_and_mistyped_fields_are_400_with_the_path() {
        let (status, code, message) = rejection(r#"{"problem":"p","horizons":[3]}"#);
        assert_eq!((status, code.as_str()), (400, "missing_field"));
        assert!(message.contains("state"), "{message}");
        let (status, code, message) =
            rejection(r#"{"problem":"p","state":[0,"x"],"horizons":[3]}"#);
        assert_eq!((status, code.as_str()), (400, "invalid_field"));
        assert!(message.starts_with("state[1]: "), "{message}");
    }

    #[test]
    fn api_key_accepts_only_the_exact_bearer_token() {
        let key = ApiKey::new("s3cret").unwrap();
        let header = |s: &str| HeaderValue::from_str(s).unwrap();
        assert!(key.accepts(Some(&header("Bearer s3cret"))));
        assert!(key.accepts(Some(&header("bearer s3cret"))));
        assert!(!key.accepts(Some(&header("Bearer s3cre"))));
        assert!(!key.accepts(Some(&header("Bearer s3cret2"))));
        assert!(!key.accepts(Some(&header("Basic s3cret"))));
        assert!(!key.accepts(Some(&header("Bearer"))));
        assert!(!key.accepts(None));
        assert_eq!(format!("{key:?}"), "ApiKey(<redacted>)");
        assert!(ApiKey::new("").is_none());
        assert!(ApiKey::new("new\nline").is_none());
    }

    #[test]
    fn the_soft_open_files_limit_is_read_from_proc_limits() {
        let limits = "Limit                     Soft Limit           Hard Limit           Units     \n\
                      Max cpu time              unlimited            unlimited            seconds   \n\
                      Max open files            20000                40000                files     \n\
                      Max locked memory         8388608              8388608              bytes     \n";
        assert_eq!(soft_open_files_limit(limits), Some(20000));
        let unlimited = limits.replace("20000                40000", "unlimited unlimited");
        assert_eq!(soft_open_files_limit(&unlimited), None);
        assert_eq!(
            soft_open_files_limit("Max cpu time unlimited unlimited"),
            None
        );
        // This process's (Linux: the file exists).
        if std::path::Path::new("/proc/self/limits").exists() {
            assert!(open_files_limit().is_some_and(|n| n > 0));
        }
    }

    #[test]
    fn the_default_connection_cap_is_at_most_half_the_descriptor_limit() {
        assert_eq!(max_connections_for(Some(20_000)), 1024);
        assert_eq!(max_connections_for(Some(2048)), 1024);
        assert_eq!(max_connections_for(Some(1024)), 512);
        assert_eq!(max_connections_for(Some(1)), 1);
        assert_eq!(max_connections_for(None), 1024);
        assert_eq!(
            AppOptions::default().max_connections,
            max_connections_for(open_files_limit())
        );
    }

    #[test]
    fn json_content_types() {
        let with = |v: &str| {
            let mut h = HeaderMap::new();
            h.insert(header::CONTENT_TYPE, HeaderValue::from_str(v).unwrap());
            check_json_content_type(&h)
        };
        assert!(with("application/json").is_ok());
        assert!(with("Application/JSON; charset=utf-8").is_ok());
        assert!(with("application/vnd.api+json").is_ok());
        assert_eq!(with("text/plain").unwrap_err().status, 415);
        assert_eq!(
            check_json_content_type(&HeaderMap::new())
                .unwrap_err()
                .status,
            415
        );
    }
}
