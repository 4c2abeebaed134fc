//! `mpc-bench`: the MPC function's figures on this machine.
//!
//! ```text
//! cargo run --release -p mpc-function --bin mpc-bench                # all of the below
//! cargo run --release -p mpc-function --bin mpc-bench -- in-process   # 17-horizon request
//! cargo run --release -p mpc-function --bin mpc-bench -- http         # loopback round trip
//! cargo run --release -p mpc-function --bin mpc-bench -- load --rate 200 --duration-s 60
//! cargo run --release -p mpc-function --bin mpc-bench -- tolerances   # settings sweep
//! cargo run --release -p mpc-function --bin mpc-bench -- cold-start   # process start to answer
//! ```
//!
//! The request: `ball-and-beam`, horizons 6..22 (17 QPs), reference 0.52, from the state
//! [0.1, 0, 0]; `--states mixed` cycles through states near the constraints as well,
//! `--states near` through [-0.52, 0, 0], [-0.3, 0.2, 0.05] and [0.4, 0.1, 0.02] only;
//! `--reference changing` gives every request its own reference (0.40..0.52, never the
//! same twice in a run). `--solver` and `--threads` configure the engine as the
//! `mpc-function` flags of the same names do. `in-process` also prints the CPU time per
//! request and what it costs on AWS Lambda (see [`lambda_cost`]). The HTTP modes start the server in this process on 127.0.0.1:0
//! (or use `--url`); the load mode sends at a constant rate whatever the latency (open
//! loop, so slow responses cannot hold back later requests) and times each request from
//! its send.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use mpc_client::{Client, ClientConfig};
use mpc_function::mpc::{HorizonSolver, QpShape, Target};
use mpc_function::{AppOptions, AppState, Engine, EngineConfig, SolverKind, SolverSettings, serve};
use mpc_protocol::{SolveRequest, Status};
use plant_model::Design;

#[derive(Debug, Parser)]
#[command(name = "mpc-bench", about = "Timing figures of the MPC function")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Which states the requests start from.
    #[arg(long, value_enum, default_value_t = States::Nominal, global = true)]
    states: States,
    /// Override the gap and feasibility tolerances of the engine's solver settings.
    #[arg(long, global = true)]
    tol: Option<f64>,
    /// Override iterative refinement of the engine's solver settings.
    #[arg(long, global = true)]
    refinement: Option<bool>,
    /// Solve every horizon (no LQR continuation of a shorter one with an inactive
    /// terminal constraint), as `mpc-function --solve-every-horizon` and the library's
    /// default `EngineConfig` do. Without it, the engine is configured like the binary.
    #[arg(long, global = true)]
    solve_every_horizon: bool,
    /// QP solver of the engine.
    #[arg(long, global = true, default_value_t = SolverKind::Riccati)]
    solver: SolverKind,
    /// Worker threads of the engine (0: one per core).
    #[arg(long, global = true, default_value_t = 0)]
    threads: usize,
    /// Warm-started chains per request (0: every horizon starts cold).
    #[arg(long, global = true, default_value_t = EngineConfig::DEFAULT_WARM_CHAINS)]
    warm_chains: usize,
    /// The same reference in every request, or a different one in each.
    #[arg(long, value_enum, global = true, default_value_t = Reference::Fixed)]
    reference: Reference,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Reference {
    /// Always 0.52.
    Fixed,
    /// A different reference in every request, in 0.40..0.52.
    Changing,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum States {
    /// Always [0.1, 0, 0].
    Nominal,
    /// [0.1, 0, 0] and states near the state and input constraints, in turn.
    Mixed,
    /// [-0.52, 0, 0], [-0.3, 0.2, 0.05] and [0.4, 0.1, 0.02], in turn.
    Near,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// In-process, HTTP and load figures in one go.
    All {
        /// Requests per sequential measurement.
        #[arg(long, default_value_t = 2000)]
        requests: usize,
        /// Requests per second of the load phase.
        #[arg(long, default_value_t = 200.0)]
        rate: f64,
        /// Length of the load phase in seconds.
        #[arg(long, default_value_t = 60.0)]
        duration_s: f64,
    },
    /// `Engine::solve` of the 17-horizon request, one after another.
    InProcess {
        /// Requests to time.
        #[arg(long, default_value_t = 2000)]
        requests: usize,
    },
    /// Loopback HTTP round trips of the 17-horizon request, one after another.
    Http {
        /// Requests to time.
        #[arg(long, default_value_t = 2000)]
        requests: usize,
        /// Target an external server instead of one started here.
        #[arg(long)]
        url: Option<String>,
    },
    /// Constant-rate load over loopback HTTP; prints latency percentiles and RSS.
    Load {
        /// Requests per second.
        #[arg(long, default_value_t = 200.0)]
        rate: f64,
        /// Length in seconds.
        #[arg(long, default_value_t = 60.0)]
        duration_s: f64,
        /// Target an external server instead of one started here (RSS is then this
        /// process's, unless --server-pid is given).
        #[arg(long)]
        url: Option<String>,
        /// Process whose RSS to report (default: this process, which hosts the server).
        #[arg(long)]
        server_pid: Option<u32>,
    },
    /// Iterations, time and input error against a 1e-9 solve for candidate settings.
    Tolerances,
    /// Spawns the `mpc-function` binary next to this one and times process start to the
    /// first `/health` answer and to the first answered 17-horizon request.
    ColdStart {
        /// Process starts to time.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// The binary (default: `mpc-function` in this executable's directory).
        #[arg(long)]
        binary: Option<PathBuf>,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or(Command::All {
        requests: 2000,
        rate: 200.0,
        duration_s: 60.0,
    });
    let count = match &command {
        Command::All {
            requests,
            rate,
            duration_s,
        } => (*requests + 100).max((rate * duration_s) as usize + 200),
        Command::InProcess { requests } | Command::Http { requests, .. } => requests + 100,
        Command::Load {
            rate, duration_s, ..
        } => (rate * duration_s) as usize + 200,
        Command::Tolerances | Command::ColdStart { .. } => 1,
    };
    let requests = requests(cli.states, cli.reference, count);
    let mut settings = SolverSettings::default();
    if let Some(tol) = cli.tol {
        settings.tol_gap_abs = tol;
        settings.tol_gap_rel = tol;
        settings.tol_feas = tol;
    }
    if let Some(refinement) = cli.refinement {
        settings.iterative_refinement = refinement;
    }
    let derive = !cli.solve_every_horizon;
    let engine = || {
        engine(
            &settings,
            derive,
            cli.solver,
            (cli.threads, cli.warm_chains),
        )
    };
    println!(
        "solver {}, {} worker threads, {} warm chains, {}, states {:?}, reference {:?}",
        cli.solver,
        if cli.threads == 0 {
            "per-core".to_owned()
        } else {
            cli.threads.to_string()
        },
        cli.warm_chains,
        if derive {
            "longer horizons derived where exact"
        } else {
            "every horizon solved"
        },
        cli.states,
        cli.reference
    );
    match command {
        Command::All {
            requests: n,
            rate,
            duration_s,
        } => {
            let engine = engine()?;
            in_process(&engine, &requests, n);
            let runtime = runtime()?;
            runtime.block_on(async {
                let server = start_server(engine).await?;
                http(&server, &requests, n).await?;
                load(&server, &requests, rate, duration_s, None).await
            })?;
        }
        Command::InProcess { requests: n } => in_process(&engine()?, &requests, n),
        Command::Http { requests: n, url } => {
            runtime()?.block_on(async {
                let url = match url {
                    Some(url) => url,
                    None => start_server(engine()?).await?,
                };
                http(&url, &requests, n).await
            })?;
        }
        Command::Load {
            rate,
            duration_s,
            url,
            server_pid,
        } => {
            runtime()?.block_on(async {
                let url = match url {
                    Some(url) => url,
                    None => start_server(engine()?).await?,
                };
                load(&url, &requests, rate, duration_s, server_pid).await
            })?;
        }
        Command::Tolerances => tolerances()?,
        Command::ColdStart { runs, binary } => cold_start(runs, binary, cli.solver, derive)?,
    }
    Ok(())
}

fn engine(
    settings: &SolverSettings,
    derive_from_shorter: bool,
    solver: SolverKind,
    (threads, warm_chains): (usize, usize),
) -> anyhow::Result<Engine> {
    Engine::with_catalog(EngineConfig {
        clarabel: settings.clone(),
        solver,
        threads,
        warm_chains,
        derive_from_shorter,
        ..EngineConfig::default()
    })
    .context("cannot build the engine")
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start tokio")
}

/// States of `--states`: nominal, then near the ball-position, velocity, angle and
/// input limits.
const STATES: [[f64; 3]; 5] = [
    [0.1, 0.0, 0.0],
    [-0.5, 0.8, 0.3],
    [0.45, 1.2, -0.2],
    [0.0, -1.5, 0.7],
    [-0.3, 0.0, -0.75],
];

/// States of `--states near`.
const NEAR: [[f64; 3]; 3] = [[-0.52, 0.0, 0.0], [-0.3, 0.2, 0.05], [0.4, 0.1, 0.02]];

/// `count` requests (cycled by the measurements): the states of `--states` in turn, and
/// with `--reference changing` a reference of its own for each (0.40..0.52 by the golden
/// ratio, so no two are equal).
fn requests(states: States, reference: Reference, count: usize) -> Vec<SolveRequest> {
    let states: &[[f64; 3]] = match states {
        States::Nominal => &STATES[..1],
        States::Mixed => &STATES,
        States::Near => &NEAR,
    };
    let count = match reference {
        Reference::Fixed => states.len(),
        Reference::Changing => count.max(states.len()),
    };
    (0..count)
        .map(|i| {
            let r = match reference {
                Reference::Fixed => 0.52,
                Reference::Changing => 0.52 - 0.12 * ((i as f64 * 0.618_033_988_749_895) % 1.0),
            };
            SolveRequest {
                problem: Some("ball-and-beam".into()),
                state: states[i % states.len()].to_vec(),
                reference: Some(vec![r, 0.0, 0.0]),
                horizons: (6..=22).collect(),
                seq: Some(i as u64),
                ..SolveRequest::default()
            }
        })
        .collect()
}

/// Median, 99th percentile and maximum of durations, in milliseconds.
fn percentiles(times: &mut [Duration]) -> (f64, f64, f64) {
    if times.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    times.sort_unstable();
    let at = |q: f64| {
        let index = ((times.len() as f64 - 1.0) * q).round() as usize;
        times[index].as_secs_f64() * 1e3
    };
    (at(0.5), at(0.99), at(1.0))
}

fn in_process(engine: &Engine, requests: &[SolveRequest], n: usize) {
    // Warm-up: builds one solver per (problem, N) and worker.
    for request in requests.iter().cycle().take(100) {
        let _ = engine.solve(request);
    }
    let mut times = Vec::with_capacity(n);
    let mut counts = [0usize; 4];
    let cpu_start = cpu_seconds();
    let mut solve_us = 0u64;
    for request in requests.iter().cycle().take(n) {
        let start = Instant::now();
        let response = engine.solve(request);
        times.push(start.elapsed());
        if let Ok(response) = response {
            for r in &response.results {
                counts[r.status as usize] += 1;
                solve_us += r.solve_time_us;
            }
        }
    }
    let cpu_ms = cpu_start
        .zip(cpu_seconds())
        .map(|(a, b)| (b - a) * 1e3 / n as f64);
    let min = times.iter().min().copied().unwrap_or_default();
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "in-process 17-horizon request ({n} requests, {} worker threads, {} cores): median {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms, min {:.3} ms",
        engine.threads(),
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        min.as_secs_f64() * 1e3
    );
    if let Some(cpu_ms) = cpu_ms {
        println!("  CPU time per request (all threads): {cpu_ms:.3} ms");
        println!("  {}", lambda_cost(cpu_ms));
    }
    println!(
        "  sum of the 17 solve times per request: {:.3} ms",
        solve_us as f64 / 1e3 / n as f64
    );
    println!(
        "  statuses: optimal {}, infeasible {}, skipped {}, failed {}",
        counts[Status::Optimal as usize],
        counts[Status::Infeasible as usize],
        counts[Status::Skipped as usize],
        counts[Status::Failed as usize]
    );
}

/// AWS Lambda's price per GB-second (x86, us-east-1, first tier) and per request.
const LAMBDA_USD_PER_GB_S: f64 = 0.000_016_666_7;
const LAMBDA_USD_PER_REQUEST: f64 = 0.20 / 1e6;
/// Memory size assumed: 1769 MB, the smallest with one full vCPU, so that a request's
/// billed duration is its CPU time (horizons solved one after another on that vCPU).
const LAMBDA_MEMORY_MB: f64 = 1769.0;

/// The Lambda cost of requests that take `cpu_ms` of CPU each: billed duration is the CPU
/// time rounded up to whole milliseconds on a 1769 MB function (one vCPU), at the x86
/// us-east-1 price, per million requests and per controller-hour at 20 Hz (72 000
/// requests). Network and cold starts are not included.
fn lambda_cost(cpu_ms: f64) -> String {
    let billed_ms = cpu_ms.ceil().max(1.0);
    let per_request =
        billed_ms / 1e3 * LAMBDA_MEMORY_MB / 1024.0 * LAMBDA_USD_PER_GB_S + LAMBDA_USD_PER_REQUEST;
    format!(
        "AWS Lambda (x86 us-east-1, ${LAMBDA_USD_PER_GB_S}/GB-s + $0.20/1M requests, {LAMBDA_MEMORY_MB} MB = 1 vCPU, billed = CPU time rounded up to {billed_ms} ms): ${:.2} per million requests, ${:.4} per controller-hour at 20 Hz",
        per_request * 1e6,
        per_request * 72_000.0
    )
}

/// Process start to first `/health` answer and to the first answered 17-horizon request
/// of the `mpc-function` binary, `runs` times; medians and maxima.
fn cold_start(
    runs: usize,
    binary: Option<PathBuf>,
    solver: SolverKind,
    derive: bool,
) -> anyhow::Result<()> {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::net::TcpStream;
    use std::process::{Command as Process, Stdio};

    let binary = match binary {
        Some(b) => b,
        None => std::env::current_exe()?
            .parent()
            .context("no executable directory")?
            .join("mpc-function"),
    };
    let size = std::fs::metadata(&binary)
        .with_context(|| {
            format!(
                "{} (build it with cargo build --release -p mpc-function)",
                binary.display()
            )
        })?
        .len();
    let body = serde_json::to_string(&requests(States::Nominal, Reference::Fixed, 1)[0])?;
    let post = format!(
        "POST /v1/solve HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let exchange = |addr: &str, request: &str| -> anyhow::Result<String> {
        let mut stream = TcpStream::connect(addr)?;
        stream.write_all(request.as_bytes())?;
        let mut answer = String::new();
        stream.read_to_string(&mut answer)?;
        Ok(answer)
    };
    let (mut health, mut first) = (Vec::new(), Vec::new());
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let mut args = vec![
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--solver",
            solver.name(),
        ];
        if !derive {
            args.push("--solve-every-horizon");
        }
        let mut child = Process::new(&binary)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("cannot start {}", binary.display()))?;
        let stdout = child.stdout.take().context("no stdout")?;
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line)?;
        let addr = line
            .trim()
            .rsplit("http://")
            .next()
            .context("no listening line")?
            .to_owned();
        let answer = exchange(
            &addr,
            "GET /health HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n",
        );
        health.push(start.elapsed());
        let solved = exchange(&addr, &post);
        first.push(start.elapsed());
        let _ = child.kill();
        let _ = child.wait();
        if !answer?.starts_with("HTTP/1.1 200") || !solved?.starts_with("HTTP/1.1 200") {
            bail!("the function did not answer 200");
        }
    }
    let (h50, _, hmax) = percentiles(&mut health);
    let (f50, _, fmax) = percentiles(&mut first);
    println!(
        "cold start of {} ({:.1} MB, {} runs): process start to first /health answer median {h50:.1} ms (max {hmax:.1}), to first answered 17-horizon request median {f50:.1} ms (max {fmax:.1})",
        binary.display(),
        size as f64 / 1e6,
        runs.max(1)
    );
    Ok(())
}

/// Starts the server on 127.0.0.1:0 in this process; returns its URL.
async fn start_server(engine: Engine) -> anyhow::Result<String> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let state = AppState::new(
        engine,
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    );
    tokio::spawn(serve(
        listener,
        state,
        std::future::pending(),
        Duration::from_secs(1),
    ));
    Ok(url)
}

fn client(url: &str) -> anyhow::Result<Client> {
    Client::new(ClientConfig {
        timeout: Duration::from_secs(5),
        ..ClientConfig::new(url)
    })
    .context("cannot build the client")
}

async fn http(url: &str, requests: &[SolveRequest], n: usize) -> anyhow::Result<()> {
    let client = client(url)?;
    for request in requests.iter().cycle().take(100) {
        client.solve(request).await.context("warm-up request")?;
    }
    let mut times = Vec::with_capacity(n);
    for request in requests.iter().cycle().take(n) {
        let start = Instant::now();
        client.solve(request).await.context("request")?;
        times.push(start.elapsed());
    }
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "loopback HTTP round trip ({n} sequential requests): median {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms"
    );
    Ok(())
}

/// User plus system CPU time of this process so far, in seconds (`/proc/self/stat`).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may contain spaces) in parentheses.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // Linux reports clock ticks of 1/100 s (USER_HZ) on every common configuration.
    Some((utime + stime) / 100.0)
}

/// Resident set size in KiB of a process (`/proc/<pid>/status`, `VmRSS`).
fn rss_kib(pid: Option<u32>) -> Option<u64> {
    let path = match pid {
        Some(pid) => PathBuf::from(format!("/proc/{pid}/status")),
        None => PathBuf::from("/proc/self/status"),
    };
    let status = std::fs::read_to_string(path).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn format_rss(kib: Option<u64>) -> String {
    kib.map_or_else(
        || "unavailable".to_owned(),
        |k| format!("{:.1} MiB", k as f64 / 1024.0),
    )
}

async fn load(
    url: &str,
    requests: &[SolveRequest],
    rate: f64,
    duration_s: f64,
    server_pid: Option<u32>,
) -> anyhow::Result<()> {
    if !(rate.is_finite() && rate > 0.0 && duration_s.is_finite() && duration_s > 0.0) {
        bail!("--rate and --duration-s must be positive");
    }
    let client = client(url)?;
    for request in requests.iter().cycle().take(200) {
        client.solve(request).await.context("warm-up request")?;
    }
    let total = (rate * duration_s).round() as usize;
    let period = Duration::from_secs_f64(1.0 / rate);
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Duration, bool)>();
    // Collected as they come into storage allocated up front, so that the RSS readings
    // show the server's memory, not this benchmark's growing list of latencies.
    // (Filled with zeros, not just reserved: reserved pages count only once touched.)
    let mut times = vec![Duration::ZERO; total];
    let collector = tokio::spawn(async move {
        let mut count = 0usize;
        let mut errors = 0usize;
        while let Some((latency, ok)) = rx.recv().await {
            if let Some(slot) = times.get_mut(count) {
                *slot = latency;
            }
            count += 1;
            if !ok {
                errors += 1;
            }
        }
        times.truncate(count);
        (times, errors)
    });
    let mut rss = vec![rss_kib(server_pid)];
    let t0 = tokio::time::Instant::now();
    let mut max_lag = Duration::ZERO;
    for (i, request) in requests.iter().cycle().take(total).enumerate() {
        let scheduled = t0 + period.mul_f64(i as f64);
        tokio::time::sleep_until(scheduled).await;
        // Timed from the actual send: tokio's timer wakes up to a millisecond late, which
        // is the generator's lag, not the server's latency. Sending never waits for
        // responses (open loop), so slow responses still cannot hold requests back.
        let sent = tokio::time::Instant::now();
        max_lag = max_lag.max(sent - scheduled);
        if i > 0 && i % (total / 4).max(1) == 0 {
            rss.push(rss_kib(server_pid));
        }
        let client = client.clone();
        let request = request.clone();
        let tx = tx.clone();
        tokio::spawn(async move {
            let result = client.solve(&request).await;
            let _ = tx.send((sent.elapsed(), result.is_ok()));
        });
    }
    drop(tx);
    let (mut times, errors) = collector.await.context("collector")?;
    let elapsed = t0.elapsed().as_secs_f64();
    rss.push(rss_kib(server_pid));
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "load {rate} req/s for {duration_s} s ({} requests in {elapsed:.1} s, {errors} errors): p50 {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms (largest send lag {:.3} ms)",
        times.len(),
        max_lag.as_secs_f64() * 1e3
    );
    let readings: Vec<String> = rss.into_iter().map(format_rss).collect();
    println!(
        "  RSS{} at 0, 25, 50, 75, 100 % of the run: {}",
        server_pid.map_or_else(String::new, |p| format!(" of pid {p}")),
        readings.join(", ")
    );
    Ok(())
}

/// One candidate of the tolerance sweep.
struct Candidate {
    name: &'static str,
    settings: SolverSettings,
}

fn tolerances() -> anyhow::Result<()> {
    let base = SolverSettings::default();
    let candidates = [
        Candidate {
            name: "Clarabel's defaults (gap 1e-8 abs and rel, refinement)",
            settings: SolverSettings {
                tol_gap_abs: 1e-8,
                tol_gap_rel: 1e-8,
                tol_feas: 1e-8,
                iterative_refinement: true,
                ..base.clone()
            },
        },
        Candidate {
            name: "gap 1e-7 rel 1e-7, no refinement",
            settings: SolverSettings {
                tol_gap_rel: 1e-7,
                ..base.clone()
            },
        },
        Candidate {
            name: "default (gap 1e-7 abs, 1e-10 rel, no refinement)",
            settings: base.clone(),
        },
        Candidate {
            name: "default with refinement",
            settings: SolverSettings {
                iterative_refinement: true,
                ..base.clone()
            },
        },
        Candidate {
            name: "default without equilibration",
            settings: SolverSettings {
                equilibrate: false,
                ..base.clone()
            },
        },
        Candidate {
            name: "default with gap and feasibility 1e-6",
            settings: SolverSettings {
                tol_gap_abs: 1e-6,
                tol_feas: 1e-6,
                ..base.clone()
            },
        },
        Candidate {
            name: "default with gap and feasibility 1e-8",
            settings: SolverSettings {
                tol_gap_abs: 1e-8,
                tol_feas: 1e-8,
                ..base
            },
        },
    ];
    for name in ["ball-and-beam", "paper-example"] {
        let spec = plant_model::catalog::get(name).context("catalog")?;
        let design = Design::new(spec).context("design")?;
        let cases = tolerance_cases(&design);
        let horizons: Vec<usize> = (1..=25).collect();
        println!(
            "{name}: {} (state, reference) pairs x {} horizons, against SolverSettings::tight()",
            cases.len(),
            horizons.len()
        );
        let tight = SolverSettings::tight();
        let mut reference = Vec::new();
        for &n in &horizons {
            for (x0, shape, target) in &cases {
                let mut solver = HorizonSolver::new(shape, n, &tight)?;
                reference.push(solver.solve(shape, x0, target));
            }
        }
        for candidate in &candidates {
            let mut iterations = 0u64;
            let mut solves = 0u64;
            let (mut max_u0, mut max_plan) = (0.0f64, 0.0f64);
            let mut mismatches = 0usize;
            let mut elapsed = Duration::ZERO;
            let mut k = 0;
            for &n in &horizons {
                for (x0, shape, target) in &cases {
                    let mut solver = HorizonSolver::new(shape, n, &candidate.settings)?;
                    let start = Instant::now();
                    let out = solver.solve(shape, x0, target);
                    elapsed += start.elapsed();
                    let tight = &reference[k];
                    k += 1;
                    iterations += u64::from(out.iterations);
                    solves += 1;
                    if out.status != tight.status {
                        mismatches += 1;
                        continue;
                    }
                    if let (Some(a), Some(b)) = (&out.inputs, &tight.inputs) {
                        max_u0 = max_u0.max((a[0][0] - b[0][0]).abs());
                        for (ra, rb) in a.iter().zip(b) {
                            for (ua, ub) in ra.iter().zip(rb) {
                                max_plan = max_plan.max((ua - ub).abs());
                            }
                        }
                    }
                }
            }
            println!(
                "  {:<55} iterations {:>5.2}, solve {:>6.1} us, max |u0 - tight| {:.1e}, max |u - tight| {:.1e}, status mismatches {}",
                candidate.name,
                iterations as f64 / solves as f64,
                elapsed.as_secs_f64() * 1e6 / solves as f64,
                max_u0,
                max_plan,
                mismatches
            );
        }
    }
    Ok(())
}

/// States a controller meets: a closed loop of the tight MPC (N = 12) through reference
/// steps, each state with the shape and target of its reference.
fn tolerance_cases(design: &Design) -> Vec<(Vec<f64>, QpShape, Target)> {
    let n = design.spec.states();
    let (references, start): (&[(f64, usize)], Vec<f64>) = if n == 3 {
        (&[(0.52, 60), (-0.52, 70), (0.0, 40)], vec![0.0; 3])
    } else {
        (&[(0.0, 60)], vec![3.0, 0.15])
    };
    let tight = SolverSettings::tight();
    let mut cases = Vec::new();
    let mut x = start;
    for &(r, steps) in references {
        let Ok(eq) = design.equilibrium_for_first_state(r) else {
            continue;
        };
        let shape = QpShape::for_reference(design, &eq);
        let target = shape.target(&eq);
        let Ok(mut mpc) = HorizonSolver::new(&shape, 12, &tight) else {
            continue;
        };
        for step in 0..steps {
            let out = mpc.solve(&shape, &x, &target);
            if step % 2 == 0 {
                cases.push((x.clone(), shape.clone(), target.clone()));
            }
            let u = out
                .inputs
                .map_or_else(|| vec![0.0; design.spec.inputs()], |u| u[0].to_vec());
            let next = &design.spec.a * nalgebra::DVector::from_column_slice(&x)
                + &design.spec.b * nalgebra::DVector::from_column_slice(&u);
            x = next.iter().copied().collect();
        }
    }
    cases
}
