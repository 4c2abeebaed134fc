//! What one run produced ([`RunResult`]), with what it was run from.

use std::sync::Arc;

use controller_fmu::core::Stats;
use plant_model::ProblemSpec;

use crate::sim::{Invocation, Prepared, Row};

/// Everything a run produced, and what it was run from.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// What was run: the scenario, its problem as the function knows it (name, spec and
    /// design: the sample period and the state bounds), the controller's configuration
    /// (its horizons), the true plant and the acceptance window.
    pub prepared: Arc<Prepared>,
    /// Seed used.
    pub seed: u64,
    /// One row per sample.
    pub rows: Vec<Row>,
    /// Every invocation, in departure order.
    pub invocations: Vec<Invocation>,
    /// The controller's counters at the end.
    pub controller_stats: Stats,
    /// Reference steps `(t_s, from, to)`.
    pub steps: Vec<(f64, f64, f64)>,
    /// Cloud connection-loss windows `(start_s, end_s)`.
    pub outages: Vec<(f64, f64)>,
    /// Backends used, e.g. `cloud=in-process`.
    pub transport: String,
    /// True when nothing read the wall clock (same seed, same bytes).
    pub reproducible: bool,
}

impl RunResult {
    /// The scenario's name.
    pub fn name(&self) -> &str {
        self.prepared.name()
    }

    /// The controller's problem spec (sample period, bounds).
    pub fn spec(&self) -> &ProblemSpec {
        self.prepared.spec()
    }

    /// The bounds of the first state (the ball position), `(lower, upper)`; infinite
    /// where the spec has none.
    pub fn x1_bounds(&self) -> (f64, f64) {
        let spec = self.spec();
        let first =
            |v: &nalgebra::DVector<f64>, none: f64| v.iter().next().copied().unwrap_or(none);
        (
            first(&spec.x_min, f64::NEG_INFINITY),
            first(&spec.x_max, f64::INFINITY),
        )
    }
}
