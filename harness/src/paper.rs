//! `harness paper`: the paper's evaluation (section VI) and its section IV.E example.
//! [`compute`] runs them into a [`PaperResult`]; [`crate::files::write_paper`] writes
//! every table, CSV, figure and the HTML report from it.
//!
//! Scenarios run in parallel (rayon); each is deterministic on its own, so the order
//! in which they finish does not matter.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;

use crate::backend::Backend;
use crate::example;
use crate::progress::Progress;
use crate::results::{Outcome, PaperResult};
use crate::scenario::{EXAMPLE_SCENARIOS, EXTRA_SCENARIOS, PAPER_SCENARIOS, Scenario};
use crate::sim::{Prepared, Problems, RunOptions};

/// What `harness paper` needs besides the output directory.
#[derive(Debug, Clone)]
pub struct PaperOptions {
    /// Seed of every random stream.
    pub seed: u64,
    /// Pace the loop on the wall clock.
    pub realtime: bool,
    /// Cloud backend.
    pub cloud: Arc<dyn Backend>,
    /// Edge backend.
    pub edge: Arc<dyn Backend>,
}

/// The steps [`compute`] reports to its [`Progress`]: one per scenario and the
/// section IV.E example.
pub const STEPS: u64 =
    (PAPER_SCENARIOS.len() + EXTRA_SCENARIOS.len() + EXAMPLE_SCENARIOS.len() + 1) as u64;

/// Runs the paper's evaluation (no files written).
pub fn compute(
    problems: &Problems,
    options: &PaperOptions,
    progress: &Progress,
) -> anyhow::Result<PaperResult> {
    let start = Instant::now();
    let run_options = RunOptions {
        seed: options.seed,
        realtime: options.realtime,
        cloud: Arc::clone(&options.cloud),
        edge: Arc::clone(&options.edge),
    };
    let names: Vec<&str> = PAPER_SCENARIOS
        .iter()
        .chain(EXTRA_SCENARIOS.iter())
        .chain(EXAMPLE_SCENARIOS.iter())
        .copied()
        .collect();
    let outcomes: Vec<anyhow::Result<Outcome>> = names
        .par_iter()
        .map(|name| {
            let t = Instant::now();
            let scenario =
                Scenario::builtin(name).with_context(|| format!("built-in scenario {name}"))?;
            let prepared = Arc::new(Prepared::new(&scenario, problems)?);
            let outcome = Outcome::run(prepared, &run_options)?;
            if let Some(w) = outcome.endpoint_warning() {
                progress.note(&w);
            }
            progress.step(&format!(
                "{name}: closed loop {:.1}%, max |x1| {:.4} ({:.1} s)",
                outcome.metrics.closed_loop_pct,
                outcome.metrics.max_abs_x1,
                t.elapsed().as_secs_f64()
            ));
            Ok(outcome)
        })
        .collect();
    let mut outcomes = outcomes.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    let examples = outcomes.split_off(PAPER_SCENARIOS.len() + EXTRA_SCENARIOS.len());
    let horizons = example::horizon_figure(problems.engine())?;
    // The plan of the connection-loss runs: their controller's (first) horizon.
    let n = examples
        .first()
        .and_then(|o| o.run.horizons.first().copied())
        .context("the connection-loss example has no horizon")?;
    let predicted = example::predicted_path(problems.engine(), n)?;
    progress.step("section IV.E example");
    Ok(PaperResult {
        scenarios: outcomes,
        examples,
        horizons,
        predicted,
        seed: options.seed,
        realtime: options.realtime,
        cloud: options.cloud.describe(),
        edge: options.edge.describe(),
        solver: problems.engine().config().solver,
        elapsed_s: start.elapsed().as_secs_f64(),
    })
}
