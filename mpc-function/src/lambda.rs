//! AWS Lambda: the same router, fed by the Lambda Runtime API through `lambda_http`.
//!
//! API Gateway HTTP API (payload v2) and Function URL events become HTTP requests to the
//! router, so `POST /v1/solve` behaves exactly as on a plain server, status codes and
//! error bodies included. Any other event (a direct `aws lambda invoke` whose payload is a
//! solve request) is passed through as `POST /events` and answered with the response body
//! itself.

use crate::engine::Engine;
use crate::http::{AppOptions, AppState, app};

/// Set by the Lambda execution environment (and by emulators); its presence selects
/// Lambda mode.
pub const RUNTIME_API_ENV: &str = "AWS_LAMBDA_RUNTIME_API";

/// Variables the Lambda runtime client requires besides [`RUNTIME_API_ENV`] (it panics
/// without them, so they are checked first).
pub const REQUIRED_ENV: [&str; 3] = [
    "AWS_LAMBDA_FUNCTION_NAME",
    "AWS_LAMBDA_FUNCTION_MEMORY_SIZE",
    "AWS_LAMBDA_FUNCTION_VERSION",
];

/// Why the Lambda loop could not run.
#[derive(Debug, thiserror::Error)]
pub enum LambdaError {
    /// The environment is not a Lambda execution environment.
    #[error("Lambda mode needs the environment variables {0}")]
    MissingEnv(String),
    /// The runtime client stopped with an error.
    #[error("Lambda runtime: {0}")]
    Runtime(String),
}

/// Whether the process runs under the Lambda Runtime API.
#[must_use]
pub fn is_lambda() -> bool {
    std::env::var_os(RUNTIME_API_ENV).is_some()
}

/// Serves Lambda invocations until the runtime stops. `options.lambda_pass_through` is
/// turned on (raw invocations arrive as `POST /events`).
///
/// # Errors
///
/// [`LambdaError::MissingEnv`] outside a Lambda environment, [`LambdaError::Runtime`] if
/// the runtime client fails.
pub async fn run(engine: Engine, options: AppOptions) -> Result<(), LambdaError> {
    let missing: Vec<&str> = std::iter::once(RUNTIME_API_ENV)
        .chain(REQUIRED_ENV)
        .filter(|name| std::env::var_os(name).is_none())
        .collect();
    if !missing.is_empty() {
        return Err(LambdaError::MissingEnv(missing.join(", ")));
    }
    let options = AppOptions {
        lambda_pass_through: true,
        ..options
    };
    let router = app(AppState::new(engine, options));
    lambda_http::run(router)
        .await
        .map_err(|e| LambdaError::Runtime(e.to_string()))
}
