//! `harness paper`: the paper's evaluation (section VI), its section IV.E example and,
//! beside them, the scenarios on the ball and beam's nonlinear physics.
//! [`compute`] runs them into a [`PaperResult`]; [`crate::files::write_paper`] writes
//! every table, CSV, figure and the HTML report from it.
//!
//! Scenarios run in parallel (rayon); each is deterministic on its own, so the order
//! in which they finish does not matter.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use rayon::prelude::*;

use crate::example;
use crate::progress::Progress;
use crate::results::{Outcome, PaperResult};
use crate::scenario::{
    EXAMPLE_SCENARIOS, EXTRA_SCENARIOS, NONLINEAR_SCENARIOS, PAPER_SCENARIOS, Scenario,
};
use crate::sim::{Prepared, Problems, RunOptions};

/// Every scenario `harness paper` runs, in its order: the paper's
/// ([`PAPER_SCENARIOS`], [`EXTRA_SCENARIOS`]), the section IV.E example's
/// ([`EXAMPLE_SCENARIOS`]), then the nonlinear section's ([`NONLINEAR_SCENARIOS`]), each
/// followed by its run on the nominal plant when it names a plant of its own.
pub fn scenarios() -> anyhow::Result<Vec<Scenario>> {
    let builtin =
        |name: &str| Scenario::builtin(name).with_context(|| format!("built-in scenario {name}"));
    let mut out = PAPER_SCENARIOS
        .iter()
        .chain(EXTRA_SCENARIOS.iter())
        .chain(EXAMPLE_SCENARIOS.iter())
        .map(|name| builtin(name))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for name in NONLINEAR_SCENARIOS {
        let scenario = builtin(name)?;
        let nominal = scenario.on_nominal_plant()?;
        out.push(scenario);
        out.extend(nominal);
    }
    Ok(out)
}

/// The steps [`compute`] reports to its [`Progress`]: one per scenario of [`scenarios`]
/// and the section IV.E example.
pub fn steps() -> u64 {
    scenarios().map_or(0, |s| s.len() as u64) + 1
}

/// Runs the paper's evaluation (no files written): every scenario of [`scenarios`] with
/// the same `options` (seed, pacing, the cloud's and the edge's backends), which the
/// result records.
pub fn compute(
    problems: &Problems,
    options: &RunOptions,
    progress: &Progress,
) -> anyhow::Result<PaperResult> {
    let start = Instant::now();
    let outcomes: Vec<anyhow::Result<Outcome>> = scenarios()?
        .par_iter()
        .map(|scenario| {
            let t = Instant::now();
            let prepared = Arc::new(Prepared::new(scenario, problems)?);
            let outcome = Outcome::run(prepared, options)?;
            if let Some(w) = outcome.endpoint_warning() {
                progress.note(&w);
            }
            progress.step(&format!(
                "{}: closed loop {:.1}%, max |x1| {:.4} ({:.1} s)",
                scenario.name(),
                outcome.metrics.closed_loop_pct,
                outcome.metrics.max_abs_x1,
                t.elapsed().as_secs_f64()
            ));
            Ok(outcome)
        })
        .collect();
    let mut outcomes = outcomes.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    let mut examples = outcomes.split_off(PAPER_SCENARIOS.len() + EXTRA_SCENARIOS.len());
    let nonlinear = examples.split_off(EXAMPLE_SCENARIOS.len());
    let horizons = example::horizon_figure(problems.engine())?;
    // The plan of the connection-loss runs: their controller's (first) horizon.
    let n = examples
        .first()
        .and_then(|o| o.run.prepared.config.horizons.first().copied())
        .context("the connection-loss example has no horizon")?;
    let predicted = example::predicted_path(problems.engine(), n)?;
    progress.step("section IV.E example");
    Ok(PaperResult {
        scenarios: outcomes,
        examples,
        nonlinear,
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
