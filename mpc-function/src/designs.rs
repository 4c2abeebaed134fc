//! The designs of inline specs: cached by spec, designed once on design threads of their
//! own within a time budget, waited for without holding a solve worker, and cancelled
//! when nobody waits for them any more.
//!
//! An inline spec is a program the function runs for anyone who can reach it: its design
//! (LQR, terminal set, the robust enclosure of a nonlinear model) can cost seconds or
//! hours for a few kilobytes of input. So:
//!
//! - **Refused at once when hopeless.** Before a design is queued, the least work its
//!   terminal set needs ([`plant_model::Design::work_floor`]) is compared with what the
//!   budget allows (see [`EngineConfig::inline_design_budget`]).
//! - **A budget.** Each design gets [`EngineConfig::inline_design_budget`] from when it
//!   starts; past it the design stops (its checks are between LPs and boxes, see
//!   [`plant_model::budget`]) and the spec is answered 422 `invalid_spec`, a refusal that
//!   is cached like any design error, so the same spec costs nothing the next time.
//! - **Cancelled when nobody waits.** Every request of a spec holds a `Waiting` while
//!   it waits; when none has waited for `ABANDON_GRACE` (250 ms: a client that gives
//!   each request up at its deadline and asks again the next sample, as the FMU does,
//!   keeps its design going) after the last one was dropped (its client got the
//!   server-side timeout or went away), the design stops at its next check and is
//!   forgotten (not cached: a later request may find the server less busy).
//! - **Its own threads and a bounded queue.** [`EngineConfig::design_threads`] threads
//!   take designs from a queue of at most [`EngineConfig::design_queue`]; beyond, a new
//!   spec is answered 503 `overloaded` at once. The places are counted (designs running
//!   or queued, at most threads plus queue), so an idle thread always takes a new spec,
//!   even with a queue of 0. The waiting requests hold no worker
//!   thread (the HTTP layer awaits the design), so solves of loaded problems go on.

use std::num::NonZeroUsize;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use lru::LruCache;
use mpc_protocol::code;
use plant_model::{Budget, Design, DesignError, Exhausted, ProblemSpec};

use crate::config::EngineConfig;
use crate::error::ApiError;
use crate::registry::Problem;

/// What a request of an inline spec gets: the problem, or why it has none.
pub(crate) type Outcome = Result<Arc<Problem>, ApiError>;

/// 422 `invalid_spec` naming the problem with an inline spec.
pub(crate) fn invalid_spec(message: &dyn std::fmt::Display) -> ApiError {
    ApiError::new(
        422,
        code::INVALID_SPEC,
        format!("invalid inline spec: {message}"),
    )
}

/// One inline spec's design: pending until a design thread finishes it, then kept (in
/// the cache, when it has one).
#[derive(Default)]
pub(crate) struct Cell {
    result: Mutex<Option<Outcome>>,
    /// Wakes the blocking waiters.
    ready: Condvar,
    /// Wakes the async waiters.
    notify: tokio::sync::Notify,
    /// How many requests wait for it ([`Waiting`]).
    waiters: AtomicUsize,
    /// When the last waiting request left, while none waits.
    left: Mutex<Option<Instant>>,
}

/// How long a design goes on after its last waiting request left: a client whose
/// requests time out before the design is done and that asks again every sample (the
/// FMU: 20 Hz, each request given up at its deadline) keeps one design going instead of
/// cancelling and restarting it forever.
pub(crate) const ABANDON_GRACE: Duration = Duration::from_millis(250);

impl Cell {
    fn get(&self) -> Option<Outcome> {
        self.result
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    fn finish(&self, outcome: Outcome) {
        *self.result.lock().unwrap_or_else(PoisonError::into_inner) = Some(outcome);
        self.ready.notify_all();
        self.notify.notify_waiters();
    }

    /// No request has waited for it for [`ABANDON_GRACE`].
    fn abandoned(&self) -> bool {
        let left = *self.left.lock().unwrap_or_else(PoisonError::into_inner);
        self.waiters.load(Ordering::Acquire) == 0
            && left.is_some_and(|t| t.elapsed() >= ABANDON_GRACE)
    }
}

/// A request waiting for an inline design; dropping it withdraws the request (the last
/// one withdrawn cancels the design).
pub(crate) struct Waiting(Arc<Cell>);

impl Waiting {
    fn new(cell: Arc<Cell>) -> Self {
        let mut left = cell.left.lock().unwrap_or_else(PoisonError::into_inner);
        cell.waiters.fetch_add(1, Ordering::AcqRel);
        *left = None;
        drop(left);
        Self(cell)
    }

    /// Blocks the calling thread until the design is done.
    pub(crate) fn wait(self) -> Outcome {
        let mut result = self.0.result.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            if let Some(outcome) = result.as_ref() {
                return outcome.clone();
            }
            result = self
                .0
                .ready
                .wait(result)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }

    /// Waits for the design without blocking a thread.
    pub(crate) async fn wait_async(self) -> Outcome {
        loop {
            let mut notified = std::pin::pin!(self.0.notify.notified());
            // Registered before the check, so a finish in between is not missed.
            notified.as_mut().enable();
            if let Some(outcome) = self.0.get() {
                return outcome;
            }
            notified.await;
        }
    }
}

impl Drop for Waiting {
    fn drop(&mut self) {
        let mut left = self.0.left.lock().unwrap_or_else(PoisonError::into_inner);
        if self.0.waiters.fetch_sub(1, Ordering::AcqRel) == 1 {
            *left = Some(Instant::now());
        }
    }
}

/// A design to run: the spec, its cell, and its key in the cache (if cached).
struct Job {
    spec: ProblemSpec,
    cell: Arc<Cell>,
    key: Option<String>,
}

/// What the design threads share with the front.
struct Shared {
    /// Inline specs by their canonical JSON text, least recently used evicted (`None`
    /// when the cache is off).
    cache: Mutex<Option<LruCache<String, Arc<Cell>>>>,
    budget: Duration,
    max_horizon: u32,
    /// The pool the designs' LPs run on.
    designer: Arc<rayon::ThreadPool>,
    /// Designs running or queued, at most `places`.
    taken: AtomicUsize,
    /// Design threads plus [`EngineConfig::design_queue`].
    places: usize,
}

impl Shared {
    /// Drops `cell` from the cache (if it is still the one under `key`).
    fn forget(&self, key: Option<&String>, cell: &Arc<Cell>) {
        let mut cache = self.cache.lock().unwrap_or_else(PoisonError::into_inner);
        if let (Some(cache), Some(key)) = (cache.as_mut(), key) {
            if cache.peek(key).is_some_and(|c| Arc::ptr_eq(c, cell)) {
                cache.pop(key);
            }
        }
    }

    fn run(&self, job: Job) {
        let Job { spec, cell, key } = job;
        let cancelled = || {
            ApiError::new(
                503,
                code::OVERLOADED,
                "the design of this inline spec was cancelled: no request waited for it any more",
            )
        };
        if cell.abandoned() {
            // Every request of it was answered (timed out) while it was queued.
            self.forget(key.as_ref(), &cell);
            cell.finish(Err(cancelled()));
            return;
        }
        let watched = Arc::clone(&cell);
        let budget = Budget::of(self.budget).cancelled_by(move || watched.abandoned());
        let designed = std::panic::catch_unwind(AssertUnwindSafe(|| {
            self.designer.install(|| Design::within(spec, &budget))
        }));
        let outcome = match designed {
            Ok(Ok(design)) => Ok(Arc::new(Problem::new(design, self.max_horizon))),
            Ok(Err(DesignError::Budget(Exhausted::Cancelled))) => {
                self.forget(key.as_ref(), &cell);
                Err(cancelled())
            }
            Ok(Err(DesignError::Budget(spent @ Exhausted::Deadline { .. }))) => {
                Err(invalid_spec(&format_args!(
                    "{spent} (--inline-design-budget-ms); a spec this costly belongs in --problems, designed at start-up"
                )))
            }
            Ok(Err(e)) => Err(invalid_spec(&e)),
            Err(_) => {
                self.forget(key.as_ref(), &cell);
                Err(ApiError::new(
                    500,
                    code::INTERNAL,
                    "the design of the inline spec failed unexpectedly (a bug)",
                ))
            }
        };
        cell.finish(outcome);
    }
}

/// The inline designs of an engine: cache, queue and design threads.
pub(crate) struct InlineDesigns {
    shared: Arc<Shared>,
    /// The queue of designs not started yet (bounded by [`Shared::places`]); the design
    /// threads end when it is dropped.
    queue: Sender<Job>,
    max_inline_states: usize,
}

impl InlineDesigns {
    /// Starts [`EngineConfig::design_threads`] design threads whose LPs run on
    /// `designer`.
    ///
    /// # Errors
    ///
    /// A message when a thread cannot be started.
    pub(crate) fn new(
        config: &EngineConfig,
        designer: Arc<rayon::ThreadPool>,
    ) -> Result<Self, String> {
        let (queue, jobs) = std::sync::mpsc::channel();
        let threads = config.design_threads.max(1);
        let shared = Arc::new(Shared {
            cache: Mutex::new(NonZeroUsize::new(config.inline_cache).map(LruCache::new)),
            budget: config.inline_design_budget,
            max_horizon: config.limits.max_horizon,
            designer,
            taken: AtomicUsize::new(0),
            places: threads.saturating_add(config.design_queue),
        });
        let jobs = Arc::new(Mutex::new(jobs));
        for i in 0..threads {
            let (shared, jobs) = (Arc::clone(&shared), Arc::clone(&jobs));
            std::thread::Builder::new()
                .name(format!("mpc-inline-design-{i}"))
                .spawn(move || design_thread(&shared, &jobs))
                .map_err(|e| format!("cannot start design threads: {e}"))?;
        }
        Ok(Self {
            shared,
            queue,
            max_inline_states: config.max_inline_states,
        })
    }

    /// How many inline specs are cached.
    #[cfg(test)]
    pub(crate) fn cached_count(&self) -> usize {
        self.shared
            .cache
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_ref()
            .map_or(0, LruCache::len)
    }

    /// The design of an inline spec to wait for: cached, being designed, or queued now.
    ///
    /// # Errors
    ///
    /// 422 `invalid_spec` for a spec that does not parse, is too large, or whose design
    /// cannot fit its budget; 503 `overloaded` when the queue is full.
    pub(crate) fn request(&self, value: &serde_json::Value) -> Result<Waiting, ApiError> {
        // Keyed by the spec's JSON text as parsed (keys sorted, no spacing), computed
        // outside the lock; a spec without one is designed and not cached.
        let key = serde_json::to_string(value).ok();
        if let Some(cell) = key.as_ref().and_then(|key| self.cached(key)) {
            return Ok(cell);
        }
        // Invalid and hopeless specs are answered without taking a place in the cache.
        let spec = self.parse(value)?;
        let cell = Arc::new(Cell::default());
        let waiting = {
            let mut cache = self
                .shared
                .cache
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            if let (Some(cache), Some(key)) = (cache.as_mut(), key.as_ref()) {
                if let Some(theirs) = cache.get(key) {
                    // Queued by another request meanwhile.
                    return Ok(Waiting::new(Arc::clone(theirs)));
                }
                cache.put(key.clone(), Arc::clone(&cell));
            }
            Waiting::new(Arc::clone(&cell))
        };
        let job = Job {
            spec,
            cell: Arc::clone(&cell),
            key: key.clone(),
        };
        let places = self.shared.places;
        let admitted = self
            .shared
            .taken
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |taken| {
                (taken < places).then_some(taken + 1)
            })
            .is_ok();
        let sent = admitted && self.queue.send(job).is_ok();
        if admitted && !sent {
            self.shared.taken.fetch_sub(1, Ordering::AcqRel);
        }
        if sent {
            return Ok(waiting);
        }
        self.shared.forget(key.as_ref(), &cell);
        Err(ApiError::new(
            503,
            code::OVERLOADED,
            "too many inline specs are being designed (--design-queue); try again later, or load the spec with --problems",
        ))
    }

    fn cached(&self, key: &String) -> Option<Waiting> {
        let mut cache = self
            .shared
            .cache
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        // Counted as waiting under the lock, so that the design cannot see it abandoned
        // between the lookup and the count.
        cache
            .as_mut()
            .and_then(|cache| cache.get(key).map(|c| Waiting::new(Arc::clone(c))))
    }

    /// An inline spec, parsed, within [`EngineConfig::max_inline_states`], and with a
    /// design that can fit the budget.
    fn parse(&self, value: &serde_json::Value) -> Result<ProblemSpec, ApiError> {
        let spec = ProblemSpec::from_json_value(value).map_err(|e| invalid_spec(&e))?;
        let max_states = self.max_inline_states;
        if spec.states() > max_states {
            return Err(invalid_spec(&format!(
                "A: {} states, at most {max_states} are accepted in an inline spec (load larger problems with --problems)",
                spec.states()
            )));
        }
        let floor = Design::work_floor(&spec);
        let budget = self.shared.budget;
        if floor.time > budget {
            return Err(invalid_spec(&format!(
                "its design needs at least about {} ms ({}), more than the inline design budget of {} ms (--inline-design-budget-ms); load it with --problems",
                floor.time.as_millis(),
                floor.what,
                budget.as_millis()
            )));
        }
        Ok(spec)
    }
}

fn design_thread(shared: &Shared, jobs: &Mutex<Receiver<Job>>) {
    loop {
        // The lock is held only to take one job; the queue's sender closing ends it.
        let job = jobs.lock().unwrap_or_else(PoisonError::into_inner).recv();
        match job {
            Ok(job) => {
                shared.run(job);
                shared.taken.fetch_sub(1, Ordering::AcqRel);
            }
            Err(_) => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn designs(config: EngineConfig) -> InlineDesigns {
        let designer = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        InlineDesigns::new(&config, Arc::new(designer)).unwrap()
    }

    fn inline(name: &str) -> serde_json::Value {
        let mut spec = serde_json::to_value(plant_model::catalog::raw(name).unwrap()).unwrap();
        spec["name"] = format!("inline-{name}").into();
        spec
    }

    #[test]
    fn concurrent_requests_of_a_new_inline_spec_share_one_design() {
        let designs = designs(EngineConfig::default());
        let mut spec = inline("ball-and-beam");
        let barrier = std::sync::Barrier::new(4);
        let problems: Vec<Arc<Problem>> = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..4)
                .map(|_| {
                    scope.spawn(|| {
                        barrier.wait();
                        designs.request(&spec).unwrap().wait().unwrap()
                    })
                })
                .collect();
            workers.into_iter().map(|w| w.join().unwrap()).collect()
        });
        assert!(problems.iter().all(|p| Arc::ptr_eq(p, &problems[0])));
        assert_eq!(designs.cached_count(), 1);
        // A spec that parses but has no design (no state is weighted, so the LQR does
        // not stabilize the unstable ball) is answered 422, and the answer is kept.
        spec["Q"] = serde_json::json!([[0, 0, 0], [0, 0, 0], [0, 0, 0]]);
        let first = designs
            .request(&spec)
            .unwrap()
            .wait()
            .map(|_| ())
            .unwrap_err();
        assert_eq!(first.status, 422, "{first:?}");
        assert_eq!(designs.cached_count(), 2, "{first:?}");
        let second = designs
            .request(&spec)
            .unwrap()
            .wait()
            .map(|_| ())
            .unwrap_err();
        assert_eq!(first, second);
        // A spec that does not parse takes no place in the cache.
        spec["no_such_field"] = 1.into();
        let third = designs.request(&spec).map(|_| ()).unwrap_err();
        assert!(third.message.contains("no_such_field"), "{third:?}");
        assert_eq!(designs.cached_count(), 2);
    }

    #[test]
    fn without_a_cache_every_request_designs_its_spec() {
        let designs = designs(EngineConfig {
            inline_cache: 0,
            ..EngineConfig::default()
        });
        let spec = inline("paper-example");
        let a = designs.request(&spec).unwrap().wait().unwrap();
        let b = designs.request(&spec).unwrap().wait().unwrap();
        assert!(!Arc::ptr_eq(&a, &b));
        assert_eq!(designs.cached_count(), 0);
    }

    #[test]
    fn a_design_past_its_budget_is_refused_and_the_refusal_is_kept() {
        let designs = designs(EngineConfig {
            inline_design_budget: Duration::from_millis(100),
            ..EngineConfig::default()
        });
        let spec = test_support::linear_chain_spec(20);
        let started = Instant::now();
        let err = designs
            .request(&spec)
            .unwrap()
            .wait()
            .map(|_| ())
            .unwrap_err();
        let took = started.elapsed();
        assert_eq!(
            (err.status, err.code.as_str()),
            (422, code::INVALID_SPEC),
            "{err:?}"
        );
        assert!(err.message.contains("time budget of 100 ms"), "{err:?}");
        assert!(
            took < Duration::from_secs(1),
            "stopped soon after its budget: {took:?}"
        );
        // Asked again, the refusal is the cached one, at once.
        let started = Instant::now();
        let again = designs
            .request(&spec)
            .unwrap()
            .wait()
            .map(|_| ())
            .unwrap_err();
        assert_eq!(again, err);
        assert!(started.elapsed() < Duration::from_millis(50));
    }

    #[test]
    fn a_design_nobody_waits_for_is_cancelled_and_forgotten() {
        let designs = designs(EngineConfig {
            inline_design_budget: Duration::from_secs(600),
            design_threads: 1,
            ..EngineConfig::default()
        });
        let costly = test_support::linear_chain_spec(20);
        let waiting = designs.request(&costly).unwrap();
        assert_eq!(designs.cached_count(), 1);
        std::thread::sleep(Duration::from_millis(200));
        // The request is answered (here: withdrawn); the design stops at its next check
        // and the one design thread takes the next spec.
        drop(waiting);
        let started = Instant::now();
        let cheap = designs.request(&inline("paper-example")).unwrap().wait();
        assert!(cheap.is_ok());
        assert!(
            started.elapsed() < Duration::from_secs(1),
            "the cancelled design freed its thread: {:?}",
            started.elapsed()
        );
        assert_eq!(
            designs.cached_count(),
            1,
            "the cancelled design is not kept"
        );
    }

    #[test]
    fn a_full_design_queue_answers_overloaded_at_once() {
        let designs = designs(EngineConfig {
            inline_design_budget: Duration::from_secs(600),
            design_threads: 1,
            design_queue: 1,
            ..EngineConfig::default()
        });
        let running = designs
            .request(&test_support::linear_chain_spec(20))
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        let queued = designs
            .request(&test_support::linear_chain_spec(19))
            .unwrap();
        let err = designs
            .request(&test_support::linear_chain_spec(18))
            .map(|_| ())
            .unwrap_err();
        assert_eq!(
            (err.status, err.code.as_str()),
            (503, code::OVERLOADED),
            "{err:?}"
        );
        drop((running, queued));
    }

    #[test]
    fn without_a_queue_an_idle_thread_takes_the_first_spec_and_refuses_the_next() {
        // Places are counted, not a rendezvous with a thread: the first spec is taken
        // even before the design thread has started waiting for work.
        for _ in 0..20 {
            let designs = designs(EngineConfig {
                inline_design_budget: Duration::from_secs(600),
                design_threads: 1,
                design_queue: 0,
                ..EngineConfig::default()
            });
            let running = designs
                .request(&test_support::linear_chain_spec(20))
                .expect("an idle thread takes it");
            let err = designs
                .request(&test_support::linear_chain_spec(19))
                .map(|_| ())
                .unwrap_err();
            assert_eq!((err.status, err.code.as_str()), (503, code::OVERLOADED));
            drop(running);
        }
    }

    #[test]
    fn a_client_that_asks_again_every_sample_keeps_its_design_going() {
        // Each request is given up after 45 ms, the next comes 5 ms later, as the FMU's
        // requests at 20 Hz: the design (longer than one request) is not cancelled
        // between them, and the requests after it is done get it.
        let designs = designs(EngineConfig {
            inline_design_budget: Duration::from_secs(600),
            ..EngineConfig::default()
        });
        let spec = inline("ball-and-beam-nonlinear");
        let started = Instant::now();
        let outcome = loop {
            let waiting = designs.request(&spec).unwrap();
            std::thread::sleep(Duration::from_millis(45));
            if let Some(outcome) = waiting.0.get() {
                break outcome;
            }
            drop(waiting);
            std::thread::sleep(Duration::from_millis(5));
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "never designed"
            );
        };
        assert!(outcome.is_ok(), "{:?}", outcome.err());
    }
}
