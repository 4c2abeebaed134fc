//! Where a request's solves run: on the workers, or, when its work is large, on the heavy
//! lane, whose few threads and bounded queue keep costly requests from holding the
//! workers that cheap ones need.
//!
//! # The estimate
//!
//! A request's work is estimated from its problem and horizons before it is solved, in
//! units of about one floating-point multiply-add per interior-point iteration:
//!
//! ```text
//! work = Σ_N N (n + m)^3                                  every linear MPC
//!      + Σ_N N (n + m) · substeps · stages · |f|          a spec with dynamics (SQP)
//! ```
//!
//! over the distinct horizons `N` asked for, where `(n + m)^3` is a stage of the Riccati
//! recursion, `stages` the integrator's evaluations of `f` per sub-step (4 for RK4, 1 for
//! Euler) and `|f|` the length of `f`'s text (the size of its tapes). The ball and beam's
//! 17 horizons 6..22 are 1.5e4 units linear and 5.6e5 nonlinear (1.4e8 with
//! `substeps = 250`); 20 states and one input over the same horizons 2.2e6; 50 states at
//! N = 200 2.7e7. A request of at least [`EngineConfig::heavy_work`] (1e7 by default) is
//! heavy.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use mpc_protocol::code;
use plant_model::ProblemSpec;
use plant_model::dynamics::Method;

use crate::config::EngineConfig;
use crate::error::{ApiError, EngineError};

/// The estimated work of solving `horizons` of `spec` (module docs).
#[must_use]
pub(crate) fn work(spec: &ProblemSpec, horizons: &[u32]) -> f64 {
    let mut distinct: Vec<u32> = horizons.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    let stages: f64 = distinct.iter().map(|&n| f64::from(n)).sum();
    let width = (spec.states() + spec.inputs()) as f64;
    let mut work = stages * width.powi(3);
    if let Some(d) = &spec.dynamics {
        let integrator = d.integrator();
        let evaluations = match integrator.method {
            Method::Rk4 => 4.0,
            Method::Euler => 1.0,
        };
        let size: usize = d.f_text().iter().map(String::len).sum();
        work += stages * width * f64::from(integrator.substeps) * evaluations * size as f64;
    }
    work
}

/// A pool of solve threads, with a cap on the requests it holds (running or waiting).
pub(crate) struct Lane {
    pub(crate) pool: rayon::ThreadPool,
    pub(crate) threads: usize,
    /// Requests admitted and not yet finished.
    held: AtomicUsize,
    /// Most requests held at once (`usize::MAX`: no cap).
    cap: usize,
}

/// A request admitted to a lane; dropping it frees its place.
pub(crate) struct Ticket(Arc<Lane>);

impl Drop for Ticket {
    fn drop(&mut self) {
        self.0.held.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Lane {
    /// A lane of `threads` threads named `name-i`, holding at most `cap` requests.
    pub(crate) fn new(name: &'static str, threads: usize, cap: usize) -> Result<Self, EngineError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(move |i| format!("{name}-{i}"))
            .build()
            .map_err(|e| EngineError::Config(format!("cannot start {name} threads: {e}")))?;
        Ok(Self {
            pool,
            threads,
            held: AtomicUsize::new(0),
            cap,
        })
    }

    /// A place for one more request, or 503 `overloaded` when the lane is full.
    pub(crate) fn admit(self: &Arc<Self>) -> Result<Ticket, ApiError> {
        let admitted = self
            .held
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |held| {
                (held < self.cap).then_some(held + 1)
            })
            .is_ok();
        if admitted {
            Ok(Ticket(Arc::clone(self)))
        } else {
            Err(ApiError::new(
                503,
                code::OVERLOADED,
                format!(
                    "{} costly requests are being solved or wait for it (--heavy-queue); try again later",
                    self.cap
                ),
            ))
        }
    }
}

/// The engine's two lanes: the workers and the heavy lane.
pub(crate) struct Lanes {
    pub(crate) workers: Arc<Lane>,
    pub(crate) heavy: Arc<Lane>,
    heavy_work: f64,
}

impl Lanes {
    pub(crate) fn new(config: &EngineConfig) -> Result<Self, EngineError> {
        let threads = EngineConfig::worker_threads(config.threads);
        let heavy_threads = config.heavy_threads.max(1);
        Ok(Self {
            workers: Arc::new(Lane::new("mpc-solve", threads, usize::MAX)?),
            heavy: Arc::new(Lane::new(
                "mpc-heavy",
                heavy_threads,
                heavy_threads.saturating_add(config.heavy_queue),
            )?),
            heavy_work: config.heavy_work,
        })
    }

    /// The lane for a request of `spec` asking for `horizons`.
    pub(crate) fn of(&self, spec: &ProblemSpec, horizons: &[u32]) -> &Arc<Lane> {
        if work(spec, horizons) >= self.heavy_work {
            &self.heavy
        } else {
            &self.workers
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_model::catalog;

    #[test]
    fn the_documented_estimates_hold() {
        let horizons: Vec<u32> = (6..=22).collect();
        let beam = catalog::get("ball-and-beam").unwrap();
        assert_eq!(work(&beam, &horizons), 238.0 * 64.0);
        let nonlinear = catalog::get("ball-and-beam-nonlinear").unwrap();
        let w = work(&nonlinear, &horizons);
        assert!((5e5..6e5).contains(&w), "{w}");
        // Each horizon counts once.
        assert_eq!(work(&beam, &[22, 22, 6]), work(&beam, &[6, 22]));
        let config = EngineConfig::default();
        let lanes = Lanes::new(&config).unwrap();
        assert!(Arc::ptr_eq(lanes.of(&nonlinear, &horizons), &lanes.workers));
        assert!(Arc::ptr_eq(lanes.of(&beam, &horizons), &lanes.workers));
        // 50 states and one input at N = 200.
        let large = ProblemSpec::from_json_value(&test_support::linear_chain_spec(50)).unwrap();
        assert!((2.6e7..2.7e7).contains(&work(&large, &[200])));
        assert!(Arc::ptr_eq(lanes.of(&large, &[200]), &lanes.heavy));
    }

    #[test]
    fn a_full_lane_answers_overloaded_and_a_returned_ticket_frees_a_place() {
        let lane = Arc::new(Lane::new("test-lane", 1, 2).unwrap());
        let a = lane.admit().unwrap();
        let _b = lane.admit().unwrap();
        let err = lane.admit().map(|_| ()).unwrap_err();
        assert_eq!((err.status, err.code.as_str()), (503, code::OVERLOADED));
        drop(a);
        assert!(lane.admit().is_ok());
    }
}
