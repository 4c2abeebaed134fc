//! The configuration of an [`Engine`](crate::Engine).

use std::time::Duration;

use mpc_protocol::Limits;

use crate::clarabel::SolverSettings;
use crate::riccati::RiccatiSettings;
use crate::solvers::SolverKind;
use crate::sqp::SqpSettings;

/// Configuration of an [`Engine`](crate::Engine).
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// What one request may ask for.
    pub limits: Limits,
    /// Which QP solver answers the horizons ([`SolverKind::Riccati`] by default, handing
    /// undecided horizons to Clarabel; [`SolverKind::Clarabel`] for the reference).
    pub solver: SolverKind,
    /// Settings of the Riccati interior-point solver.
    pub riccati: RiccatiSettings,
    /// Clarabel's interior-point settings (the [`SolverKind::Clarabel`] path and the
    /// hand-over).
    pub clarabel: SolverSettings,
    /// Settings of the nonlinear MPC's SQP ([`crate::sqp`]), for specs with `dynamics`;
    /// its QPs use [`EngineConfig::riccati`] whatever [`EngineConfig::solver`] says.
    pub sqp: SqpSettings,
    /// Worker threads for the horizons of a request; 0 means one per core.
    pub threads: usize,
    /// How many warm-started chains a request's horizons are solved in (Riccati solver
    /// only; 0: every horizon starts cold). The distinct horizons, sorted, are dealt to
    /// the chains in turn (with 2: the 1st, 3rd, 5th, ... and the 2nd, 4th, ...), each
    /// chain runs in the direction of the schedule (shortest first under a deadline or
    /// with [`EngineConfig::derive_from_shorter`], else longest first), and each horizon
    /// of a chain starts from the solution of the one before it
    /// ([`crate::riccati::RiccatiSolver::solve_warm`]), which takes about a third fewer
    /// iterations. The chains are what the worker threads share, so at most this many
    /// threads work on one request. An answer depends on the request (which other
    /// horizons it asks for, its deadline) and this number, never on the threads or their
    /// timing; a horizon's plan can differ in its last digits from the same horizon asked
    /// for alone. Off (0) by default, so that in-process users such as the harness, whose
    /// execution-time model counts iterations per horizon as if the horizons ran in
    /// parallel, keep that model's meaning; the `mpc-function` binary uses
    /// [`EngineConfig::binary_warm_chains`] (`--warm-chains`).
    pub warm_chains: usize,
    /// How many distinct inline specs keep their design and solvers (least recently used
    /// evicted); 0 disables the cache.
    pub inline_cache: usize,
    /// Most states an inline spec may have (422 beyond). Designing a problem costs time
    /// and memory that grow fast with its size (a Lyapunov solve on `n^2 x n^2`
    /// matrices, the terminal set's LPs), so a small request must not be able to ask
    /// for a large design; problems loaded with `--problems` are not limited.
    pub max_inline_states: usize,
    /// Answer the horizons longer than the shortest one whose terminal constraint is
    /// inactive by continuing its plan with the LQR, which is their exact optimum
    /// ([`crate::qp::extend_with_lqr`]), instead of solving them. Such results report 0
    /// iterations. Off by default, so that in-process users (the harness, whose paper
    /// execution-time model counts iterations) see every horizon solved; the
    /// `mpc-function` binary turns it on (`--solve-every-horizon` turns it off).
    pub derive_from_shorter: bool,
    /// How long the design of one inline spec may take, from when it starts ([`crate::designs`]):
    /// past it the spec is answered 422 `invalid_spec` (and that answer cached). Keep it
    /// below the HTTP server-side timeout so that the client gets the reason.
    pub inline_design_budget: Duration,
    /// How many inline designs run at once, on threads of their own.
    pub design_threads: usize,
    /// How many inline designs may wait for a design thread; a new spec beyond is
    /// answered 503 `overloaded` at once.
    pub design_queue: usize,
    /// How long the design of one spec loaded with [`crate::Engine::load_problems`]
    /// (`--problems`) may take.
    pub startup_design_budget: Duration,
    /// Requests whose estimated work ([`crate::lanes`]) is at least this run on the heavy
    /// lane's threads, so that they never hold the workers of cheap requests.
    pub heavy_work: f64,
    /// Threads of the heavy lane.
    pub heavy_threads: usize,
    /// How many heavy requests may wait for a heavy thread; beyond, 503 `overloaded`.
    pub heavy_queue: usize,
}

impl EngineConfig {
    /// [`EngineConfig::warm_chains`] of the `mpc-function` binary and `mpc-bench` with
    /// two worker threads or more ([`EngineConfig::binary_warm_chains`]).
    pub const DEFAULT_WARM_CHAINS: usize = 2;
    /// Default of [`EngineConfig::inline_cache`].
    pub const DEFAULT_INLINE_CACHE: usize = 16;
    /// Default of [`EngineConfig::max_inline_states`].
    pub const DEFAULT_MAX_INLINE_STATES: usize = 20;
    /// Default of [`EngineConfig::inline_design_budget`]: below the HTTP timeout of 2.5 s.
    pub const DEFAULT_INLINE_DESIGN_BUDGET: Duration = Duration::from_millis(2000);
    /// Default of [`EngineConfig::design_threads`]: one, so that designs never take more
    /// than one core from the solves.
    pub const DEFAULT_DESIGN_THREADS: usize = 1;
    /// Default of [`EngineConfig::design_queue`].
    pub const DEFAULT_DESIGN_QUEUE: usize = 8;
    /// Default of [`EngineConfig::startup_design_budget`].
    pub const DEFAULT_STARTUP_DESIGN_BUDGET: Duration = Duration::from_secs(300);
    /// Default of [`EngineConfig::heavy_work`] (see [`crate::lanes`] for the unit).
    pub const DEFAULT_HEAVY_WORK: f64 = 1e7;
    /// Default of [`EngineConfig::heavy_threads`].
    pub const DEFAULT_HEAVY_THREADS: usize = 1;
    /// Default of [`EngineConfig::heavy_queue`].
    pub const DEFAULT_HEAVY_QUEUE: usize = 4;

    /// The worker threads of `threads` (0: one per core, as [`EngineConfig::threads`]).
    pub fn worker_threads(threads: usize) -> usize {
        if threads == 0 {
            std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
        } else {
            threads
        }
    }

    /// The warm chains of the `mpc-function` binary and `mpc-bench` when `--warm-chains`
    /// is not given, for `threads` worker threads (0: one per core):
    /// [`EngineConfig::DEFAULT_WARM_CHAINS`], but no more chains than threads. A chain
    /// without a thread of its own only adds a cold start to every request: on one thread
    /// the nonlinear `mpc-bench --states near` request took 12 % fewer instructions with
    /// one chain than with two.
    pub fn binary_warm_chains(threads: usize) -> usize {
        Self::DEFAULT_WARM_CHAINS.min(Self::worker_threads(threads))
    }
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            limits: Limits::default(),
            solver: SolverKind::default(),
            riccati: RiccatiSettings::default(),
            clarabel: SolverSettings::default(),
            sqp: SqpSettings::default(),
            threads: 0,
            warm_chains: 0,
            inline_cache: Self::DEFAULT_INLINE_CACHE,
            max_inline_states: Self::DEFAULT_MAX_INLINE_STATES,
            derive_from_shorter: false,
            inline_design_budget: Self::DEFAULT_INLINE_DESIGN_BUDGET,
            design_threads: Self::DEFAULT_DESIGN_THREADS,
            design_queue: Self::DEFAULT_DESIGN_QUEUE,
            startup_design_budget: Self::DEFAULT_STARTUP_DESIGN_BUDGET,
            heavy_work: Self::DEFAULT_HEAVY_WORK,
            heavy_threads: Self::DEFAULT_HEAVY_THREADS,
            heavy_queue: Self::DEFAULT_HEAVY_QUEUE,
        }
    }
}
