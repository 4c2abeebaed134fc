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

    /// Whether the rows hold the true states; `false` for a plant FMU without state
    /// variables, whose rows hold its measured outputs instead.
    pub fn states_recorded(&self) -> bool {
        self.prepared.plant_fmu.as_ref().is_none_or(|f| f.states())
    }

    /// The bounds of each entry of a row's `x`, `(lower, upper)`: the state bounds, or
    /// for outputs in their place the bounds of the state an output measures (a row of
    /// `C` that is a unit vector), else none. Infinite where there is none.
    pub fn recorded_bounds(&self) -> Vec<(f64, f64)> {
        let spec = self.spec();
        let state = |j: usize| (spec.x_min[j], spec.x_max[j]);
        if self.states_recorded() {
            return (0..spec.states()).map(state).collect();
        }
        (0..spec.outputs())
            .map(|i| {
                let row = spec.c.row(i);
                let ones: Vec<usize> = (0..row.len()).filter(|&j| row[j] != 0.0).collect();
                match ones.as_slice() {
                    [j] if row[*j] == 1.0 => state(*j),
                    _ => (f64::NEG_INFINITY, f64::INFINITY),
                }
            })
            .collect()
    }

    /// The bounds of the first state (the ball position), `(lower, upper)`; infinite
    /// where the spec has none (with outputs in place of the states, those of the first
    /// output, see [`RunResult::recorded_bounds`]).
    pub fn x1_bounds(&self) -> (f64, f64) {
        self.recorded_bounds()
            .first()
            .copied()
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY))
    }
}
