//! The problem registry: the catalog, specs loaded from files (`--problems`), inline
//! specs (designed once and cached), and per problem the QP data and solver pools.
//!
//! Catalog problems are designed lazily: the engine starts with their specs only, and a
//! problem's design (LQR, terminal set: the bulk of a cold start) is computed by the first
//! request that names it (or by [`crate::Engine::design_all`]). Designing the rest in a
//! background thread once the server listens was measured and left out: on two busy cores
//! it slowed the first request down by about as much as it saved later ones. Specs loaded
//! with [`crate::Engine::load_problems`] are designed when loaded, so that a bad spec fails at
//! startup.
//!
//! A catalog problem or inline spec is designed once: requests of it that arrive while it
//! is designed wait for that design. The design runs on threads of its own (the engine's
//! design pool, handed over from a new thread), never on the workers that solve, so that
//! a waiting request can never be the worker the design needs (see `design_apart`).

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex, OnceLock, PoisonError, RwLock};

use mpc_protocol::{ProblemDims, ProblemSummary, ProblemsResponse, Status};
use plant_model::{Budget, Design, ProblemSpec};

use crate::config::EngineConfig;
use crate::designs::InlineDesigns;
use crate::error::EngineError;
use crate::qp::{Outcome, QpShape, Target, precheck};
use crate::riccati::WarmStart;
use crate::solvers::SolverSet;
use crate::spec_files;

/// What [`crate::Engine::load_problems_listing_skipped`] loaded and left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loaded {
    /// The names of the loaded problems, in file-name order.
    pub names: Vec<String>,
    /// The files of a directory that were not specs, in file-name order.
    pub skipped: Vec<Skipped>,
}

/// A file of a `--problems` directory that was left out: it is not a spec
/// ([`crate::spec_files`] has the rule).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    /// The file.
    pub path: std::path::PathBuf,
    /// Why it is not a spec, e.g. that it is a harness scenario.
    pub reason: String,
}

/// A loaded problem: its design, its QP data (every row of the terminal set, so that a
/// reference is only data) and `pools[N - 1]` of idle solvers for every horizon N.
pub(crate) struct Problem {
    pub(crate) name: String,
    /// [`plant_model::ProblemSpec::fingerprint`], echoed in every response.
    pub(crate) fingerprint: String,
    pub(crate) design: Arc<Design>,
    pub(crate) dims: ProblemDims,
    pub(crate) shape: QpShape,
    /// Idle solver sets of each horizon. A solve takes one out, or builds one if none is
    /// idle, and puts it back afterwards, so a pool holds at most as many as ran
    /// concurrently; no pool depends on the reference.
    pub(crate) pools: Box<[Mutex<Vec<SolverSet>>]>,
}

impl Problem {
    pub(crate) fn new(design: Design, max_horizon: u32) -> Self {
        let dims = ProblemDims {
            states: design.spec.states(),
            inputs: design.spec.inputs(),
        };
        let shape = QpShape::new(&design);
        Self {
            name: design.spec.name.clone(),
            fingerprint: design.spec.fingerprint(),
            design: Arc::new(design),
            dims,
            shape,
            pools: (0..max_horizon).map(|_| Mutex::new(Vec::new())).collect(),
        }
    }

    fn summary(&self) -> ProblemSummary {
        summary_of(&self.design.spec)
    }

    /// Solves one horizon from `x0` with a pooled solver set, warm-started from (and
    /// leaving its solution in) `warm` if given; a nonlinear problem's SQP starts from
    /// `guess` (input rows) when it has no warm start. `horizon` is in `1..=max_horizon`.
    pub(crate) fn solve(
        &self,
        horizon: u32,
        (x0, guess): (&[f64], Option<&mpc_protocol::Rows>),
        target: &Target,
        config: &EngineConfig,
        warm: Option<&mut WarmStart>,
    ) -> Outcome {
        if let Some(outcome) = precheck(&self.shape, x0, target) {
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
        let mut set = idle.unwrap_or_else(|| SolverSet::new(config.solver, horizon as usize));
        let outcome = match &self.design.spec.dynamics {
            Some(dynamics) => {
                let settings = (&config.riccati, &config.sqp);
                let start = (warm, guess);
                set.solve_nonlinear(&self.shape, dynamics, x0, target, settings, start)
            }
            None => {
                let settings = (&config.riccati, &config.clarabel);
                set.solve(&self.shape, x0, target, settings, warm)
            }
        };
        pool.lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(set);
        outcome
    }
}

/// A registered problem: its summary from the spec, and the designed [`Problem`], now or
/// on first use.
pub(crate) struct Entry {
    pub(crate) name: String,
    summary: ProblemSummary,
    /// The spec still to design and the pool to design it on (lazy entries only).
    lazy: Option<(ProblemSpec, Arc<rayon::ThreadPool>)>,
    max_horizon: u32,
    pub(crate) problem: OnceLock<Result<Arc<Problem>, String>>,
}

impl Entry {
    fn designed(problem: Problem) -> Self {
        let summary = problem.summary();
        Self {
            name: problem.name.clone(),
            summary,
            lazy: None,
            max_horizon: 0,
            problem: OnceLock::from(Ok(Arc::new(problem))),
        }
    }

    fn lazy(spec: ProblemSpec, max_horizon: u32, designer: Arc<rayon::ThreadPool>) -> Self {
        Self {
            name: spec.name.clone(),
            summary: summary_of(&spec),
            lazy: Some((spec, designer)),
            max_horizon,
            problem: OnceLock::new(),
        }
    }

    /// Its spec (`None` only for a lazy entry whose design failed).
    pub(crate) fn spec(&self) -> Option<&ProblemSpec> {
        if let Some((spec, _)) = &self.lazy {
            return Some(spec);
        }
        match self.problem.get() {
            Some(Ok(problem)) => Some(&problem.design.spec),
            _ => None,
        }
    }

    /// The designed problem, designing it now if no one has yet (concurrent callers
    /// wait for the one that designs it); the design error's message if it has none.
    pub(crate) fn get(&self) -> Result<Arc<Problem>, String> {
        self.problem
            .get_or_init(|| {
                let (spec, designer) = self
                    .lazy
                    .as_ref()
                    .ok_or_else(|| format!("{}: no spec to design", self.name))?;
                design_apart(designer, spec.clone())?
                    .map(|design| Arc::new(Problem::new(design, self.max_horizon)))
                    .map_err(|e| format!("{}: {e}", self.name))
            })
            .clone()
    }
}

/// [`Design::new`] for a design inside a `OnceLock` initialization that other requests
/// of the problem wait for: on `designer`'s threads, called from a thread of its own.
///
/// The design runs its LPs with rayon. On the engine's pool, a worker that waits for an
/// LP another worker took runs other jobs of the pool meanwhile, and one of them can be a
/// request of the same problem, which then waits for the very initialization it is
/// inside of, forever (`OnceLock` is not reentrant; a worker blocked that way while
/// holding a stolen LP hangs the design too). So the design runs on a pool that runs no
/// engine jobs, and is handed to it from a new thread: a worker of the engine's pool that
/// handed it over itself would run engine jobs while it waits, this one only waits.
/// `Err` if no thread can be started (designing here instead would bring the hang back).
fn design_apart(
    designer: &rayon::ThreadPool,
    spec: ProblemSpec,
) -> Result<Result<Design, plant_model::DesignError>, String> {
    apart(move || designer.install(|| Design::new(spec)))
        .ok_or_else(|| "cannot start a thread to design the problem".to_owned())
}

/// `job` on a new thread, outside every rayon pool, while the caller waits (a panic of
/// `job` is resumed in the caller); `None` if no thread can be started.
fn apart<T: Send>(job: impl FnOnce() -> T + Send) -> Option<T> {
    std::thread::scope(|scope| {
        let handle = std::thread::Builder::new()
            .name("mpc-design".into())
            .spawn_scoped(scope, job)
            .ok()?;
        Some(
            handle
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
        )
    })
}

fn summary_of(spec: &ProblemSpec) -> ProblemSummary {
    ProblemSummary {
        name: spec.name.clone(),
        states: spec.states(),
        inputs: spec.inputs(),
        outputs: spec.outputs(),
        dt: spec.dt_s,
        terminal: spec.terminal.as_str().to_owned(),
        description: spec.description.clone(),
    }
}

/// The registered problems, in load order and by name.
#[derive(Default)]
struct Entries {
    order: Vec<Arc<Entry>>,
    by_name: HashMap<String, usize>,
}

/// Every problem an engine serves: registered ones ([`Entries`]) and the inline specs
/// ([`InlineDesigns`]).
pub(crate) struct Registry {
    entries: RwLock<Entries>,
    /// The inline specs' designs: cache, queue and design threads ([`crate::designs`]).
    pub(crate) inline: InlineDesigns,
    /// [`mpc_protocol::Limits::max_horizon`]: how many solver pools a problem has.
    max_horizon: u32,
    /// The threads that design problems on first use (see [`design_apart`]).
    designer: Arc<rayon::ThreadPool>,
    /// [`EngineConfig::startup_design_budget`].
    startup_budget: std::time::Duration,
}

impl Registry {
    /// No problems yet, with the limits of `config`; first-use designs run on
    /// `designer`.
    ///
    /// # Errors
    ///
    /// A message when the inline design threads cannot be started.
    pub(crate) fn new(config: &EngineConfig, designer: rayon::ThreadPool) -> Result<Self, String> {
        let designer = Arc::new(designer);
        Ok(Self {
            entries: RwLock::new(Entries::default()),
            inline: InlineDesigns::new(config, Arc::clone(&designer))?,
            max_horizon: config.limits.max_horizon,
            designer,
            startup_budget: config.startup_design_budget,
        })
    }

    /// [`crate::Engine::load_problems_listing_skipped`].
    pub(crate) fn load_problems(&self, path: &Path) -> Result<Loaded, EngineError> {
        let io = |path: &Path, e: std::io::Error| EngineError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let is_dir = path.is_dir();
        let files = if is_dir {
            let mut files = Vec::new();
            for entry in std::fs::read_dir(path).map_err(|e| io(path, e))? {
                let file = entry.map_err(|e| io(path, e))?.path();
                let is_spec = file.extension().is_some_and(|e| {
                    e.eq_ignore_ascii_case("json") || e.eq_ignore_ascii_case("toml")
                });
                if is_spec && file.is_file() {
                    files.push(file);
                }
            }
            files.sort();
            files
        } else {
            std::fs::metadata(path).map_err(|e| io(path, e))?;
            vec![path.to_owned()]
        };
        let mut designs = Vec::new();
        let mut skipped = Vec::new();
        for file in files {
            let text = std::fs::read_to_string(&file).map_err(|e| io(&file, e))?;
            if let Some(reason) = spec_files::not_a_spec(&file, &text) {
                if !is_dir {
                    return Err(EngineError::NotASpec { path: file, reason });
                }
                skipped.push(Skipped { path: file, reason });
                continue;
            }
            let is_toml = file
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("toml"));
            let spec = if is_toml {
                ProblemSpec::from_toml(&text)
            } else {
                ProblemSpec::from_json(&text)
            }
            .map_err(|error| EngineError::Spec {
                path: file.clone(),
                error,
            })?;
            let name = format!("{} ({})", spec.name, file.display());
            let budget = Budget::of(self.startup_budget);
            let design = Design::within(spec, &budget)
                .map_err(|error| EngineError::Design { name, error })?;
            designs.push(design);
        }
        if designs.is_empty() {
            return Err(EngineError::NoProblems {
                path: path.to_owned(),
                skipped: skipped
                    .iter()
                    .map(|s: &Skipped| {
                        s.path
                            .file_name()
                            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
                    })
                    .collect(),
            });
        }
        Ok(Loaded {
            names: self.insert(designs)?,
            skipped,
        })
    }

    pub(crate) fn insert(&self, designs: Vec<Design>) -> Result<Vec<String>, EngineError> {
        let max_horizon = self.max_horizon;
        self.insert_entries(
            designs
                .into_iter()
                .map(|design| Entry::designed(Problem::new(design, max_horizon)))
                .collect(),
        )
    }

    /// Registers specs to be designed on first use (see the module docs).
    pub(crate) fn insert_lazy(&self, specs: Vec<ProblemSpec>) -> Result<Vec<String>, EngineError> {
        let max_horizon = self.max_horizon;
        self.insert_entries(
            specs
                .into_iter()
                .map(|spec| Entry::lazy(spec, max_horizon, Arc::clone(&self.designer)))
                .collect(),
        )
    }

    fn insert_entries(&self, entries: Vec<Entry>) -> Result<Vec<String>, EngineError> {
        let mut registry = self.entries.write().unwrap_or_else(PoisonError::into_inner);
        let mut names: Vec<String> = Vec::new();
        for entry in &entries {
            let name = &entry.name;
            if registry.by_name.contains_key(name) || names.contains(name) {
                return Err(EngineError::Duplicate { name: name.clone() });
            }
            names.push(name.clone());
        }
        for entry in entries {
            let index = registry.order.len();
            registry.by_name.insert(entry.name.clone(), index);
            registry.order.push(Arc::new(entry));
        }
        Ok(names)
    }

    /// [`crate::Engine::design_all`].
    pub(crate) fn design_all(&self) -> Vec<String> {
        let entries: Vec<Arc<Entry>> = self
            .entries
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .order
            .clone();
        entries.iter().filter_map(|e| e.get().err()).collect()
    }

    pub(crate) fn names(&self) -> Vec<String> {
        let registry = self.entries.read().unwrap_or_else(PoisonError::into_inner);
        registry.order.iter().map(|p| p.name.clone()).collect()
    }

    pub(crate) fn problem(&self, name: &str) -> Option<Arc<Entry>> {
        let registry = self.entries.read().unwrap_or_else(PoisonError::into_inner);
        registry
            .by_name
            .get(name)
            .map(|&i| Arc::clone(&registry.order[i]))
    }

    /// [`crate::Engine::problems`].
    pub(crate) fn problems(&self) -> ProblemsResponse {
        let registry = self.entries.read().unwrap_or_else(PoisonError::into_inner);
        ProblemsResponse {
            problems: registry.order.iter().map(|e| e.summary.clone()).collect(),
        }
    }

    /// [`crate::Engine::design`].
    pub(crate) fn design(&self, name: &str) -> Option<Arc<Design>> {
        let problem = self.problem(name)?.get().ok()?;
        Some(Arc::clone(&problem.design))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn designer() -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
    }

    #[test]
    fn designs_run_outside_the_pool_whose_worker_waits_for_them() {
        let (worker, job) = designer().install(|| {
            let worker = rayon::current_thread_index();
            (worker, apart(rayon::current_thread_index).unwrap())
        });
        assert!(worker.is_some());
        // Not a worker of any pool: its rayon work goes to the global pool, and the
        // engine's worker runs no other job meanwhile.
        assert_eq!(job, None);
        let panicked = std::panic::catch_unwind(|| apart(|| panic!("design failed")));
        assert!(panicked.is_err(), "a panic reaches the caller");
    }
}
