//! `mpc-function`: the MPC function as a plain HTTP server (Knative, Cloud Run, OpenFaaS,
//! anything that routes HTTP to `$PORT`) or, when `AWS_LAMBDA_RUNTIME_API` is set, as an
//! AWS Lambda function. See `mpc-function/README.md`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Parser;
use mpc_function::{ApiKey, AppOptions, AppState, Engine, EngineConfig, SolverKind, lambda, serve};
use mpc_protocol::Limits;

/// How long in-flight requests may take to finish after SIGTERM or SIGINT.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// Default of `--header-read-timeout-ms`.
#[allow(clippy::cast_possible_truncation)] // 10 000 ms
const DEFAULT_HEADER_READ_TIMEOUT_MS: u64 =
    AppOptions::DEFAULT_HEADER_READ_TIMEOUT.as_millis() as u64;

/// Descriptors kept for everything but connections (stdio, the runtime, the listener,
/// spec files) when `--max-connections` is checked against the open-files limit.
const RESERVED_DESCRIPTORS: u64 = 64;

/// The stateless MPC function (HTTP/JSON; AWS Lambda compatible).
#[derive(Debug, Parser)]
#[command(name = "mpc-function", version)]
struct Cli {
    /// Address to listen on [default: 0.0.0.0:$PORT, PORT defaulting to 8080].
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// Port when --listen is not given.
    #[arg(long, env = "PORT", default_value_t = 8080)]
    port: u16,
    /// Load more problems from a spec file or a directory of .json/.toml specs (repeatable;
    /// a directory's files that are not specs, such as harness scenarios, are skipped).
    #[arg(long, value_name = "FILE_OR_DIR")]
    problems: Vec<PathBuf>,
    /// Largest request body accepted, in bytes (larger ones get 413).
    #[arg(long, default_value_t = AppOptions::DEFAULT_BODY_LIMIT_BYTES)]
    body_limit_bytes: usize,
    /// Require `Authorization: Bearer <KEY>` on every route but /health.
    #[arg(long, env = "MPC_API_KEY", hide_env_values = true, value_name = "KEY")]
    api_key: Option<String>,
    /// Largest horizon N a request may ask for.
    #[arg(long, default_value_t = Limits::DEFAULT_MAX_HORIZON)]
    max_horizon: u32,
    /// Largest number of horizons in one request.
    #[arg(long, default_value_t = Limits::DEFAULT_MAX_HORIZONS)]
    max_horizons: usize,
    /// Most states an inline spec may have (larger problems: load them with --problems).
    #[arg(long, default_value_t = EngineConfig::DEFAULT_MAX_INLINE_STATES)]
    max_inline_states: usize,
    /// Server-side timeout of one request in milliseconds (answered with 503); keep it
    /// below the platform's.
    #[arg(long, default_value_t = 2500)]
    timeout_ms: u64,
    /// Close a connection that has not sent a complete request head within this many
    /// milliseconds (also the longest a kept-alive connection waits idle between requests).
    #[arg(long, default_value_t = DEFAULT_HEADER_READ_TIMEOUT_MS)]
    header_read_timeout_ms: u64,
    /// Most connections open at once; beyond it new connections wait in the listen
    /// backlog until one closes [default: 1024, or half the open-files limit when lower].
    #[arg(long, value_name = "N")]
    max_connections: Option<usize>,
    /// Worker threads for the horizons of a request (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Time budget of one inline spec's design in milliseconds: past it the spec is
    /// answered 422 (keep it below --timeout-ms so that the client gets the reason).
    #[arg(long, default_value_t = millis(EngineConfig::DEFAULT_INLINE_DESIGN_BUDGET), value_parser = clap::value_parser!(u64).range(1..))]
    inline_design_budget_ms: u64,
    /// Threads that design inline specs (designs never run on the solve workers).
    #[arg(long, default_value_t = EngineConfig::DEFAULT_DESIGN_THREADS, value_parser = counts(1, 64))]
    design_threads: usize,
    /// Inline specs that may wait for a design thread; a new one beyond gets 503.
    #[arg(long, default_value_t = EngineConfig::DEFAULT_DESIGN_QUEUE, value_parser = counts(0, 4096))]
    design_queue: usize,
    /// Time budget of each --problems spec's design at start-up, in seconds.
    #[arg(long, default_value_t = EngineConfig::DEFAULT_STARTUP_DESIGN_BUDGET.as_secs(), value_parser = clap::value_parser!(u64).range(1..))]
    startup_design_budget_s: u64,
    /// Estimated work of a request (sum over its horizons of N (n + m)^3, plus the
    /// model's evaluations for a nonlinear spec) from which it runs on the heavy lane.
    #[arg(long, default_value_t = EngineConfig::DEFAULT_HEAVY_WORK)]
    heavy_work: f64,
    /// Threads of the heavy lane (requests at or above --heavy-work).
    #[arg(long, default_value_t = EngineConfig::DEFAULT_HEAVY_THREADS, value_parser = counts(1, 64))]
    heavy_threads: usize,
    /// Heavy requests that may wait for a heavy thread; beyond, 503 at once.
    #[arg(long, default_value_t = EngineConfig::DEFAULT_HEAVY_QUEUE, value_parser = counts(0, 4096))]
    heavy_queue: usize,
    /// Warm-started chains a request's horizons are solved in (0: every horizon starts
    /// cold); at most this many threads work on one request. Default: 2, or 1 with one
    /// worker thread.
    #[arg(long)]
    warm_chains: Option<usize>,
    /// QP solver: riccati (structure-exploiting interior point, handing undecided horizons
    /// to Clarabel) or clarabel (the reference).
    #[arg(long, default_value_t = SolverKind::Riccati)]
    solver: SolverKind,
    /// Solve every horizon, even those that are the LQR continuation of a shorter one.
    #[arg(long)]
    solve_every_horizon: bool,
    /// Do not print a line per request.
    #[arg(long)]
    quiet: bool,
}

/// Start-up errors (a flag, a `--problems` spec, the engine) exit with status 2 and one
/// line; a server that fails after it started exits with status 1.
#[tokio::main]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    let (engine, options) = match start(&cli) {
        Ok(started) => started,
        Err(e) => {
            eprintln!("mpc-function: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(&cli, engine, options).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mpc-function: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The engine with its problems loaded, and the HTTP options, from the flags.
fn start(cli: &Cli) -> anyhow::Result<(Engine, AppOptions)> {
    if !(cli.heavy_work.is_finite() && cli.heavy_work >= 0.0) {
        bail!("--heavy-work must be a finite number at least 0");
    }
    let engine = Engine::with_catalog(EngineConfig {
        limits: Limits {
            max_horizon: cli.max_horizon,
            max_horizons: cli.max_horizons,
        },
        threads: cli.threads,
        warm_chains: cli
            .warm_chains
            .unwrap_or_else(|| EngineConfig::binary_warm_chains(cli.threads)),
        max_inline_states: cli.max_inline_states,
        derive_from_shorter: !cli.solve_every_horizon,
        solver: cli.solver,
        inline_design_budget: Duration::from_millis(cli.inline_design_budget_ms),
        design_threads: cli.design_threads,
        design_queue: cli.design_queue,
        startup_design_budget: Duration::from_secs(cli.startup_design_budget_s),
        heavy_work: cli.heavy_work,
        heavy_threads: cli.heavy_threads,
        heavy_queue: cli.heavy_queue,
        ..EngineConfig::default()
    })
    .context("cannot start the engine")?;
    for path in &cli.problems {
        let loaded = engine
            .load_problems_listing_skipped(path)
            .context("cannot load --problems")?;
        for skipped in &loaded.skipped {
            println!(
                "mpc-function: skipped {}: {}",
                skipped.path.display(),
                skipped.reason
            );
        }
        println!(
            "mpc-function: loaded {} from {}",
            loaded.names.join(", "),
            path.display()
        );
    }
    let api_key = match cli.api_key.as_deref() {
        None | Some("") => None,
        Some(key) => Some(
            ApiKey::new(key)
                .context("the API key must be printable ASCII without spaces or line breaks")?,
        ),
    };
    if cli.timeout_ms == 0 {
        bail!("--timeout-ms must be at least 1");
    }
    if cli.header_read_timeout_ms == 0 {
        bail!("--header-read-timeout-ms must be at least 1");
    }
    let max_connections = match cli.max_connections {
        None => AppOptions::default_max_connections(),
        Some(0) => bail!("--max-connections must be at least 1"),
        Some(n) => {
            let usable = mpc_function::http::open_files_limit()
                .map(|limit| limit.saturating_sub(RESERVED_DESCRIPTORS));
            if let Some(usable) = usable.filter(|&usable| n as u64 > usable) {
                bail!(
                    "--max-connections {n} is above the open-files limit less {RESERVED_DESCRIPTORS} \
                     descriptors kept for the rest ({usable}); raise `ulimit -n` or lower it"
                );
            }
            n
        }
    };
    let options = AppOptions {
        api_key,
        body_limit_bytes: cli.body_limit_bytes,
        timeout: Duration::from_millis(cli.timeout_ms),
        log_requests: !cli.quiet,
        lambda_pass_through: false,
        header_read_timeout: Duration::from_millis(cli.header_read_timeout_ms),
        max_connections,
    };
    Ok((engine, options))
}

/// Serves Lambda invocations or HTTP until a shutdown signal.
async fn run(cli: &Cli, engine: Engine, options: AppOptions) -> anyhow::Result<()> {
    if lambda::is_lambda() {
        println!("mpc-function: serving AWS Lambda invocations");
        return lambda::run(engine, options).await.map_err(Into::into);
    }

    let addr = cli
        .listen
        .unwrap_or_else(|| SocketAddr::from(([0, 0, 0, 0], cli.port)));
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("cannot listen on {addr}"))?;
    let local = listener.local_addr().context("no local address")?;
    // Tests and scripts read the port from this line (useful with port 0).
    println!("mpc-function: listening on http://{local}");
    serve(
        listener,
        AppState::new(engine, options),
        shutdown_signal(),
        SHUTDOWN_GRACE,
    )
    .await
    .context("server failed")?;
    println!("mpc-function: stopped");
    Ok(())
}

/// A duration's milliseconds, for a flag's default.
#[allow(clippy::cast_possible_truncation)] // the defaults are seconds
const fn millis(duration: Duration) -> u64 {
    duration.as_millis() as u64
}

/// The parser of a count flag within `min..=max`.
fn counts(min: u64, max: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(min..=max)
}

/// Completes on SIGTERM (what Knative, Cloud Run and container runtimes send) or SIGINT.
async fn shutdown_signal() {
    let interrupt = async {
        // If SIGINT cannot be watched, wait for SIGTERM alone rather than stop at once.
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut terminate) => {
                tokio::select! {
                    () = interrupt => {}
                    _ = terminate.recv() => {}
                }
            }
            Err(e) => {
                eprintln!("mpc-function: cannot watch SIGTERM ({e}); stopping on SIGINT only");
                interrupt.await;
            }
        }
    }
    #[cfg(not(unix))]
    interrupt.await;
    println!("mpc-function: shutting down, finishing in-flight requests");
}
