//! The request handler behind HTTP and Lambda: problem registry, solver pools and the
//! parallel solve of one request's horizons.

use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError, RwLock};
use std::time::{Duration, Instant};

use mpc_protocol::{
    ErrorBody, HorizonResult, Limits, ProblemDims, ProblemRef, ProblemSummary, ProblemsResponse,
    ProtocolError, SolveRequest, SolveResponse, Status, ValidSolveRequest,
};
use plant_model::{Design, DesignError, Equilibrium, ProblemSpec, SpecError, catalog};

use crate::mpc::{
    HorizonSolver, Outcome, QpShape, SolverSettings, Target, extend_with_lqr, precheck,
};

/// Stable machine codes of the errors the function adds to [`mpc_protocol::code`].
pub mod code {
    /// The named problem is not loaded (404).
    pub const UNKNOWN_PROBLEM: &str = "unknown_problem";
    /// An inline spec is not a valid control problem (422).
    pub const INVALID_SPEC: &str = "invalid_spec";
    /// The reference is not an equilibrium of the model (422).
    pub const INVALID_REFERENCE: &str = "invalid_reference";
    /// The body is not JSON (400).
    pub const MALFORMED_JSON: &str = "malformed_json";
    /// A field has the wrong JSON type (400).
    pub const INVALID_FIELD: &str = "invalid_field";
    /// The body is not declared as `application/json` (415).
    pub const UNSUPPORTED_MEDIA_TYPE: &str = "unsupported_media_type";
    /// The body is larger than the limit (413).
    pub const PAYLOAD_TOO_LARGE: &str = "payload_too_large";
    /// Missing or wrong bearer token (401).
    pub const UNAUTHORIZED: &str = "unauthorized";
    /// No such route (404).
    pub const NOT_FOUND: &str = "not_found";
    /// The route exists, the method does not (405).
    pub const METHOD_NOT_ALLOWED: &str = "method_not_allowed";
    /// The request took longer than the server-side timeout (503).
    pub const TIMEOUT: &str = "timeout";
    /// A bug: the solve panicked or its worker vanished (500).
    pub const INTERNAL: &str = "internal";
}

/// An error answered to a client: HTTP status, stable code and a message naming the
/// problem. Serialized as an [`ErrorBody`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{status} {code}: {message}")]
pub struct ApiError {
    /// HTTP status code (4xx for bad input).
    pub status: u16,
    /// Stable machine code, e.g. `invalid_dimension`.
    pub code: String,
    /// Human-readable explanation.
    pub message: String,
}

impl ApiError {
    /// An error with the given status, code and message.
    #[must_use]
    pub fn new(status: u16, code: &str, message: impl Into<String>) -> Self {
        Self {
            status,
            code: code.to_owned(),
            message: message.into(),
        }
    }

    /// The JSON body `{"error": {"code": ..., "message": ...}}`.
    #[must_use]
    pub fn body(&self) -> ErrorBody {
        ErrorBody::new(self.code.clone(), self.message.clone())
    }
}

impl From<ProtocolError> for ApiError {
    fn from(err: ProtocolError) -> Self {
        Self::new(err.http_status(), err.code(), err.to_string())
    }
}

/// Why an engine could not be built or problems could not be loaded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A spec file is invalid.
    #[error("{path}: {source}")]
    Spec {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        source: SpecError,
    },
    /// A spec has no control design (no invariant set, not stabilizable).
    #[error("{name}: {source}")]
    Design {
        /// Problem name (and file, if loaded from one).
        name: String,
        /// What is wrong with it.
        source: DesignError,
    },
    /// A directory or file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// Two problems with the same name.
    #[error("problem {name:?} is already loaded")]
    Duplicate {
        /// The name.
        name: String,
    },
    /// A directory without any `.json` or `.toml` spec.
    #[error("{path}: no .json or .toml spec files found")]
    NoProblems {
        /// The directory.
        path: PathBuf,
    },
    /// The configuration is invalid.
    #[error("invalid engine configuration: {0}")]
    Config(String),
}

/// Configuration of an [`Engine`].
#[derive(Debug, Clone, PartialEq)]
pub struct EngineConfig {
    /// What one request may ask for.
    pub limits: Limits,
    /// Interior-point settings of every solve.
    pub solver: SolverSettings,
    /// Worker threads for the horizons of a request; 0 means one per core.
    pub threads: usize,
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
    /// ([`crate::mpc::extend_with_lqr`]), instead of solving them. Such results report 0
    /// iterations. Off by default, so that in-process users (the harness, whose paper
    /// execution-time model counts iterations) see every horizon solved; the
    /// `mpc-function` binary turns it on (`--solve-every-horizon` turns it off).
    pub derive_from_shorter: bool,
}

impl EngineConfig {
    /// Default of [`EngineConfig::inline_cache`].
    pub const DEFAULT_INLINE_CACHE: usize = 16;
    /// Default of [`EngineConfig::max_inline_states`].
    pub const DEFAULT_MAX_INLINE_STATES: usize = 20;
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            limits: Limits::default(),
            solver: SolverSettings::default(),
            threads: 0,
            inline_cache: Self::DEFAULT_INLINE_CACHE,
            max_inline_states: Self::DEFAULT_MAX_INLINE_STATES,
            derive_from_shorter: false,
        }
    }
}

/// Idle solvers of one horizon. Solvers are not `Sync`: a solve takes one out, or
/// builds one if none is idle, and puts it back afterwards, so a pool holds at most as
/// many as ran concurrently.
type Pool = Mutex<Vec<HorizonSolver>>;

/// A problem specialized to one reference: the QP shape with the terminal rows that
/// matter for it, its right-hand sides, and `pools[N - 1]` for every horizon N.
struct Specialized {
    shape: QpShape,
    target: Target,
    pools: Box<[Pool]>,
}

/// How many references per problem keep their specialized solvers (least recently used
/// evicted). A controller uses a handful of set-points; a new one costs one pruning
/// (milliseconds) and one solver build per horizon.
const REFERENCES_PER_PROBLEM: usize = 16;

/// A specialization being built or built: filled once, outside the cache's lock.
type SpecializedCell = Arc<OnceLock<Arc<Specialized>>>;

/// A loaded problem: its design and its specializations by reference.
struct Problem {
    name: String,
    /// [`plant_model::ProblemSpec::fingerprint`], echoed in every response.
    fingerprint: String,
    design: Arc<Design>,
    dims: ProblemDims,
    max_horizon: u32,
    /// By the bits of `θ`, most recently used last. The cell is filled outside the lock,
    /// so that a slow pruning does not hold up requests for other references.
    references: Mutex<VecDeque<(Vec<u64>, SpecializedCell)>>,
}

impl Problem {
    fn new(design: Design, max_horizon: u32) -> Self {
        let dims = ProblemDims {
            states: design.spec.states(),
            inputs: design.spec.inputs(),
        };
        Self {
            name: design.spec.name.clone(),
            fingerprint: design.spec.fingerprint(),
            design: Arc::new(design),
            dims,
            max_horizon,
            references: Mutex::new(VecDeque::new()),
        }
    }

    fn summary(&self) -> ProblemSummary {
        let spec = &self.design.spec;
        ProblemSummary {
            name: self.name.clone(),
            states: spec.states(),
            inputs: spec.inputs(),
            outputs: spec.outputs(),
            dt: spec.dt_s,
            terminal: spec.terminal.as_str().to_owned(),
            description: spec.description.clone(),
        }
    }

    /// The specialization for `eq`, from the cache or built now.
    fn specialized(&self, eq: &Equilibrium) -> Arc<Specialized> {
        let key: Vec<u64> = eq.theta.iter().map(|v| v.to_bits()).collect();
        let cell = {
            let mut cache = self
                .references
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            let hit = cache
                .iter()
                .position(|(k, _)| *k == key)
                .and_then(|pos| cache.remove(pos));
            if let Some(entry) = hit {
                let cell = Arc::clone(&entry.1);
                cache.push_back(entry);
                cell
            } else {
                if cache.len() >= REFERENCES_PER_PROBLEM {
                    cache.pop_front();
                }
                let cell = Arc::new(OnceLock::new());
                cache.push_back((key, Arc::clone(&cell)));
                cell
            }
        };
        Arc::clone(cell.get_or_init(|| {
            let shape = QpShape::for_reference(&self.design, eq);
            let target = shape.target(eq);
            let pools = (0..self.max_horizon)
                .map(|_| Mutex::new(Vec::new()))
                .collect();
            Arc::new(Specialized {
                shape,
                target,
                pools,
            })
        }))
    }
}

impl Specialized {
    /// Solves one horizon with a pooled solver. `horizon` is in `1..=max_horizon`.
    fn solve(&self, horizon: u32, x0: &[f64], settings: &SolverSettings) -> Outcome {
        if let Some(outcome) = precheck(&self.shape, x0, &self.target) {
            return outcome;
        }
        let Some(pool) = (horizon as usize)
            .checked_sub(1)
            .and_then(|i| self.pools.get(i))
        else {
            // Validation bounds the horizon; this is a guard, not a path.
            return Outcome::without_plan(
                Status::Failed,
                0,
                Some(format!("horizon {horizon} is outside the solver pools")),
            );
        };
        let idle = pool.lock().unwrap_or_else(PoisonError::into_inner).pop();
        let mut solver = match idle {
            Some(solver) => solver,
            None => match HorizonSolver::new(&self.shape, horizon as usize, settings) {
                Ok(solver) => solver,
                Err(e) => return Outcome::without_plan(Status::Failed, 0, Some(e.to_string())),
            },
        };
        let outcome = solver.solve(&self.shape, x0, &self.target);
        pool.lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(solver);
        outcome
    }
}

#[derive(Default)]
struct Registry {
    order: Vec<Arc<Problem>>,
    by_name: HashMap<String, usize>,
}

struct Inner {
    config: EngineConfig,
    threads: usize,
    registry: RwLock<Registry>,
    /// Inline specs by their canonical JSON text, most recently used last.
    inline: Mutex<VecDeque<(String, Arc<Problem>)>>,
    pool: rayon::ThreadPool,
}

/// The MPC function's handler: `Clone + Send + Sync`, cheap to clone (an `Arc` inside).
///
/// Problems are designed once when loaded (LQR, terminal set); per (problem, N) a
/// Clarabel solver is built on first use and reused afterwards, so a request only pays for
/// its solves.
#[derive(Clone)]
pub struct Engine {
    inner: Arc<Inner>,
}

impl fmt::Debug for Engine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Engine")
            .field("config", &self.inner.config)
            .field("threads", &self.inner.threads)
            .field("problems", &self.names())
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// An engine with the built-in problems ([`plant_model::catalog::NAMES`]) loaded.
    ///
    /// # Errors
    ///
    /// [`EngineError::Config`] for invalid limits or solver settings.
    pub fn with_catalog(config: EngineConfig) -> Result<Self, EngineError> {
        let engine = Self::empty(config)?;
        let mut problems = Vec::new();
        for name in catalog::NAMES {
            let spec = catalog::get(name)
                .ok_or_else(|| EngineError::Config(format!("catalog entry {name} is invalid")))?;
            let design = Design::new(spec).map_err(|source| EngineError::Design {
                name: name.to_owned(),
                source,
            })?;
            problems.push(design);
        }
        engine.insert(problems)?;
        Ok(engine)
    }

    /// An engine without any problem loaded.
    ///
    /// # Errors
    ///
    /// [`EngineError::Config`] for invalid limits or solver settings, or if the worker
    /// threads cannot be started.
    pub fn empty(config: EngineConfig) -> Result<Self, EngineError> {
        config.solver.validate().map_err(EngineError::Config)?;
        if config.limits.max_horizon == 0 {
            return Err(EngineError::Config("max_horizon must be at least 1".into()));
        }
        if config.limits.max_horizons == 0 {
            return Err(EngineError::Config(
                "max_horizons must be at least 1".into(),
            ));
        }
        let threads = if config.threads == 0 {
            std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
        } else {
            config.threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("mpc-solve-{i}"))
            .build()
            .map_err(|e| EngineError::Config(format!("cannot start worker threads: {e}")))?;
        Ok(Self {
            inner: Arc::new(Inner {
                config,
                threads,
                registry: RwLock::new(Registry::default()),
                inline: Mutex::new(VecDeque::new()),
                pool,
            }),
        })
    }

    /// The configuration this engine was built with.
    #[must_use]
    pub fn config(&self) -> &EngineConfig {
        &self.inner.config
    }

    /// Loads the specs in a file, or in every `.json` and `.toml` file of a directory
    /// (sorted by file name, not recursive), and returns their names. Either all load or
    /// none does.
    ///
    /// # Errors
    ///
    /// The first file that cannot be read, parsed or designed, naming it; a directory
    /// without specs; a name that is already loaded.
    pub fn load_problems(&self, path: &Path) -> Result<Vec<String>, EngineError> {
        let io = |e: std::io::Error| EngineError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let files = if path.is_dir() {
            let mut files = Vec::new();
            for entry in std::fs::read_dir(path).map_err(io)? {
                let file = entry.map_err(io)?.path();
                let is_spec = file.extension().is_some_and(|e| {
                    e.eq_ignore_ascii_case("json") || e.eq_ignore_ascii_case("toml")
                });
                if is_spec && file.is_file() {
                    files.push(file);
                }
            }
            files.sort();
            if files.is_empty() {
                return Err(EngineError::NoProblems {
                    path: path.to_owned(),
                });
            }
            files
        } else {
            std::fs::metadata(path).map_err(io)?;
            vec![path.to_owned()]
        };
        let mut designs = Vec::new();
        for file in files {
            let spec = ProblemSpec::from_path(&file).map_err(|source| EngineError::Spec {
                path: file.clone(),
                source,
            })?;
            let name = format!("{} ({})", spec.name, file.display());
            let design =
                Design::new(spec).map_err(|source| EngineError::Design { name, source })?;
            designs.push(design);
        }
        self.insert(designs)
    }

    fn insert(&self, designs: Vec<Design>) -> Result<Vec<String>, EngineError> {
        let max_horizon = self.inner.config.limits.max_horizon;
        let mut registry = self
            .inner
            .registry
            .write()
            .unwrap_or_else(PoisonError::into_inner);
        let mut names: Vec<String> = Vec::new();
        for design in &designs {
            let name = &design.spec.name;
            if registry.by_name.contains_key(name) || names.contains(name) {
                return Err(EngineError::Duplicate { name: name.clone() });
            }
            names.push(name.clone());
        }
        for design in designs {
            let problem = Arc::new(Problem::new(design, max_horizon));
            let index = registry.order.len();
            registry.by_name.insert(problem.name.clone(), index);
            registry.order.push(problem);
        }
        Ok(names)
    }

    fn names(&self) -> Vec<String> {
        let registry = self
            .inner
            .registry
            .read()
            .unwrap_or_else(PoisonError::into_inner);
        registry.order.iter().map(|p| p.name.clone()).collect()
    }

    fn problem(&self, name: &str) -> Option<Arc<Problem>> {
        let registry = self
            .inner
            .registry
            .read()
            .unwrap_or_else(PoisonError::into_inner);
        registry
            .by_name
            .get(name)
            .map(|&i| Arc::clone(&registry.order[i]))
    }

    /// Names and summaries of the loaded problems, in load order (catalog first).
    #[must_use]
    pub fn problems(&self) -> ProblemsResponse {
        let registry = self
            .inner
            .registry
            .read()
            .unwrap_or_else(PoisonError::into_inner);
        ProblemsResponse {
            problems: registry.order.iter().map(|p| p.summary()).collect(),
        }
    }

    /// The design of a loaded problem.
    #[must_use]
    pub fn design(&self, name: &str) -> Option<Arc<Design>> {
        self.problem(name).map(|p| Arc::clone(&p.design))
    }

    /// The problem of an inline spec, from the cache or designed now.
    fn inline_problem(&self, spec: &serde_json::Value) -> Result<Arc<Problem>, ApiError> {
        let capacity = self.inner.config.inline_cache;
        let key = if capacity > 0 {
            serde_json::to_string(spec).ok()
        } else {
            None
        };
        if let Some(key) = &key {
            let mut cache = self
                .inner
                .inline
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            if let Some(pos) = cache.iter().position(|(k, _)| k == key) {
                if let Some(entry) = cache.remove(pos) {
                    let problem = Arc::clone(&entry.1);
                    cache.push_back(entry);
                    return Ok(problem);
                }
            }
        }
        let invalid = |message: String| {
            ApiError::new(
                422,
                code::INVALID_SPEC,
                format!("invalid inline spec: {message}"),
            )
        };
        let spec = ProblemSpec::from_json_value(spec).map_err(|e| invalid(e.to_string()))?;
        let max_states = self.inner.config.max_inline_states;
        if spec.states() > max_states {
            return Err(invalid(format!(
                "A: {} states, at most {max_states} are accepted in an inline spec (load larger problems with --problems)",
                spec.states()
            )));
        }
        // Designed outside the lock: a terminal set can take milliseconds.
        let design = Design::new(spec).map_err(|e| invalid(e.to_string()))?;
        let problem = Arc::new(Problem::new(design, self.inner.config.limits.max_horizon));
        if let Some(key) = key {
            let mut cache = self
                .inner
                .inline
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            if !cache.iter().any(|(k, _)| *k == key) {
                if cache.len() >= capacity {
                    cache.pop_front();
                }
                cache.push_back((key, Arc::clone(&problem)));
            }
        }
        Ok(problem)
    }

    /// Validates the request and solves every horizon (in parallel, results in the order
    /// asked; longer horizons may be derived from a shorter one, see
    /// [`EngineConfig::derive_from_shorter`]). The deadline counts from now.
    ///
    /// # Errors
    ///
    /// An [`ApiError`] with a 4xx status for a request that names no or an unknown
    /// problem, carries an invalid inline spec, does not fit the problem's dimensions or
    /// limits, or whose reference is not an equilibrium. An infeasible or failed solve is
    /// a status in the response, not an error.
    pub fn solve(&self, request: &SolveRequest) -> Result<SolveResponse, ApiError> {
        self.solve_since(request, Instant::now())
    }

    /// As [`Engine::solve`], with the deadline and `total_time_us` counted from
    /// `received` (when the request arrived, before it was read and parsed).
    ///
    /// # Errors
    ///
    /// As [`Engine::solve`].
    pub fn solve_since(
        &self,
        request: &SolveRequest,
        received: Instant,
    ) -> Result<SolveResponse, ApiError> {
        self.solve_cancellable(request, received, &|| false)
    }

    /// As [`Engine::solve_since`]; once `cancelled` returns true (the client is gone),
    /// the horizons not yet started are skipped instead of solved.
    pub(crate) fn solve_cancellable(
        &self,
        request: &SolveRequest,
        received: Instant,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<SolveResponse, ApiError> {
        let problem = match request.problem_ref()? {
            ProblemRef::Named(name) => self.problem(name).ok_or_else(|| {
                ApiError::new(
                    404,
                    code::UNKNOWN_PROBLEM,
                    format!(
                        "unknown problem {name:?}; loaded: {}",
                        self.names().join(", ")
                    ),
                )
            })?,
            ProblemRef::Inline(spec) => self.inline_problem(spec)?,
        };
        let valid = request.validate(problem.dims, self.inner.config.limits)?;
        let eq = match valid.reference() {
            None => problem.design.origin(),
            Some(r) => problem.design.equilibrium_for_state(r).map_err(|e| {
                ApiError::new(422, code::INVALID_REFERENCE, format!("reference: {e}"))
            })?,
        };
        let specialized = problem.specialized(&eq);
        let results = self.solve_horizons(&specialized, &valid, received, cancelled);
        Ok(SolveResponse {
            request_id: valid.request_id().map(str::to_owned),
            seq: valid.seq(),
            problem: problem.name.clone(),
            fingerprint: Some(problem.fingerprint.clone()),
            results,
            total_time_us: micros(received.elapsed()),
        })
    }

    /// Solves the horizons shortest first, spread over the worker threads; a horizon
    /// whose turn comes after the deadline (or after cancellation) is skipped.
    fn solve_horizons(
        &self,
        problem: &Specialized,
        valid: &ValidSolveRequest,
        received: Instant,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Vec<HorizonResult> {
        let horizons = valid.horizons();
        // A budget too large for a `Duration` (finite but astronomical) is no budget.
        let deadline = valid
            .deadline_ms()
            .and_then(|ms| Duration::try_from_secs_f64(ms / 1000.0).ok());
        let derive = self.inner.config.derive_from_shorter;
        let order = schedule(horizons, deadline.is_some() || derive);
        let settings = &self.inner.config.solver;
        // The shortest horizon solved so far whose terminal constraint is inactive: longer
        // ones need no solve of their own (see `extend_with_lqr`).
        let inactive_at = AtomicU32::new(u32::MAX);
        let one = |index: usize| -> Slot {
            let horizon = horizons[index];
            if derive && horizon > inactive_at.load(Ordering::Acquire) {
                return Slot::default();
            }
            if deadline.is_some_and(|d| received.elapsed() >= d) || cancelled() {
                return Slot::default();
            }
            let start = Instant::now();
            let outcome = problem.solve(horizon, valid.state(), settings);
            if outcome.terminal_inactive {
                inactive_at.fetch_min(horizon, Ordering::AcqRel);
            }
            Slot {
                outcome: Some(outcome),
                solve_time_us: micros(start.elapsed()),
            }
        };

        let workers = self.inner.threads.min(horizons.len());
        let mut slots: Vec<Slot> = if workers <= 1 {
            let mut slots: Vec<Slot> = vec![Slot::default(); horizons.len()];
            for &index in &order {
                slots[index] = one(index);
            }
            slots
        } else {
            // Workers take the next horizon in `order` from a shared counter, so that the
            // horizons start in that order whatever their solve times.
            let next = AtomicUsize::new(0);
            let shared: Vec<Mutex<Slot>> = (0..horizons.len())
                .map(|_| Mutex::new(Slot::default()))
                .collect();
            let work = || {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&index) = order.get(k) else { break };
                    let slot = one(index);
                    *shared[index].lock().unwrap_or_else(PoisonError::into_inner) = slot;
                }
            };
            self.inner.pool.in_place_scope(|scope| {
                for _ in 1..workers {
                    scope.spawn(|_| work());
                }
                work();
            });
            shared
                .into_iter()
                .map(|slot| slot.into_inner().unwrap_or_else(PoisonError::into_inner))
                .collect()
        };

        if derive {
            // The shortest inactive horizon of all that were solved. Every horizon below it
            // was solved (a skip for derivation needs a shorter inactive one), so it does
            // not depend on timing, and neither do the derived plans: each longer horizon,
            // solved or not, gets the continuation of this one.
            let base = slots
                .iter()
                .zip(horizons)
                .filter(|(slot, _)| slot.outcome.as_ref().is_some_and(|o| o.terminal_inactive))
                .min_by_key(|&(_, &h)| h)
                .and_then(|(slot, &h)| Some((h, slot.outcome.clone()?)));
            if let Some((base_horizon, base)) = base {
                for (slot, &horizon) in slots.iter_mut().zip(horizons) {
                    if horizon > base_horizon {
                        let start = Instant::now();
                        let derived = extend_with_lqr(
                            &problem.shape,
                            &problem.target,
                            &base,
                            horizon as usize,
                        );
                        *slot = Slot {
                            outcome: derived,
                            solve_time_us: micros(start.elapsed()),
                        };
                    }
                }
            }
        }

        slots
            .into_iter()
            .zip(horizons)
            .map(|(slot, &horizon)| match slot.outcome {
                Some(outcome) => HorizonResult {
                    horizon,
                    status: outcome.status,
                    cost: outcome.cost,
                    inputs: outcome.inputs,
                    states: outcome.states,
                    iterations: outcome.iterations,
                    solve_time_us: slot.solve_time_us,
                    message: outcome.message,
                },
                None => HorizonResult {
                    horizon,
                    status: Status::Skipped,
                    cost: None,
                    inputs: None,
                    states: None,
                    iterations: 0,
                    solve_time_us: 0,
                    message: None,
                },
            })
            .collect()
    }

    /// Runs `job` on the engine's worker threads (for async callers that must not block).
    pub(crate) fn spawn<F: FnOnce() + Send + 'static>(&self, job: F) {
        self.inner.pool.spawn_fifo(job);
    }
}

/// One horizon's outcome before it becomes a result; `None` until solved or derived
/// (and at the end: skipped).
#[derive(Debug, Clone, Default)]
struct Slot {
    outcome: Option<Outcome>,
    solve_time_us: u64,
}

/// The order in which horizons start, ties in request order. Shortest first under a
/// deadline, so that the cheap horizons are the ones that get solved, and when longer
/// horizons may be derived from shorter ones. Otherwise longest first, which balances the
/// workers best (the short solves fill the gaps).
fn schedule(horizons: &[u32], shortest_first: bool) -> Vec<usize> {
    let mut order: Vec<usize> = (0..horizons.len()).collect();
    if shortest_first {
        order.sort_by_key(|&i| horizons[i]);
    } else {
        order.sort_by_key(|&i| std::cmp::Reverse(horizons[i]));
    }
    order
}

/// Whole microseconds, saturating.
pub(crate) fn micros(d: Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn engine() -> Engine {
        Engine::with_catalog(EngineConfig {
            derive_from_shorter: true,
            ..EngineConfig::default()
        })
        .unwrap()
    }

    fn request(problem: &str, state: Vec<f64>, horizons: Vec<u32>) -> SolveRequest {
        SolveRequest {
            problem: Some(problem.into()),
            state,
            horizons,
            ..SolveRequest::default()
        }
    }

    #[test]
    fn catalog_problems_are_listed_in_order() {
        let names: Vec<String> = engine()
            .problems()
            .problems
            .into_iter()
            .map(|p| p.name)
            .collect();
        assert_eq!(names, catalog::NAMES);
        let summary = &engine().problems().problems[2];
        assert_eq!((summary.states, summary.inputs, summary.outputs), (3, 1, 2));
        assert_eq!(summary.terminal, "invariant");
    }

    #[test]
    fn results_follow_the_order_asked() {
        let e = engine();
        let horizons = vec![22, 6, 13, 6, 1, 9];
        let response = e
            .solve(&request(
                "ball-and-beam",
                vec![0.1, 0.0, 0.0],
                horizons.clone(),
            ))
            .unwrap();
        let got: Vec<u32> = response.results.iter().map(|r| r.horizon).collect();
        assert_eq!(got, horizons);
        assert_eq!(response.problem, "ball-and-beam");
        // The same horizon twice gives the same plan.
        assert_eq!(response.results[1].inputs, response.results[3].inputs);
    }

    #[test]
    fn zero_deadline_skips_everything() {
        let e = engine();
        let req = SolveRequest {
            deadline_ms: Some(0.0),
            ..request("paper-example", vec![1.0, 0.0], vec![3, 4, 5])
        };
        let response = e.solve(&req).unwrap();
        assert!(
            response
                .results
                .iter()
                .all(|r| r.status == Status::Skipped && r.iterations == 0)
        );
    }

    #[test]
    fn a_spent_budget_skips_everything_and_a_generous_one_nothing() {
        let e = engine();
        let req = SolveRequest {
            deadline_ms: Some(1000.0),
            ..request("ball-and-beam", vec![0.1, 0.0, 0.0], vec![20, 6, 10])
        };
        let response = e.solve(&req).unwrap();
        assert!(response.results.iter().all(|r| r.status == Status::Optimal));
        // Received two seconds ago: the 1 s budget was spent before the first solve.
        let received = Instant::now().checked_sub(Duration::from_secs(2)).unwrap();
        let response = e.solve_since(&req, received).unwrap();
        assert!(response.results.iter().all(|r| r.status == Status::Skipped));
        assert!(response.total_time_us >= 2_000_000);
    }

    #[test]
    fn an_astronomical_deadline_is_no_deadline() {
        let req = SolveRequest {
            deadline_ms: Some(1e300),
            ..request("paper-example", vec![1.0, 0.0], vec![3, 4])
        };
        let response = engine().solve(&req).unwrap();
        assert!(response.results.iter().all(|r| r.status == Status::Optimal));
    }

    #[test]
    fn horizons_start_shortest_first_under_a_deadline() {
        assert_eq!(schedule(&[20, 6, 10, 6, 1], true), [4, 1, 3, 2, 0]);
        assert_eq!(schedule(&[20, 6, 10, 6, 1], false), [0, 2, 1, 3, 4]);
        assert!(schedule(&[], true).is_empty());
    }

    #[test]
    fn references_are_specialized_once_and_evicted_least_recently_used() {
        let e = engine();
        let problem = e.problem("paper-example").unwrap();
        let at = |r: f64| problem.design.equilibrium_for_first_state(r).unwrap();
        let first = problem.specialized(&at(0.1));
        assert!(Arc::ptr_eq(&first, &problem.specialized(&at(0.1))));
        assert!(first.shape.terminal_rows() < problem.design.terminal.as_ref().unwrap().rows());
        for i in 0..REFERENCES_PER_PROBLEM {
            problem.specialized(&at(-0.05 + 0.001 * i as f64));
        }
        assert_eq!(
            problem.references.lock().unwrap().len(),
            REFERENCES_PER_PROBLEM
        );
        assert!(!Arc::ptr_eq(&first, &problem.specialized(&at(0.1))));
    }

    #[test]
    fn unknown_problem_is_404_and_lists_the_loaded_ones() {
        let err = engine()
            .solve(&request("nope", vec![0.0], vec![1]))
            .unwrap_err();
        assert_eq!((err.status, err.code.as_str()), (404, "unknown_problem"));
        assert!(err.message.contains("ball-and-beam"), "{}", err.message);
    }

    #[test]
    fn non_equilibrium_reference_is_422() {
        let req = SolveRequest {
            reference: Some(vec![0.52, 1.0, 0.0]),
            ..request("ball-and-beam", vec![0.1, 0.0, 0.0], vec![6])
        };
        let err = engine().solve(&req).unwrap_err();
        assert_eq!((err.status, err.code.as_str()), (422, "invalid_reference"));
        assert!(err.message.contains("equilibrium"), "{}", err.message);
    }

    #[test]
    fn inline_spec_solves_like_the_catalog_entry_and_is_cached() {
        let e = engine();
        let spec = serde_json::to_value(catalog::raw("paper-example").unwrap()).unwrap();
        let mut renamed = spec.clone();
        renamed["name"] = "inline-example".into();
        let inline = SolveRequest {
            problem: None,
            spec: Some(renamed),
            ..request("", vec![3.0, 0.15], vec![8, 9, 12])
        };
        let by_name = request("paper-example", vec![3.0, 0.15], vec![8, 9, 12]);
        let a = e.solve(&inline).unwrap();
        let b = e.solve(&by_name).unwrap();
        assert_eq!(a.problem, "inline-example");
        for (x, y) in a.results.iter().zip(&b.results) {
            assert_eq!((x.status, &x.inputs), (y.status, &y.inputs));
        }
        assert_eq!(e.inner.inline.lock().unwrap().len(), 1);
        e.solve(&inline).unwrap();
        assert_eq!(e.inner.inline.lock().unwrap().len(), 1);
    }

    #[test]
    fn bad_inline_spec_is_422_naming_the_field() {
        let mut spec = serde_json::to_value(catalog::raw("paper-example").unwrap()).unwrap();
        spec["x_min"] = serde_json::json!([6, -0.2]);
        let req = SolveRequest {
            problem: None,
            spec: Some(spec),
            ..request("", vec![0.0, 0.0], vec![5])
        };
        let err = engine().solve(&req).unwrap_err();
        assert_eq!((err.status, err.code.as_str()), (422, "invalid_spec"));
        assert!(err.message.contains("x_min"), "{}", err.message);
    }

    #[test]
    fn load_problems_reads_a_directory_and_rejects_duplicates() {
        let dir = std::env::temp_dir().join(format!("mpc-engine-load-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut raw = catalog::raw("paper-example").unwrap();
        raw.name = "from-json".into();
        std::fs::write(dir.join("a.json"), serde_json::to_string(&raw).unwrap()).unwrap();
        raw.name = "from-toml".into();
        let spec = ProblemSpec::from_raw(&raw).unwrap();
        std::fs::write(dir.join("b.toml"), spec.to_toml().unwrap()).unwrap();
        std::fs::write(dir.join("notes.txt"), "ignored").unwrap();

        let e = engine();
        assert_eq!(e.load_problems(&dir).unwrap(), ["from-json", "from-toml"]);
        assert!(e.design("from-toml").is_some());
        let err = e.load_problems(&dir.join("a.json")).unwrap_err();
        assert_eq!(
            err,
            EngineError::Duplicate {
                name: "from-json".into()
            }
        );
        let err = e.load_problems(&dir.join("missing.json")).unwrap_err();
        assert!(matches!(err, EngineError::Io { .. }), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn invalid_config_is_rejected() {
        let config = EngineConfig {
            limits: Limits {
                max_horizon: 0,
                max_horizons: 64,
            },
            ..EngineConfig::default()
        };
        assert!(matches!(
            Engine::with_catalog(config),
            Err(EngineError::Config(_))
        ));
    }
}
