//! The `harness` command line. Every failure is one line on stderr: exit code 2 for
//! bad input (arguments, unknown names, bad files, a count beyond its cap), 1 when
//! running failed (an endpoint unreachable, a file that cannot be written).
//!
//! Counts a user gives are capped before anything is allocated or run, each cap named
//! in `--help`: `sweep --seeds` at most [`MAX_SEEDS`], `--param` at most
//! [`harness::sweep::MAX_PARAM_VALUES`] values, a sweep at most
//! [`harness::sweep::MAX_RUNS`] runs (seeds times values), `probe --count` at most
//! [`MAX_PROBES`].
//!
//! When the reader of stdout goes away (`harness design x | head -c 1`), the command
//! stops quietly with exit code 0: whatever it writes to files is written before its
//! first line on stdout, and a reader that stopped reading wanted no more. Messages on
//! stderr are dropped the same way when stderr is closed.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use harness::backend::{Backend, Http, InProcess};
use harness::progress::Progress;
use harness::results::Outcome;
use harness::scenario::Scenario;
use harness::sim::{Prepared, Problems, RunOptions};
use harness::sweep::MAX_SEEDS;

/// The most probes `harness probe --count` takes: at the default 50 ms apart, 14 hours
/// of them.
const MAX_PROBES: u64 = 1_000_000;

#[derive(Debug, Parser)]
#[command(
    name = "harness",
    version,
    about = "Evaluate the cloud-assisted controller on a simulated clock",
    long_about = "Evaluate the cloud-assisted controller (local LQR assisted by a cloud MPC) on a simulated \
                  clock: the true plant, the same controller core as the FMU and the same MPC handler as the \
                  HTTP function, with latency and fault models. `harness paper --out DIR` reproduces the paper."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where the MPC runs.
#[derive(Debug, Args, Clone)]
struct Endpoints {
    /// A running MPC function (e.g. http://127.0.0.1:8080) for the cloud node instead of
    /// the in-process one; the simulated latency is added to its measured round trips.
    #[arg(long, value_name = "URL")]
    function_url: Option<String>,
    /// A running MPC function for the edge node (default: in process).
    #[arg(long, value_name = "URL")]
    edge_url: Option<String>,
    /// API key sent to the endpoints as a bearer token.
    #[arg(long, env = "MPC_API_KEY", hide_env_values = true, value_name = "KEY")]
    api_key: Option<String>,
    /// Pace the loop on the wall clock (hardware in the loop).
    #[arg(long)]
    realtime: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Reproduce the paper's evaluation: Table I, Fig. 5-7, the section IV.E example and report.html.
    Paper {
        /// Output directory (created).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Seed of every random draw.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[command(flatten)]
        endpoints: Endpoints,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// Run one scenario (a built-in name or a TOML file).
    Run {
        /// Built-in name (see `harness scenarios`) or scenario file.
        scenario: String,
        /// Output directory (created).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Seed (default: the scenario's `seed`, else 1).
        #[arg(long)]
        seed: Option<u64>,
        #[command(flatten)]
        endpoints: Endpoints,
    },
    /// Run a scenario over many seeds and parameter values in parallel.
    Sweep {
        /// Built-in name or scenario file.
        scenario: String,
        /// Output directory (created).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Number of seeds, 1 to 10000; with --param, seeds times values is at most
        /// 100000 runs.
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=MAX_SEEDS))]
        seeds: u64,
        /// First seed (the seeds are first_seed, first_seed + 1, ...).
        #[arg(long, default_value_t = 1)]
        first_seed: u64,
        /// A scenario field and its values: PATH=V1,V2,... or PATH=start:end:step
        /// (e.g. cloud.latency.offset_ms=0,10,14,20; split on ';' if present); at most
        /// 1000 values.
        #[arg(long, value_name = "PATH=VALUES")]
        param: Option<String>,
        #[command(flatten)]
        endpoints: Endpoints,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Print the control design (A, B, K, P, terminal set) of a problem.
    Design {
        /// A catalog name or a JSON/TOML spec file.
        problem: String,
        /// Print the design as a JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Record round trips of a deployed function into a trace CSV (for the `trace` latency model).
    Probe {
        /// Base URL of the function.
        url: String,
        /// Output CSV.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Number of probes, 1 to 1000000.
        #[arg(long, default_value_t = 200, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=MAX_PROBES))]
        count: usize,
        /// Time between probes, ms.
        #[arg(long, default_value_t = 50.0)]
        interval_ms: f64,
        /// Per-probe timeout, ms.
        #[arg(long, default_value_t = 2000.0)]
        timeout_ms: f64,
        /// Problem to solve.
        #[arg(long, default_value = "ball-and-beam")]
        problem: String,
        /// Horizons per probe.
        #[arg(long, default_value = "6")]
        horizons: String,
        /// State sent (comma separated; default: the origin of the problem).
        #[arg(long)]
        state: Option<String>,
        /// API key sent as a bearer token.
        #[arg(long, env = "MPC_API_KEY", hide_env_values = true)]
        api_key: Option<String>,
    },
    /// List the built-in scenarios, or print one as TOML.
    Scenarios {
        /// Print this scenario's file.
        name: Option<String>,
    },
}

/// Writes to stdout; [`StdoutClosed`] when its reader has gone.
macro_rules! out {
    ($($arg:tt)*) => {
        write_stdout(&format!($($arg)*))
    };
}

/// [`out!`] with a newline.
macro_rules! outln {
    ($($arg:tt)*) => {
        write_stdout(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// A line on stderr, dropped when stderr is closed (`eprintln!` would panic).
macro_rules! note {
    ($($arg:tt)*) => {
        write_stderr(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// Stdout's reader has gone (a broken pipe): the command stops, quietly and with
/// success (module docs).
#[derive(Debug, thiserror::Error)]
#[error("stdout was closed by its reader")]
struct StdoutClosed;

fn write_stdout(text: &str) -> anyhow::Result<()> {
    let mut stdout = std::io::stdout().lock();
    match stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
    {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(StdoutClosed.into()),
        Err(e) => Err(anyhow::Error::new(e).context("writing to stdout")),
    }
}

fn write_stderr(text: &str) {
    let mut stderr = std::io::stderr().lock();
    // Nowhere left to report a failure to write the report of one.
    let _ = stderr
        .write_all(text.as_bytes())
        .and_then(|()| stderr.flush());
}

/// Bad input: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Usage(String);

fn usage(e: impl std::fmt::Display) -> anyhow::Error {
    Usage(e.to_string()).into()
}

/// A client for a deployed function that answers `/health`: a bad URL is bad input
/// (exit 2), an endpoint that is down fails at once (exit 1) instead of turning every
/// invocation into a lost one.
fn connect(url: &str, api_key: Option<String>) -> anyhow::Result<Http> {
    let http = Http::new(url, api_key).map_err(usage)?;
    http.block_on(http.client().health())
        .with_context(|| format!("{url} does not answer /health"))?;
    Ok(http)
}

struct Setup {
    problems: Problems,
    cloud: Arc<dyn Backend>,
    edge: Arc<dyn Backend>,
}

fn setup(endpoints: &Endpoints) -> anyhow::Result<Setup> {
    let engine = mpc_function::Engine::with_catalog(mpc_function::EngineConfig::default())
        .context("starting the in-process MPC function")?;
    let local: Arc<dyn Backend> = Arc::new(InProcess::new(engine.clone()));
    let http = |url: &String| -> anyhow::Result<Arc<dyn Backend>> {
        Ok(Arc::new(connect(url, endpoints.api_key.clone())?))
    };
    let cloud = endpoints
        .function_url
        .as_ref()
        .map_or(Ok(Arc::clone(&local)), http)?;
    let edge = endpoints
        .edge_url
        .as_ref()
        .map_or(Ok(Arc::clone(&local)), http)?;
    Ok(Setup {
        problems: Problems::new(engine),
        cloud,
        edge,
    })
}

/// A scenario whose problem or plant does not fit is bad input (exit 2); a controller
/// failure while running is not.
fn bad_scenario_is_usage(e: anyhow::Error) -> anyhow::Error {
    let bad_input = e
        .chain()
        .filter_map(|c| c.downcast_ref::<harness::sim::SimError>())
        .any(harness::sim::SimError::is_bad_input);
    if bad_input {
        usage(format!("{e:#}"))
    } else {
        e
    }
}

fn resolve_scenario(name: &str) -> anyhow::Result<Scenario> {
    Scenario::resolve(name).map_err(usage)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Design { problem, json } => {
            let design = harness::design_doc::load_design(&problem).map_err(usage)?;
            if json {
                let doc = harness::design_doc::design_json(&design).map_err(usage)?;
                outln!(
                    "{}",
                    serde_json::to_string(&doc).context("encoding the design")?
                )?;
            } else {
                out!(
                    "{}",
                    harness::design_doc::design_text(&design).map_err(usage)?
                )?;
            }
            Ok(())
        }
        Command::Paper {
            out,
            seed,
            endpoints,
            quiet,
        } => {
            let start = Instant::now();
            let s = setup(&endpoints)?;
            let options = RunOptions {
                seed,
                realtime: endpoints.realtime,
                cloud: s.cloud,
                edge: s.edge,
            };
            let progress = Progress::new(harness::paper::steps(), "paper", quiet);
            let result = harness::paper::compute(&s.problems, &options, &progress)?;
            let files = harness::files::write_paper(&result, &out)?;
            progress.finish();
            if !quiet {
                note!(
                    "harness: wrote {} files to {} in {:.1} s (simulation {:.1} s); open {}",
                    files.len(),
                    out.display(),
                    start.elapsed().as_secs_f64(),
                    result.elapsed_s,
                    out.join("report.html").display()
                );
            }
            out!(
                "{}",
                std::fs::read_to_string(out.join("table1.csv")).unwrap_or_default()
            )?;
            Ok(())
        }
        Command::Run {
            scenario,
            out,
            seed,
            endpoints,
        } => {
            let scenario = resolve_scenario(&scenario)?;
            let s = setup(&endpoints)?;
            let options = RunOptions {
                seed: seed.or(scenario.file.seed).unwrap_or(1),
                realtime: endpoints.realtime,
                cloud: s.cloud,
                edge: s.edge,
            };
            let prepared = Prepared::new(&scenario, &s.problems)
                .map_err(|e| bad_scenario_is_usage(e.into()))?;
            let outcome = match Outcome::run(Arc::new(prepared), &options) {
                Ok(outcome) => outcome,
                Err(e) => {
                    // A run that stopped part-way: what it simulated is written all the same.
                    if let harness::sim::SimError::Stopped { partial, .. } = &e {
                        let partial = Outcome::of((**partial).clone());
                        harness::files::write_run(&partial, &out)?;
                        let written = format!(
                            "; wrote its {} samples before the failure to {}",
                            partial.run.rows.len(),
                            out.display()
                        );
                        let message = format!("{e}{written}");
                        return Err(if e.is_bad_input() {
                            usage(message)
                        } else {
                            anyhow::anyhow!(message)
                        });
                    }
                    return Err(bad_scenario_is_usage(e.into()));
                }
            };
            harness::files::write_run(&outcome, &out)?;
            if let Some(w) = outcome.endpoint_warning() {
                note!("{w}");
            }
            let m = &outcome.metrics;
            outln!("{}", harness::output::TABLE1_HEADER)?;
            outln!("{}", harness::output::table1_line(m))?;
            note!(
                "harness: {}: plant: {}",
                m.scenario,
                outcome.run.prepared.plant_source().describe()
            );
            note!(
                "harness: {}; wrote {}",
                harness::results::summary_line(m),
                out.display()
            );
            Ok(())
        }
        Command::Sweep {
            scenario,
            out,
            seeds,
            first_seed,
            param,
            endpoints,
            quiet,
        } => {
            let scenario = resolve_scenario(&scenario)?;
            let param = param
                .as_deref()
                .map(harness::sweep::parse_param)
                .transpose()
                .map_err(usage)?;
            // Capped before anything is allocated: seeds by clap, values by parse_param,
            // their product here.
            let values = param.as_ref().map_or(1, |p| p.values.len());
            let runs = harness::sweep::runs(seeds, values).map_err(usage)?;
            if first_seed.checked_add(seeds - 1).is_none() {
                return Err(usage(format!(
                    "--first-seed {first_seed} with --seeds {seeds}: the last seed would exceed {}",
                    u64::MAX
                )));
            }
            let seed_list: Vec<u64> = (0..seeds).map(|i| first_seed + i).collect();
            // Check every override before the long run starts (sweep::run checks
            // every variant's problem before its first run).
            if let Some(p) = &param {
                for v in &p.values {
                    scenario
                        .with_override(&p.path, v.clone())
                        .map_err(|e| usage(format!("--param {}: {e}", p.path)))?;
                }
            }
            let s = setup(&endpoints)?;
            let base = RunOptions {
                seed: first_seed,
                realtime: endpoints.realtime,
                cloud: s.cloud,
                edge: s.edge,
            };
            let progress = Progress::new(runs, "sweep", quiet);
            let result = harness::sweep::run(
                &scenario,
                param.as_ref(),
                &seed_list,
                &s.problems,
                &base,
                &progress,
            )
            .map_err(bad_scenario_is_usage)?;
            progress.finish();
            result.write(&out)?;
            for f in &result.failed {
                note!(
                    "harness: sweep: {}={} seed {} failed: {}",
                    result.parameter,
                    f.value,
                    f.seed,
                    f.message
                );
            }
            out!("{}", result.summary_csv())?;
            if !quiet {
                note!(
                    "harness: {runs} runs in {:.1} s; wrote sweep.csv, sweep_summary.csv, sweep.svg/png to {}",
                    result.elapsed_s,
                    out.display()
                );
            }
            Ok(())
        }
        Command::Probe {
            url,
            out,
            count,
            interval_ms,
            timeout_ms,
            problem,
            horizons,
            state,
            api_key,
        } => {
            let horizons = controller_fmu::core::parse_horizons(&horizons).map_err(usage)?;
            for (name, v) in [("--interval-ms", interval_ms), ("--timeout-ms", timeout_ms)] {
                if !(v.is_finite() && (0.0..=3.6e6).contains(&v)) {
                    return Err(usage(format!(
                        "{name} must be between 0 and 3600000, got {v}"
                    )));
                }
            }
            let state: Vec<f64> = match state {
                Some(s) => s
                    .split(',')
                    .map(|p| p.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| {
                        usage(format!("--state {s:?}: expected comma-separated numbers"))
                    })?,
                None => {
                    let spec = plant_model::catalog::resolve(&problem).map_err(|e| {
                        usage(format!(
                            "{e}; give --state for a problem that is not in the catalog"
                        ))
                    })?;
                    vec![0.0; spec.states()]
                }
            };
            let http = connect(&url, api_key)?;
            let options = harness::probe::ProbeOptions {
                count,
                interval: Duration::from_secs_f64(interval_ms / 1000.0),
                timeout: Duration::from_secs_f64(timeout_ms.max(1.0) / 1000.0),
                request: mpc_protocol::SolveRequest {
                    problem: Some(problem),
                    state,
                    horizons,
                    ..Default::default()
                },
            };
            let progress = Progress::new(count as u64, "probe", false);
            let result =
                harness::probe::probe(&http, &options, |i| progress.step(&format!("probe {i}")));
            progress.finish();
            std::fs::write(&out, &result.csv)
                .with_context(|| format!("writing {}", out.display()))?;
            outln!("{}", result.summary())?;
            Ok(())
        }
        Command::Scenarios { name } => {
            match name {
                None => {
                    // One column of names as wide as the longest, then the descriptions.
                    let names = harness::scenario::builtin_names();
                    let width = names.iter().map(|n| n.chars().count()).max().unwrap_or(0);
                    for n in names {
                        let s = Scenario::builtin(n).context("built-in scenario")?;
                        outln!("{n:width$}  {}", s.file.description)?;
                    }
                }
                Some(n) => {
                    let text = harness::scenario::builtin_text(&n).ok_or_else(|| {
                        usage(format!(
                            "unknown scenario {n:?}: built-ins are {}",
                            harness::scenario::builtin_names().join(", ")
                        ))
                    })?;
                    out!("{text}")?;
                }
            }
            Ok(())
        }
    }
}

/// One line: the error chain joined by ": ", with any newline inside flattened.
fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace(['\n', '\r'], " ")
}

/// Help and version go to stdout with success; any other parse error is one line
/// (clap's message up to its first blank line, joined) and exit code 2.
fn usage_error(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = e.print();
            ExitCode::SUCCESS
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            note!("error: a subcommand is required; see `harness --help`");
            ExitCode::from(2)
        }
        _ => {
            let rendered = e.render().to_string();
            let summary: Vec<&str> = rendered
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            note!("{}", summary.join(" "));
            ExitCode::from(2)
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(&e),
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<StdoutClosed>().is_some() => ExitCode::SUCCESS,
        Err(e) => {
            note!("error: {}", one_line(&e));
            if e.downcast_ref::<Usage>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
