//! Async HTTP client of the MPC function (its HTTP API is documented in
//! `mpc-function/README.md`, section "Endpoints").
//!
//! One [`Client`] is built once and shared: it keeps connections alive between requests,
//! so that a controller's per-step solve does not pay a TCP (or TLS) handshake.
//!
//! ```no_run
//! use std::time::Duration;
//!
//! use mpc_client::{Client, ClientConfig, ClientError};
//! use mpc_client::mpc_protocol::SolveRequest;
//!
//! # async fn step() -> Result<(), ClientError> {
//! let client = Client::new(ClientConfig {
//!     api_key: std::env::var("MPC_API_KEY").ok(),
//!     timeout: Duration::from_millis(40),
//!     ..ClientConfig::new("http://127.0.0.1:8080")
//! })?;
//!
//! let request = SolveRequest {
//!     problem: Some("paper-example".to_owned()),
//!     state: vec![1.0, 0.0],
//!     horizons: vec![5, 10, 20],
//!     deadline_ms: Some(30.0),
//!     ..SolveRequest::default()
//! };
//! match client.solve(&request).await {
//!     Ok(response) => println!("{} results", response.results.len()),
//!     // Late or unreachable: the local controller carries on without the cloud.
//!     Err(ClientError::Timeout | ClientError::Transport(_)) => {}
//!     Err(other) => return Err(other),
//! }
//! # Ok(())
//! # }
//! ```
//!
//! The client needs a tokio runtime with the time driver and I/O enabled (a background
//! runtime in the FMU, the harness's own runtime elsewhere). It never logs, and neither
//! its `Debug` output nor its errors contain the API key.

use std::fmt;
use std::time::Duration;

use mpc_protocol::{
    ErrorBody, HealthResponse, ProblemsResponse, SolveRequest, SolveResponse, path,
};
use reqwest::header::{ACCEPT, AUTHORIZATION, CONTENT_TYPE, HeaderValue};
use reqwest::{RequestBuilder, Url};
use serde::de::DeserializeOwned;

pub use mpc_protocol;

/// How to reach the function. Build with [`ClientConfig::new`] and override fields:
/// `ClientConfig { api_key: Some(key), ..ClientConfig::new(url) }`.
#[derive(Clone, PartialEq, Eq)]
pub struct ClientConfig {
    /// Base URL of the function, with or without a trailing slash, e.g.
    /// `http://127.0.0.1:8080` or `https://example.invalid/prod/`. Must not carry
    /// credentials, a query or a fragment.
    pub base_url: String,
    /// Sent as `Authorization: Bearer <key>` when set; never printed.
    pub api_key: Option<String>,
    /// Total time allowed for one request, from connecting to the end of the response
    /// body; the default of [`Client::solve`] and [`Client::health`].
    pub timeout: Duration,
    /// Time allowed to establish a connection (within `timeout`).
    pub connect_timeout: Duration,
    /// How long an idle kept-alive connection stays in the pool.
    pub pool_idle_timeout: Duration,
}

impl ClientConfig {
    /// Default of [`ClientConfig::timeout`].
    pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(1);
    /// Default of [`ClientConfig::connect_timeout`].
    pub const DEFAULT_CONNECT_TIMEOUT: Duration = Duration::from_secs(1);
    /// Default of [`ClientConfig::pool_idle_timeout`].
    pub const DEFAULT_POOL_IDLE_TIMEOUT: Duration = Duration::from_secs(90);

    /// A configuration for `base_url` without an API key and with the default timeouts.
    #[must_use]
    pub fn new(base_url: impl Into<String>) -> Self {
        Self {
            base_url: base_url.into(),
            api_key: None,
            timeout: Self::DEFAULT_TIMEOUT,
            connect_timeout: Self::DEFAULT_CONNECT_TIMEOUT,
            pool_idle_timeout: Self::DEFAULT_POOL_IDLE_TIMEOUT,
        }
    }
}

impl fmt::Debug for ClientConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ClientConfig")
            .field("base_url", &self.base_url)
            .field("api_key", &self.api_key.as_ref().map(|_| Redacted))
            .field("timeout", &self.timeout)
            .field("connect_timeout", &self.connect_timeout)
            .field("pool_idle_timeout", &self.pool_idle_timeout)
            .finish()
    }
}

/// Stands in for a secret in `Debug` output.
struct Redacted;

impl fmt::Debug for Redacted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

/// Why a call to the function did not produce a response body of the expected type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClientError {
    /// The [`ClientConfig`] is unusable (bad URL, API key not a valid header value).
    #[error("invalid client configuration: {0}")]
    Config(String),
    /// No complete response arrived within the request's timeout.
    #[error("request timed out")]
    Timeout,
    /// The connection could not be made or broke down (refused, reset, DNS, TLS).
    #[error("transport error: {0}")]
    Transport(String),
    /// The function answered with a non-2xx status. `code` and `message` come from its
    /// [`ErrorBody`]; when the body is not one, `code` is [`ClientError::UNKNOWN_CODE`]
    /// and `message` the start of the raw body (or the status's reason phrase).
    #[error("HTTP {status} {code}: {message}")]
    Status {
        /// HTTP status code.
        status: u16,
        /// Machine code of the error, e.g. `invalid_dimension`.
        code: String,
        /// Human-readable explanation.
        message: String,
    },
    /// A 2xx response whose body is not the expected JSON.
    #[error("undecodable response body: {0}")]
    Decode(String),
    /// The request could not be serialized.
    #[error("request could not be encoded: {0}")]
    Encode(String),
}

impl ClientError {
    /// `code` of a [`ClientError::Status`] whose body was not an [`ErrorBody`].
    pub const UNKNOWN_CODE: &str = "unknown";
}

/// Most of a non-JSON error body kept in [`ClientError::Status`], in bytes.
const MAX_RAW_MESSAGE_BYTES: usize = 512;
/// Most of an undecodable body quoted in [`ClientError::Decode`], in bytes.
const MAX_QUOTED_BODY_BYTES: usize = 120;

/// A connection-pooling client of one MPC function. Cheap to clone (clones share the
/// pool).
#[derive(Clone)]
pub struct Client {
    http: reqwest::Client,
    base_url: String,
    solve_url: Url,
    health_url: Url,
    problems_url: Url,
    authorization: Option<HeaderValue>,
    timeout: Duration,
}

impl fmt::Debug for Client {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Client")
            .field("base_url", &self.base_url)
            .field("api_key", &self.authorization.as_ref().map(|_| Redacted))
            .field("timeout", &self.timeout)
            .finish_non_exhaustive()
    }
}

impl Client {
    /// A client for the function at `config.base_url`. Makes no request.
    ///
    /// # Errors
    ///
    /// [`ClientError::Config`] if the base URL is not an absolute `http`/`https` URL
    /// (or carries credentials, a query or a fragment), if the API key is empty or not a
    /// valid header value, or if the HTTP stack cannot be initialized.
    pub fn new(config: ClientConfig) -> Result<Self, ClientError> {
        let base_url = normalize_base_url(&config.base_url)?;
        let endpoint = |path: &str| {
            Url::parse(&format!("{base_url}{path}"))
                .map_err(|err| ClientError::Config(format!("base_url: {err}")))
        };
        let solve_url = endpoint(path::SOLVE)?;
        let health_url = endpoint(path::HEALTH)?;
        let problems_url = endpoint(path::PROBLEMS)?;

        let authorization = config.api_key.as_deref().map(bearer_header).transpose()?;

        // reqwest's TLS needs a process-wide crypto provider: ring, unless the host
        // process (a co-simulation tool loading the FMU, say) installed one already.
        // rustls 0.23.48 deprecates ring's provider for lacking post-quantum key
        // exchange; it still negotiates TLS 1.2/1.3 with X25519 and the usual suites,
        // which every FaaS endpoint serves, and spares the aws-lc C build.
        #[allow(deprecated)]
        if rustls::crypto::CryptoProvider::get_default().is_none() {
            // Err only when another thread installed one in between: that one serves.
            let _ = rustls::crypto::ring::default_provider().install_default();
        }
        let http = reqwest::Client::builder()
            .user_agent(concat!("mpc-client/", env!("CARGO_PKG_VERSION")))
            .http1_only()
            .tcp_nodelay(true)
            .pool_idle_timeout(config.pool_idle_timeout)
            .connect_timeout(config.connect_timeout)
            .timeout(config.timeout)
            // A redirect would resend the solve elsewhere; the function never redirects.
            .redirect(reqwest::redirect::Policy::none())
            .build()
            .map_err(|err| ClientError::Config(error_chain(&err)))?;

        Ok(Self {
            http,
            base_url,
            solve_url,
            health_url,
            problems_url,
            authorization,
            timeout: config.timeout,
        })
    }

    /// The base URL requests go to, without a trailing slash.
    #[must_use]
    pub fn base_url(&self) -> &str {
        &self.base_url
    }

    /// `POST /v1/solve` within the configured timeout.
    ///
    /// # Errors
    ///
    /// [`ClientError::Timeout`], [`ClientError::Transport`], [`ClientError::Status`] for a
    /// non-2xx answer, [`ClientError::Decode`] for a body that is not a [`SolveResponse`].
    pub async fn solve(&self, request: &SolveRequest) -> Result<SolveResponse, ClientError> {
        self.solve_with_timeout(request, self.timeout).await
    }

    /// `POST /v1/solve`, giving up after `timeout` (e.g. what is left of a control
    /// period) instead of the configured one.
    ///
    /// # Errors
    ///
    /// As [`Client::solve`].
    pub async fn solve_with_timeout(
        &self,
        request: &SolveRequest,
        timeout: Duration,
    ) -> Result<SolveResponse, ClientError> {
        let body =
            serde_json::to_vec(request).map_err(|err| ClientError::Encode(err.to_string()))?;
        let builder = self
            .http
            .post(self.solve_url.clone())
            .header(CONTENT_TYPE, "application/json")
            .body(body);
        self.send(builder, timeout).await
    }

    /// `GET /health` within the configured timeout.
    ///
    /// # Errors
    ///
    /// As [`Client::solve`], decoding a [`HealthResponse`].
    pub async fn health(&self) -> Result<HealthResponse, ClientError> {
        let builder = self.http.get(self.health_url.clone());
        self.send(builder, self.timeout).await
    }

    /// `GET /v1/problems` within the configured timeout.
    ///
    /// # Errors
    ///
    /// As [`Client::solve`], decoding a [`ProblemsResponse`].
    pub async fn problems(&self) -> Result<ProblemsResponse, ClientError> {
        let builder = self.http.get(self.problems_url.clone());
        self.send(builder, self.timeout).await
    }

    async fn send<T: DeserializeOwned>(
        &self,
        builder: RequestBuilder,
        timeout: Duration,
    ) -> Result<T, ClientError> {
        let mut builder = builder.timeout(timeout).header(ACCEPT, "application/json");
        if let Some(authorization) = &self.authorization {
            builder = builder.header(AUTHORIZATION, authorization.clone());
        }
        let response = builder.send().await.map_err(transport_error)?;
        let status = response.status();
        // The whole body is read even for errors, so the connection can be reused.
        let body = response.bytes().await.map_err(transport_error)?;
        if !status.is_success() {
            return Err(status_error(status, &body));
        }
        serde_json::from_slice(&body).map_err(|err| {
            ClientError::Decode(format!(
                "{err} (body starts {:?})",
                truncate(&String::from_utf8_lossy(&body), MAX_QUOTED_BODY_BYTES)
            ))
        })
    }
}

/// Checks `base_url` and returns it without trailing slashes, ready for `{base}{path}`.
fn normalize_base_url(base_url: &str) -> Result<String, ClientError> {
    let invalid = |why: &str| ClientError::Config(format!("base_url {base_url:?}: {why}"));
    let parsed = Url::parse(base_url.trim()).map_err(|err| invalid(&err.to_string()))?;
    if !matches!(parsed.scheme(), "http" | "https") {
        return Err(invalid("scheme must be http or https"));
    }
    if parsed.host_str().is_none_or(str::is_empty) {
        return Err(invalid("no host"));
    }
    if !parsed.username().is_empty() || parsed.password().is_some() {
        // Credentials in a URL end up in error messages; keys go in `api_key`.
        return Err(ClientError::Config(
            "base_url must not carry credentials; use api_key".to_owned(),
        ));
    }
    if parsed.query().is_some() || parsed.fragment().is_some() {
        return Err(invalid("must not have a query or fragment"));
    }
    Ok(parsed.as_str().trim_end_matches('/').to_owned())
}

/// `Bearer <key>` as a header value marked sensitive (kept out of HTTP debug output).
fn bearer_header(api_key: &str) -> Result<HeaderValue, ClientError> {
    if api_key.trim().is_empty() {
        return Err(ClientError::Config("api_key is empty".to_owned()));
    }
    let mut value = HeaderValue::from_str(&format!("Bearer {api_key}")).map_err(|_| {
        ClientError::Config("api_key contains characters not allowed in a header".to_owned())
    })?;
    value.set_sensitive(true);
    Ok(value)
}

fn transport_error(err: reqwest::Error) -> ClientError {
    if err.is_timeout() {
        ClientError::Timeout
    } else {
        ClientError::Transport(error_chain(&err))
    }
}

/// A non-2xx answer as [`ClientError::Status`], from its [`ErrorBody`] if it is one.
fn status_error(status: reqwest::StatusCode, body: &[u8]) -> ClientError {
    let (code, message) = match serde_json::from_slice::<ErrorBody>(body) {
        Ok(ErrorBody { error }) => (error.code, error.message),
        Err(_) => {
            let raw = String::from_utf8_lossy(body);
            let raw = truncate(raw.trim(), MAX_RAW_MESSAGE_BYTES);
            let message = if raw.is_empty() {
                status.canonical_reason().unwrap_or("no body").to_owned()
            } else {
                raw.to_owned()
            };
            (ClientError::UNKNOWN_CODE.to_owned(), message)
        }
    };
    ClientError::Status {
        status: status.as_u16(),
        code,
        message,
    }
}

/// `err` and its sources, joined by `: ` (reqwest's own `Display` hides the cause).
fn error_chain(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut source = err.source();
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        if !text.ends_with(&cause_text) {
            text.push_str(": ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// The longest prefix of `text` of at most `max_bytes` bytes that ends on a char boundary.
fn truncate(text: &str, max_bytes: usize) -> &str {
    if text.len() <= max_bytes {
        return text;
    }
    let mut end = max_bytes;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_url_is_normalized_with_or_without_trailing_slash() {
        for (given, expected) in [
            ("http://127.0.0.1:8080", "http://127.0.0.1:8080"),
            ("http://127.0.0.1:8080/", "http://127.0.0.1:8080"),
            (
                "https://example.invalid/prod/",
                "https://example.invalid/prod",
            ),
            (
                "https://example.invalid/prod//",
                "https://example.invalid/prod",
            ),
        ] {
            assert_eq!(normalize_base_url(given).unwrap(), expected);
        }
        let client = Client::new(ClientConfig::new("http://127.0.0.1:8080/")).unwrap();
        assert_eq!(client.solve_url.as_str(), "http://127.0.0.1:8080/v1/solve");
        assert_eq!(client.health_url.as_str(), "http://127.0.0.1:8080/health");
        assert_eq!(
            client.problems_url.as_str(),
            "http://127.0.0.1:8080/v1/problems"
        );
    }

    #[test]
    fn unusable_base_urls_are_rejected() {
        for bad in [
            "",
            "127.0.0.1:8080",
            "ftp://example.invalid",
            "http://user:secret@example.invalid",
            "http://example.invalid/?stage=prod",
            "http://example.invalid/#frag",
        ] {
            let err = Client::new(ClientConfig::new(bad)).unwrap_err();
            assert!(matches!(err, ClientError::Config(_)), "{bad}: {err}");
            assert!(!err.to_string().contains("secret"), "{err}");
        }
    }

    #[test]
    fn unusable_api_keys_are_rejected_without_echoing_them() {
        for bad in ["", "  ", "line\nbreak-secret"] {
            let config = ClientConfig {
                api_key: Some(bad.to_owned()),
                ..ClientConfig::new("http://127.0.0.1:8080")
            };
            let err = Client::new(config).unwrap_err();
            assert!(matches!(err, ClientError::Config(_)), "{err}");
            assert!(!err.to_string().contains("secret"), "{err}");
        }
    }

    #[test]
    fn debug_output_redacts_the_api_key() {
        let config = ClientConfig {
            api_key: Some("s3cr3t-key".to_owned()),
            ..ClientConfig::new("http://127.0.0.1:8080")
        };
        let config_debug = format!("{config:?}");
        assert!(!config_debug.contains("s3cr3t"), "{config_debug}");
        assert!(config_debug.contains("<redacted>"), "{config_debug}");

        let client = Client::new(config).unwrap();
        let client_debug = format!("{client:?}");
        assert!(!client_debug.contains("s3cr3t"), "{client_debug}");
        assert!(client_debug.contains("<redacted>"), "{client_debug}");

        let without_key = format!("{:?}", ClientConfig::new("http://127.0.0.1:8080"));
        assert!(without_key.contains("api_key: None"), "{without_key}");
    }

    #[test]
    fn status_error_falls_back_to_raw_text() {
        let err = status_error(reqwest::StatusCode::BAD_GATEWAY, b"  upstream down \n");
        assert_eq!(
            err,
            ClientError::Status {
                status: 502,
                code: "unknown".to_owned(),
                message: "upstream down".to_owned(),
            }
        );
        let empty = status_error(reqwest::StatusCode::SERVICE_UNAVAILABLE, b"");
        assert!(
            matches!(&empty, ClientError::Status { message, .. } if message == "Service Unavailable"),
            "{empty}"
        );
        let long = "é".repeat(MAX_RAW_MESSAGE_BYTES);
        let err = status_error(reqwest::StatusCode::BAD_GATEWAY, long.as_bytes());
        assert!(
            matches!(&err, ClientError::Status { message, .. } if message.len() <= MAX_RAW_MESSAGE_BYTES && message.len() >= MAX_RAW_MESSAGE_BYTES - 1),
            "{err}"
        );
    }

    #[test]
    fn truncate_respects_char_boundaries() {
        assert_eq!(truncate("abc", 5), "abc");
        assert_eq!(truncate("abc", 2), "ab");
        assert_eq!(truncate("aé", 2), "a");
        assert_eq!(truncate("", 0), "");
    }
}
