//! The harness: the cloud-assisted controller evaluated on a simulated clock, with the
//! true plant, the same controller core as the FMU and the very same
//! [`Engine::solve`](mpc_function::Engine::solve) handler as the HTTP function.
//!
//! ```
//! use std::sync::Arc;
//!
//! use harness::backend::{Backend, InProcess};
//! use harness::scenario::Scenario;
//! use harness::sim::{self, Problems, RunOptions};
//!
//! let engine = mpc_function::Engine::with_catalog(Default::default())?;
//! let function: Arc<dyn Backend> = Arc::new(InProcess::new(engine.clone()));
//! // The paper's Fig. 5-IV blue scenario, cut to its first second.
//! let scenario = Scenario::builtin("assisted-badnet-b")
//!     .unwrap()
//!     .with_override("duration_s", toml::Value::Float(1.0))?;
//! let options = RunOptions { seed: 1, realtime: false, cloud: Arc::clone(&function), edge: function };
//! let run = sim::run(&scenario, &Problems::new(engine), &options)?;
//! assert_eq!(run.rows.len(), 21); // 0 to 1 s at 20 Hz
//! let metrics = harness::metrics::compute(&run);
//! assert!(metrics.max_abs_x1 <= 0.55);
//! println!("{}", harness::output::table1_line(&metrics));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # The pieces
//!
//! * [`scenario`]: the TOML scenario files and the built-in ones (the paper's eight,
//!   [`scenario::PAPER_SCENARIOS`], the section IV.E example's three, and the two on
//!   the nonlinear ball and beam, [`scenario::NONLINEAR_SCENARIOS`]).
//! * [`sim`]: the discrete-event simulator: problem loading, [`sim::Prepared`], the
//!   records of a run, the event queue and the loop, with the timeline of a sample
//!   (one-sample delay, the 50 ms window).
//! * [`node`], [`latency`]: what happens to an invocation: latency models (fixed,
//!   offset lognormal, Lambda-like bimodal, trace replay), cold starts, packet loss,
//!   connection-loss windows, execution-time models; [`wrong`]: answers that are wrong
//!   (unsafe plans, lying states, a skewed model).
//! * [`backend`]: who answers: the in-process engine or a real function over HTTP.
//! * [`metrics`], [`stats`]: Table I, violations, IAE/ISE, step responses, fates.
//! * [`results`]: what a run and `harness paper` computed ([`results::RunResult`],
//!   [`results::Outcome`], [`results::PaperResult`]) and the paper's Table I; [`paper`]
//!   computes it.
//! * [`files`]: the one writer of the files of `harness paper` and `harness run`, from
//!   the results: [`output`] (CSVs), [`figures`] (which runs each figure draws, drawn
//!   by [`plots`], the figure framework and one file per kind of figure) and
//!   [`report`] (`report.html`); [`text`]: numbers as text.
//! * [`progress`]: progress on stderr for `paper`, `sweep` and `probe`.
//! * [`example`]: the section IV.E phase-plane example on `paper-example`.
//! * [`nonlinear`]: the facts of the nonlinear section of `harness paper` (the ball off
//!   the beam, the controller's model against the true plant), from a run.
//! * [`sweep`], [`probe`], [`trace`]: `harness sweep`, `harness probe` and traces.
//! * [`design_doc`]: `harness design PROBLEM --json`.
//! * [`rng`]: one random stream per (seed, scenario, purpose).
//!
//! # Invariants
//!
//! * Nothing reads the wall clock unless asked to (`--realtime`, real endpoints, or
//!   the `measured` execution-time model); otherwise the same seed gives the same
//!   bytes in every CSV and in `summary.json`.
//! * The harness never computes a control input itself: the assisted controller is
//!   `controller_fmu::core::Controller`, the MPC is `mpc_function::Engine`. Only the
//!   section IV.E illustration drives the plain LQR and plain MPCs (the first input of
//!   each answer) directly, as the paper does there.

pub mod backend;
pub mod design_doc;
pub mod example;
pub mod figures;
pub mod files;
pub mod latency;
pub mod metrics;
pub mod node;
pub mod nonlinear;
pub mod output;
pub mod paper;
pub mod plant_fmu;
pub mod plots;
pub mod probe;
pub mod progress;
pub mod report;
pub mod results;
pub mod rng;
pub mod scenario;
pub mod sim;
pub mod stats;
pub mod sweep;
pub mod text;
pub mod trace;
pub mod wrong;
