//! The request handler behind HTTP and Lambda: its configuration and the entry points of
//! a solve. The problem registry and spec loading are in [`crate::registry`], the
//! scheduling of a request's horizons in [`crate::schedule`], the solver choice in
//! [`crate::solvers`].

use std::fmt;
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use mpc_protocol::{ProblemRef, ProblemsResponse, SolveRequest, SolveResponse, code};
use plant_model::{Design, catalog};

use crate::config::EngineConfig;
use crate::designs::Waiting;
use crate::error::{ApiError, EngineError};
use crate::lanes::{Lane, Lanes};
use crate::registry::{Entry, Loaded, Problem, Registry};
use crate::schedule::{micros, solve_horizons};

struct Inner {
    config: EngineConfig,
    registry: Registry,
    lanes: Lanes,
}

/// The MPC function's handler: `Clone + Send + Sync`, cheap to clone (an `Arc` inside).
///
/// Problems are designed once (LQR, terminal set): specs from files when loaded, the
/// catalog on first use or by [`Engine::design_all`]; per (problem, N) the solvers are
/// built on first use and reused for every reference afterwards, so a request only pays
/// for its solves.
#[derive(Clone)]
pub struct Engine {
    inner: Arc<Inner>,
}

impl fmt::Debug for Engine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Engine")
            .field("config", &self.inner.config)
            .field("threads", &self.inner.lanes.workers.threads)
            .field("problems", &self.inner.registry.names())
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// An engine with the built-in problems ([`plant_model::catalog::NAMES`]) loaded,
    /// each designed on first use ([`crate::registry`]; [`Engine::design_all`] designs
    /// them all now).
    ///
    /// # Errors
    ///
    /// [`EngineError::Config`] for invalid limits or solver settings.
    pub fn with_catalog(config: EngineConfig) -> Result<Self, EngineError> {
        let engine = Self::empty(config)?;
        let mut specs = Vec::new();
        for name in catalog::NAMES {
            let spec = catalog::get(name)
                .ok_or_else(|| EngineError::Config(format!("catalog entry {name} is invalid")))?;
            specs.push(spec);
        }
        engine.inner.registry.insert_lazy(specs)?;
        Ok(engine)
    }

    /// An engine without any problem loaded.
    ///
    /// # Errors
    ///
    /// [`EngineError::Config`] for invalid limits or solver settings, or if the worker
    /// threads cannot be started.
    pub fn empty(config: EngineConfig) -> Result<Self, EngineError> {
        config.clarabel.validate().map_err(EngineError::Config)?;
        config.riccati.validate().map_err(EngineError::Config)?;
        if config.limits.max_horizon == 0 {
            return Err(EngineError::Config("max_horizon must be at least 1".into()));
        }
        if config.limits.max_horizons == 0 {
            return Err(EngineError::Config(
                "max_horizons must be at least 1".into(),
            ));
        }
        let threads = EngineConfig::worker_threads(config.threads);
        let designer = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("mpc-design-{i}"))
            .build()
            .map_err(|e| EngineError::Config(format!("cannot start design threads: {e}")))?;
        Ok(Self {
            inner: Arc::new(Inner {
                lanes: Lanes::new(&config)?,
                registry: Registry::new(&config, designer).map_err(EngineError::Config)?,
                config,
            }),
        })
    }

    /// Worker threads for the horizons of a request.
    #[must_use]
    pub fn threads(&self) -> usize {
        self.inner.lanes.workers.threads
    }

    /// The configuration this engine was built with.
    #[must_use]
    pub fn config(&self) -> &EngineConfig {
        &self.inner.config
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
    /// `received` (when the request arrived, before it was read and parsed). The calling
    /// thread waits for an inline spec's design and, on a heavy request, for the heavy
    /// lane ([`crate::lanes`]).
    ///
    /// # Errors
    ///
    /// As [`Engine::solve`].
    pub fn solve_since(
        &self,
        request: &SolveRequest,
        received: Instant,
    ) -> Result<SolveResponse, ApiError> {
        let problem = match self.resolve(request)? {
            Resolved::Named(entry) => entry_problem(&entry)?,
            Resolved::Inline(waiting) => waiting.wait()?,
        };
        let lane = self.inner.lanes.of(&problem.design.spec, &request.horizons);
        let _ticket = lane.admit()?;
        let solve = || self.solve_problem(&problem, lane, request, received, &|| false);
        if Arc::ptr_eq(lane, &self.inner.lanes.workers) {
            // On the caller's thread and the workers, as the horizons always ran.
            solve()
        } else {
            lane.pool.install(solve)
        }
    }

    /// As [`Engine::solve_since`] without blocking the caller: an inline design is awaited
    /// (holding no thread), then the solve runs on its lane's threads ([`crate::lanes`]).
    /// Dropping the future (a server-side timeout, a client gone) withdraws the request:
    /// its design is cancelled if nobody else waits for it, and its horizons not yet
    /// started are skipped.
    pub(crate) async fn solve_async(
        &self,
        request: SolveRequest,
        received: Instant,
    ) -> Result<SolveResponse, ApiError> {
        let lanes = &self.inner.lanes;
        let (problem, lane) = match self.resolve(&request)? {
            Resolved::Named(entry) => {
                let lane = entry
                    .spec()
                    .map_or(&lanes.workers, |spec| lanes.of(spec, &request.horizons));
                (Err(entry), Arc::clone(lane))
            }
            Resolved::Inline(waiting) => {
                let problem = waiting.wait_async().await?;
                let lane = Arc::clone(lanes.of(&problem.design.spec, &request.horizons));
                (Ok(problem), lane)
            }
        };
        let ticket = lane.admit()?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        let engine = self.clone();
        let on = Arc::clone(&lane);
        let job = move || {
            let _ticket = ticket;
            let run = || -> Result<SolveResponse, ApiError> {
                let problem = match problem {
                    Ok(problem) => problem,
                    // A catalog problem is designed here on first use (trusted, once).
                    Err(entry) => entry_problem(&entry)?,
                };
                engine.solve_problem(&problem, &on, &request, received, &|| tx.is_closed())
            };
            // A panic must not take the worker thread (rayon aborts on an uncaught one).
            let result = std::panic::catch_unwind(AssertUnwindSafe(run));
            let _ = tx.send(result);
        };
        lane.pool.spawn_fifo(job);
        match rx.await {
            Ok(Ok(result)) => result,
            Ok(Err(_)) | Err(_) => Err(ApiError::new(
                500,
                code::INTERNAL,
                "the solve failed unexpectedly (a bug); the request itself may be fine",
            )),
        }
    }

    /// The problem a request names, or the inline spec's design to wait for.
    fn resolve(&self, request: &SolveRequest) -> Result<Resolved, ApiError> {
        match request.problem_ref()? {
            ProblemRef::Named(name) => self
                .inner
                .registry
                .problem(name)
                .map(Resolved::Named)
                .ok_or_else(|| {
                    ApiError::new(
                        404,
                        code::UNKNOWN_PROBLEM,
                        format!(
                            "unknown problem {name:?}; loaded: {}",
                            self.inner.registry.names().join(", ")
                        ),
                    )
                }),
            ProblemRef::Inline(spec) => self
                .inner
                .registry
                .inline
                .request(spec)
                .map(Resolved::Inline),
        }
    }

    /// Validates the request against `problem` and solves its horizons on `lane`;
    /// once `cancelled` returns true (the client is gone), the horizons not yet started
    /// are skipped instead of solved.
    fn solve_problem(
        &self,
        problem: &Problem,
        lane: &Lane,
        request: &SolveRequest,
        received: Instant,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<SolveResponse, ApiError> {
        // A linear problem has no use for `initial_inputs`: only their size is bounded.
        let valid = if problem.design.spec.dynamics.is_some() {
            request.validate(problem.dims, self.inner.config.limits)?
        } else {
            request.validate_linear(problem.dims, self.inner.config.limits)?
        };
        let eq = match valid.reference() {
            None => problem.design.origin(),
            Some(r) => problem
                .design
                .reference_equilibrium(r)
                .map_err(|e| ApiError::new(422, code::INVALID_REFERENCE, reference_message(&e)))?,
        };
        let target = problem.shape.target(&eq);
        let results = solve_horizons(
            &lane.pool,
            lane.threads,
            &self.inner.config,
            problem,
            &target,
            &valid,
            received,
            cancelled,
        );
        Ok(SolveResponse {
            request_id: valid.request_id().map(str::to_owned),
            seq: valid.seq(),
            problem: problem.name.clone(),
            fingerprint: Some(problem.fingerprint.clone()),
            results,
            total_time_us: micros(received.elapsed()),
        })
    }

    /// Loads the specs in a file, or in every `.json` and `.toml` file of a directory
    /// (sorted by file name, not recursive) that is a spec, and returns their names. A
    /// directory's files that are not specs (harness scenarios, other documents: the rule
    /// is [`crate::spec_files`]'s) are skipped; [`Engine::load_problems_listing_skipped`]
    /// names them. Either all specs load or none does; each is designed now, so that a
    /// bad spec fails here.
    ///
    /// # Errors
    ///
    /// The first file that cannot be read, parsed or designed, naming it; a file given by
    /// name that is not a spec; a directory without specs; a name that is already loaded.
    pub fn load_problems(&self, path: &Path) -> Result<Vec<String>, EngineError> {
        Ok(self.load_problems_listing_skipped(path)?.names)
    }

    /// [`Engine::load_problems`], with the files of a directory it skipped and why.
    ///
    /// # Errors
    ///
    /// As [`Engine::load_problems`].
    pub fn load_problems_listing_skipped(&self, path: &Path) -> Result<Loaded, EngineError> {
        self.inner.registry.load_problems(path)
    }

    /// Designs every problem that is not designed yet (in load order), so that no later
    /// request waits for a design. Returns the design errors, if any (the catalog has
    /// none: its tests design every entry).
    pub fn design_all(&self) -> Vec<String> {
        self.inner.registry.design_all()
    }

    /// Names and summaries of the loaded problems, in load order (catalog first).
    #[must_use]
    pub fn problems(&self) -> ProblemsResponse {
        self.inner.registry.problems()
    }

    /// The design of a loaded problem (designed now if it was not yet; `None` also if
    /// its design fails).
    #[must_use]
    pub fn design(&self, name: &str) -> Option<Arc<Design>> {
        self.inner.registry.design(name)
    }
}

/// What a request names: a registered problem, or an inline spec's design.
enum Resolved {
    Named(Arc<Entry>),
    Inline(Waiting),
}

/// A registered problem's design (designed now on first use), or 500 if it has none.
fn entry_problem(entry: &Entry) -> Result<Arc<Problem>, ApiError> {
    entry
        .get()
        .map_err(|e| ApiError::new(500, code::INTERNAL, format!("cannot design {e}")))
}

/// An `invalid_reference` message: the design's, which names `reference` itself in most
/// cases ("reference has 2 entries, ..."), else with `reference: ` before it.
fn reference_message(e: &plant_model::ReferenceError) -> String {
    let message = e.to_string();
    if message.starts_with("reference") {
        message
    } else {
        format!("reference: {message}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SolverKind;
    use crate::schedule::{chains, schedule};
    use mpc_protocol::Limits;
    use mpc_protocol::Status;
    use plant_model::{Design, ProblemSpec};
    use std::time::Duration;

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
    fn warm_chains_deal_the_sorted_horizons_in_turn() {
        let horizons = [20, 6, 10, 7, 1];
        // Sorted: 1 (4), 6 (1), 7 (3), 10 (2), 20 (0).
        let up = schedule(&horizons, true);
        assert_eq!(chains(&horizons, &up, 2), [vec![4, 3, 0], vec![1, 2]]);
        assert_eq!(chains(&horizons, &up, 1), [vec![4, 1, 3, 2, 0]]);
        assert_eq!(chains(&horizons, &up, 9), [[4], [1], [3], [2], [0]]);
        let down = schedule(&horizons, false);
        assert_eq!(chains(&horizons, &down, 2), [vec![0, 3, 4], vec![2, 1]]);
        // 0: every horizon alone, in the schedule's order.
        assert_eq!(chains(&horizons, &down, 0), [[0], [2], [3], [1], [4]]);
        assert!(chains(&[], &[], 2).is_empty());
    }

    #[test]
    fn the_binary_runs_no_more_warm_chains_than_worker_threads() {
        assert_eq!(EngineConfig::binary_warm_chains(1), 1);
        assert_eq!(EngineConfig::binary_warm_chains(2), 2);
        assert_eq!(EngineConfig::binary_warm_chains(8), 2);
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        assert_eq!(EngineConfig::worker_threads(0), cores);
        assert_eq!(EngineConfig::binary_warm_chains(0), cores.min(2));
    }

    /// The 17-horizon request near the constraints, every horizon solved, on an engine
    /// with `threads` workers and `warm_chains` chains.
    fn near_request_on(threads: usize, warm_chains: usize) -> SolveResponse {
        let engine = Engine::with_catalog(EngineConfig {
            threads,
            warm_chains,
            ..EngineConfig::default()
        })
        .unwrap();
        // Horizons 6..22, and 14 once more.
        let horizons = (6..=22).chain([14]).collect();
        let mut req = request("ball-and-beam", vec![-0.3, 0.2, 0.05], horizons);
        req.reference = Some(vec![0.47, 0.0, 0.0]);
        engine.solve(&req).unwrap()
    }

    #[test]
    fn warm_chains_answer_like_cold_starts_in_fewer_iterations_whatever_the_threads() {
        let cold = near_request_on(1, 0);
        let warm = near_request_on(1, 2);
        let iterations = |r: &SolveResponse| r.results.iter().map(|h| h.iterations).sum::<u32>();
        for (w, c) in warm.results.iter().zip(&cold.results) {
            assert_eq!((w.horizon, w.status), (c.horizon, c.status));
            assert_eq!(w.status, Status::Optimal, "N = {}", w.horizon);
            let (wu, cu) = (w.inputs.as_ref().unwrap(), c.inputs.as_ref().unwrap());
            for (a, b) in wu.iter().flatten().zip(cu.iter().flatten()) {
                assert!((a - b).abs() < 1e-6, "N = {}: {a} vs {b}", w.horizon);
            }
        }
        assert!(
            iterations(&warm) * 4 < iterations(&cold) * 3,
            "warm {} vs cold {} iterations",
            iterations(&warm),
            iterations(&cold)
        );
        // A horizon asked for twice is solved once.
        assert_eq!(warm.results[17].inputs, warm.results[8].inputs);
        assert_eq!(warm.results[17].horizon, 14);
        // The answer depends on the chains, not on the threads that run them.
        let strip = |mut r: SolveResponse| {
            for h in &mut r.results {
                h.solve_time_us = 0;
            }
            r.total_time_us = 0;
            r
        };
        assert_eq!(strip(near_request_on(2, 2)), strip(warm));
    }

    #[test]
    fn every_reference_is_served_by_the_same_pooled_solvers() {
        for solver in [SolverKind::Riccati, SolverKind::Clarabel] {
            let e = Engine::with_catalog(EngineConfig {
                solver,
                threads: 1,
                ..EngineConfig::default()
            })
            .unwrap();
            let problem = e
                .inner
                .registry
                .problem("ball-and-beam")
                .unwrap()
                .get()
                .unwrap();
            for r in [0.52, -0.3, 0.1, 0.45, 0.0] {
                let req = SolveRequest {
                    reference: Some(vec![r, 0.0, 0.0]),
                    ..request("ball-and-beam", vec![0.1, 0.0, 0.0], vec![6, 9])
                };
                let response = e.solve(&req).unwrap();
                assert!(response.results.iter().all(|r| r.status == Status::Optimal));
            }
            // One solver set per horizon, whatever the number of references.
            for horizon in [6usize, 9] {
                assert_eq!(
                    problem.pools[horizon - 1].lock().unwrap().len(),
                    1,
                    "{solver}"
                );
            }
            assert_eq!(problem.pools[6].lock().unwrap().len(), 0);
        }
    }

    #[test]
    fn the_catalog_is_designed_on_first_use() {
        let e = Engine::with_catalog(EngineConfig {
            threads: 1,
            ..EngineConfig::default()
        })
        .unwrap();
        // Listed (from the specs) before any design.
        let listed: Vec<String> = e.problems().problems.into_iter().map(|p| p.name).collect();
        assert_eq!(listed, catalog::NAMES);
        let undesigned = |name: &str| {
            e.inner
                .registry
                .problem(name)
                .unwrap()
                .problem
                .get()
                .is_none()
        };
        assert!(catalog::NAMES.iter().all(|name| undesigned(name)));
        // A request designs only the problem it names.
        let response = e
            .solve(&request("paper-example", vec![3.0, 0.15], vec![9]))
            .unwrap();
        assert_eq!(response.results[0].status, Status::Optimal);
        assert!(!undesigned("paper-example"));
        assert!(undesigned("ball-and-beam"));
        // design_all designs the rest, and the designs are those of Design::new.
        assert!(e.design_all().is_empty());
        assert!(catalog::NAMES.iter().all(|name| !undesigned(name)));
        let eager = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
        let lazy = e.design("ball-and-beam").unwrap();
        assert_eq!(lazy.k, eager.k);
        assert_eq!(
            lazy.terminal.as_ref().map(|t| t.h.clone()),
            eager.terminal.as_ref().map(|t| t.h.clone())
        );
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
        assert!(
            err.message
                .starts_with("reference is not an equilibrium of the model"),
            "{}",
            err.message
        );
    }

    #[test]
    fn reference_messages_name_the_reference_once() {
        use plant_model::ReferenceError;
        assert_eq!(
            reference_message(&ReferenceError::NonFinite(1)),
            "reference[1] is not a finite number"
        );
        assert_eq!(
            reference_message(&ReferenceError::Dimension { got: 2, want: 3 }),
            "reference has 2 entries, the problem has 3 states"
        );
        let fixed = reference_message(&ReferenceError::FirstStateFixed);
        assert!(fixed.starts_with("reference: the first state"), "{fixed}");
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
        assert_eq!(e.inner.registry.inline.cached_count(), 1);
        e.solve(&inline).unwrap();
        assert_eq!(e.inner.registry.inline.cached_count(), 1);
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
        std::fs::write(
            dir.join("c-scenario.toml"),
            "name = \"s\"\nproblem = \"from-json\"\nduration_s = 1.0\n[plant]\nx0 = [0.0, 0.0]\n",
        )
        .unwrap();

        let e = engine();
        let loaded = e.load_problems_listing_skipped(&dir).unwrap();
        assert_eq!(loaded.names, ["from-json", "from-toml"]);
        assert_eq!(loaded.skipped.len(), 1);
        assert_eq!(loaded.skipped[0].path, dir.join("c-scenario.toml"));
        assert!(loaded.skipped[0].reason.contains("harness scenario"));
        let err = e.load_problems(&dir.join("c-scenario.toml")).unwrap_err();
        assert!(matches!(err, EngineError::NotASpec { .. }), "{err}");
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
