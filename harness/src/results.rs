//! What the evaluation computed: a run ([`RunResult`], with what it was run from), a
//! finished scenario ([`Outcome`]: the run and its metrics), everything of `harness
//! paper` ([`PaperResult`]) and the paper's own Table I. The files, the figures and the
//! report are written from these.

use std::sync::Arc;

use crate::example::HorizonFigure;
use crate::metrics::{self, Metrics};
use crate::sim::{Fate, Prepared, RunOptions, SimError};

pub mod run;

pub use run::RunResult;

/// A finished scenario.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The run, with what it was run from.
    pub run: RunResult,
    /// Its metrics.
    pub metrics: Metrics,
}

impl Outcome {
    /// Runs a prepared scenario and computes its metrics.
    pub fn run(prepared: Arc<Prepared>, options: &RunOptions) -> Result<Outcome, SimError> {
        Ok(Outcome::of(prepared.run(options)?))
    }

    /// A run with its metrics.
    pub fn of(run: RunResult) -> Outcome {
        let metrics = metrics::compute(&run);
        Outcome { run, metrics }
    }

    /// A one-line warning when invocations were rejected by, or could not reach, a real
    /// function (the run then fell back to local control for them).
    pub fn endpoint_warning(&self) -> Option<String> {
        let run = &self.run;
        let mut first = None;
        let mut count = 0;
        for inv in &run.invocations {
            if let Fate::Rejected(why) | Fate::Failed(why) = &inv.fate {
                count += 1;
                first.get_or_insert_with(|| why.clone());
            }
        }
        first.map(|why| {
            format!(
                "warning: {}: {count} of {} invocations got no answer from the function, first: {why}",
                run.name(),
                run.invocations.len()
            )
        })
    }
}

/// The one-line summary of a run that `harness run` prints on stderr: `NAME: max |x1|
/// 0.4997, IAE 1.234, 241 invocations (230 delivered, 11 late)`. A run that left a
/// state bound says so, as `summary.json` does (`leaves_x1_bounds`, `time_outside_s`,
/// `max_violation`): `max |x1| 1.0976 (beyond its bound 1.0), outside the state bounds
/// for 1.25 s (by up to 0.0976)`; invocations lost, rejected by the function or unable
/// to reach it are counted when there are any, so that the fates add up to the total.
pub fn summary_line(m: &Metrics) -> String {
    use crate::text::{decimal, num, short};
    let mut line = format!("{}: max |x1| {}", m.scenario, num(m.max_abs_x1, 4));
    if m.leaves_x1_bounds {
        line.push_str(&format!(" (beyond its bound {})", decimal(m.x1_bound)));
    }
    if m.time_outside_s > 0.0 {
        line.push_str(&format!(
            ", outside the state bounds for {} s (by up to {})",
            short(m.time_outside_s),
            num(m.max_violation, 4)
        ));
    }
    let c = &m.invocations;
    let mut fates = vec![
        format!("{} delivered", c.delivered),
        format!("{} late", c.late),
    ];
    let lost = c.lost_request + c.lost_response + c.lost_outage;
    for (n, what) in [
        (lost, "lost"),
        (c.rejected, "rejected by the function"),
        (c.failed, "failed to reach it"),
    ] {
        if n > 0 {
            fates.push(format!("{n} {what}"));
        }
    }
    line.push_str(&format!(
        ", IAE {}, {} invocations ({})",
        num(m.iae, 3),
        c.total,
        fates.join(", ")
    ));
    line
}

/// Everything `harness paper` computed, and how it was run.
#[derive(Debug, Clone)]
pub struct PaperResult {
    /// The paper's eight, in [`PAPER_SCENARIOS`](crate::scenario::PAPER_SCENARIOS)
    /// order, then [`EXTRA_SCENARIOS`](crate::scenario::EXTRA_SCENARIOS).
    pub scenarios: Vec<Outcome>,
    /// The three connection-loss runs, in
    /// [`EXAMPLE_SCENARIOS`](crate::scenario::EXAMPLE_SCENARIOS) order.
    pub examples: Vec<Outcome>,
    /// The nonlinear section's runs: each of
    /// [`NONLINEAR_SCENARIOS`](crate::scenario::NONLINEAR_SCENARIOS), followed by its
    /// run on the nominal plant when it names a plant of its own
    /// ([`Scenario::on_nominal_plant`](crate::scenario::Scenario::on_nominal_plant)).
    pub nonlinear: Vec<Outcome>,
    /// The horizon figure's data.
    pub horizons: HorizonFigure,
    /// The nominal prediction of the first plan of the connection-loss runs.
    pub predicted: Vec<[f64; 2]>,
    /// Seed of every random stream.
    pub seed: u64,
    /// The loop was paced on the wall clock.
    pub realtime: bool,
    /// The cloud backend (`in-process` or its URL).
    pub cloud: String,
    /// The edge backend.
    pub edge: String,
    /// The in-process function's QP solver.
    pub solver: mpc_function::SolverKind,
    /// Wall time of the simulations, s.
    pub elapsed_s: f64,
}

impl PaperResult {
    /// A scenario's outcome by name (the nonlinear section's included).
    pub fn get(&self, name: &str) -> Option<&Outcome> {
        self.all()
            .chain(&self.nonlinear)
            .find(|o| o.run.name() == name)
    }

    /// Every outcome of the paper's evaluation: the scenarios, then the examples (not
    /// the nonlinear section's).
    pub fn all(&self) -> impl Iterator<Item = &Outcome> {
        self.scenarios.iter().chain(&self.examples)
    }

    /// The run a run of the nonlinear section is compared with: its run on the nominal
    /// plant (`NAME-nominal`), else the paper's scenario it carries over to the
    /// nonlinear plant (`NAME` without its `nonlinear-` prefix).
    pub fn counterpart(&self, name: &str) -> Option<&Outcome> {
        self.get(&format!("{name}-nominal"))
            .or_else(|| self.get(name.strip_prefix("nonlinear-")?))
    }

    /// The horizon of the connection-loss example (its scenarios' first horizon).
    pub fn example_horizon(&self) -> Option<u32> {
        self.examples
            .first()
            .and_then(|o| o.run.prepared.config.horizons.first().copied())
    }
}

/// The paper's Table I as printed (closed-loop %, then the six horizon-group
/// fractions), decoded from its LaTeX source. The source's `\csvreader` assigns data
/// column 8 to both "II green" and "IV orange" and never prints column 5 (0.99 in
/// 19-22, 0 elsewhere: what a longest-horizon run gives), so "II green" is most likely
/// misprinted; the rows are kept as printed.
pub const PAPER_TABLE1: [(&str, &str, f64, [f64; 6]); 6] = [
    (
        "assisted-shortest",
        "II red",
        99.0,
        [0.70823, 0.082294, 0.074814, 0.064838, 0.039901, 0.01995],
    ),
    (
        "assisted-longest",
        "II green",
        98.5,
        [0.5586, 0.17456, 0.037406, 0.099751, 0.044887, 0.074813],
    ),
    (
        "assisted-netdown",
        "III",
        80.5,
        [0.5985, 0.067332, 0.05985, 0.1197, 0.024938, 0.009975],
    ),
    (
        "assisted-lambda-a",
        "IV green",
        97.0,
        [0.69327, 0.097257, 0.069826, 0.069825, 0.049875, 0.009975],
    ),
    (
        "assisted-badnet-b",
        "IV blue",
        75.6,
        [0.1197, 0.20948, 0.2818, 0.1596, 0.089776, 0.12968],
    ),
    (
        "assisted-badnet-b-edge",
        "IV orange",
        96.5,
        [0.5586, 0.17456, 0.037406, 0.099751, 0.044887, 0.074813],
    ),
];

/// Column 5 of the paper's Table I data, never printed (see [`PAPER_TABLE1`]).
pub const PAPER_UNPRINTED_COLUMN: [f64; 6] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.99002];

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::backend::{Backend, InProcess};
    use crate::scenario::Scenario;
    use crate::sim::Problems;

    /// A built-in scenario cut to 1 s, run in process with seed 1.
    fn metrics(name: &str) -> Metrics {
        let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
        let backend: Arc<dyn Backend> = Arc::new(InProcess::new(engine.clone()));
        let scenario = Scenario::builtin(name)
            .unwrap()
            .with_override("duration_s", toml::Value::Float(1.0))
            .unwrap();
        let prepared = Prepared::new(&scenario, &Problems::new(engine)).unwrap();
        let options = RunOptions {
            seed: 1,
            realtime: false,
            cloud: Arc::clone(&backend),
            edge: backend,
        };
        Outcome::run(Arc::new(prepared), &options).unwrap().metrics
    }

    #[test]
    fn the_summary_line_names_every_fate_and_a_bound_left() {
        let mut m = metrics("assisted-shortest");
        let line = summary_line(&m);
        assert!(line.starts_with("assisted-shortest: max |x1| "), "{line}");
        assert!(
            !line.contains("beyond") && !line.contains("outside"),
            "{line}"
        );
        assert!(
            line.ends_with(&format!(
                "invocations ({} delivered, {} late)",
                m.invocations.delivered, m.invocations.late
            )),
            "{line}"
        );

        // What the remote run's warning names (rejected, unreachable) is counted too.
        m.invocations.rejected = 3;
        m.invocations.failed = 2;
        m.invocations.lost_outage = 1;
        let line = summary_line(&m);
        assert!(
            line.ends_with(", 1 lost, 3 rejected by the function, 2 failed to reach it)"),
            "{line}"
        );

        // A bound left, as summary.json records it.
        m.max_abs_x1 = 1.0976;
        m.x1_bound = 1.0;
        m.leaves_x1_bounds = true;
        m.time_outside_s = 1.25;
        m.max_violation = 0.0976;
        let line = summary_line(&m);
        assert!(
            line.contains(
                "max |x1| 1.0976 (beyond its bound 1.0), outside the state bounds for 1.25 s (by up to 0.0976), IAE "
            ),
            "{line}"
        );
    }
}
