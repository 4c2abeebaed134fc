//! `mpc-bench`: the MPC function's figures on this machine.
//!
//! ```text
//! cargo run --release -p mpc-bench                # all of the below
//! cargo run --release -p mpc-bench -- in-process   # 17-horizon request
//! cargo run --release -p mpc-bench -- http         # loopback round trip
//! cargo run --release -p mpc-bench -- load --rate 200 --duration-s 60
//! cargo run --release -p mpc-bench -- tolerances   # settings sweep
//! cargo run --release -p mpc-bench -- cold-start   # process start to answer
//! cargo run --release -p mpc-bench -- costly       # normal requests while costly specs design
//! ```
//!
//! The request ([`workload`]): `ball-and-beam`, horizons 6..22 (17 QPs), reference 0.52,
//! from the state [0.1, 0, 0] (`--problem ball-and-beam-nonlinear`: the nonlinear MPC,
//! references 0.45 or 0.33..0.45); `--states mixed` cycles through states near the
//! constraints as well, `--states near` through [-0.52, 0, 0], [-0.3, 0.2, 0.05] and
//! [0.4, 0.1, 0.02] only; `--reference changing` gives every request its own reference
//! (0.40..0.52, never the same twice in a run). `--solver` and `--threads` configure the
//! engine as the `mpc-function` flags of the same names do. One module per job:
//! [`in_process`] (which also prints the CPU time per request and what it costs on AWS
//! Lambda, see [`lambda`]), [`http`] and [`load`] (they start the server in this process
//! on 127.0.0.1:0, or use `--url`; the load mode sends at a constant rate whatever the
//! latency, open loop, so slow responses cannot hold back later requests, and times
//! each request from its send), [`costly`] (normal requests while six costly inline
//! specs are designed), [`tolerances`] and [`cold_start`].

mod cold_start;
mod costly;
mod http;
mod in_process;
mod lambda;
mod load;
mod tolerances;
mod workload;

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mpc_function::{Engine, EngineConfig, SolverKind, SolverSettings};
use workload::{Reference, States};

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
    /// Warm-started chains per request (0: every horizon starts cold). Default: the
    /// binary's, 2, or 1 with one worker thread.
    #[arg(long, global = true)]
    warm_chains: Option<usize>,
    /// The same reference in every request, or a different one in each.
    #[arg(long, value_enum, global = true, default_value_t = Reference::Fixed)]
    reference: Reference,
    /// The catalog problem of every request: `ball-and-beam` (the linear MPC), or
    /// `ball-and-beam-nonlinear` (the SQP; references 0.33..0.45 instead of 0.40..0.52).
    #[arg(long, global = true, default_value = workload::PROBLEM)]
    problem: String,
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
    /// Normal requests over loopback HTTP while six costly inline specs are designed;
    /// then the CPU time one second after the last costly answer.
    Costly {
        /// Normal requests per second.
        #[arg(long, default_value_t = 40.0)]
        rate: f64,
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
        Command::Costly { .. } => 100,
        Command::Tolerances | Command::ColdStart { .. } => 1,
    };
    let requests = workload::requests(&cli.problem, cli.states, cli.reference, count);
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
    let warm_chains = cli
        .warm_chains
        .unwrap_or_else(|| EngineConfig::binary_warm_chains(cli.threads));
    let engine = || engine(&settings, derive, cli.solver, (cli.threads, warm_chains));
    println!(
        "problem {}, solver {}, {} worker threads, {} warm chains, {}, states {:?}, reference {:?}",
        cli.problem,
        cli.solver,
        if cli.threads == 0 {
            "per-core".to_owned()
        } else {
            cli.threads.to_string()
        },
        warm_chains,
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
            in_process::run(&engine, &requests, n)?;
            let runtime = runtime()?;
            runtime.block_on(async {
                let server = http::start_server(engine).await?;
                http::run(&server, &requests, n).await?;
                load::run(&server, &requests, rate, duration_s, None).await
            })?;
        }
        Command::InProcess { requests: n } => in_process::run(&engine()?, &requests, n)?,
        Command::Http { requests: n, url } => {
            runtime()?.block_on(async {
                let url = match url {
                    Some(url) => url,
                    None => http::start_server(engine()?).await?,
                };
                http::run(&url, &requests, n).await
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
                    None => http::start_server(engine()?).await?,
                };
                load::run(&url, &requests, rate, duration_s, server_pid).await
            })?;
        }
        Command::Costly { rate } => {
            runtime()?.block_on(async {
                let url = http::start_server(engine()?).await?;
                costly::run(&url, &requests, rate).await
            })?;
        }
        Command::Tolerances => tolerances::run()?,
        Command::ColdStart { runs, binary } => cold_start::run(runs, binary, cli.solver, derive)?,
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
