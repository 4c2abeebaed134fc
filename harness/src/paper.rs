//! `harness paper`: the paper's evaluation (section VI) and its section IV.E example,
//! with every table, CSV, figure and the HTML report.
//!
//! Files written to the output directory:
//!
//! | file                              | content                                           |
//! |-----------------------------------|---------------------------------------------------|
//! | `table1.csv`                      | Table I: closed-loop % and horizon-group fractions |
//! | `summary.json`                    | every metric of every scenario, run parameters    |
//! | `<scenario>.csv`                  | trajectory: `t,r,x1..,u,mode,horizon,beta`        |
//! | `invocations/<scenario>.csv`      | every invocation: latency, execution, fate        |
//! | `fig5.svg/.png`                   | Fig. 5 I-IV: ball position with the +-0.55 limits |
//! | `fig6_exec_times.svg/.png`        | Fig. 6: execution time per horizon                |
//! | `fig7_latency.svg/.png`           | Fig. 7: latency histograms A and B                |
//! | `example_horizons.svg/.png`       | IV.E: LQR and MPC N = 5, 8, 10, 13 from beta      |
//! | `example_connection_loss.svg/.png`| IV.E: open loop, gradual shift, connected         |
//! | `report.html`                     | all of the above with the run parameters          |
//!
//! Scenarios run in parallel (rayon); each is deterministic on its own, so the order
//! in which they finish does not matter.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use controller_fmu::core::Node;
use rayon::prelude::*;
use serde_json::json;

use crate::backend::Backend;
use crate::example::{self, HorizonFigure, Path2};
use crate::latency::{LatencyModel, Lognormal};
use crate::metrics::{self, Metrics};
use crate::plots::{
    self, Fig5, Fig6, Fig7, Histogram, PhasePlane, PlotPath, TimeLine, TimePanel, color,
};
use crate::scenario::{EXAMPLE_SCENARIOS, EXTRA_SCENARIOS, PAPER_SCENARIOS, Scenario};
use crate::sim::{self, Problems, RunOptions, RunResult};
use crate::stats::box_summary;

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

/// A finished scenario.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The run.
    pub run: RunResult,
    /// Its metrics.
    pub metrics: Metrics,
}

/// Everything `harness paper` computed.
#[derive(Debug, Clone)]
pub struct PaperResult {
    /// The paper's eight, in [`PAPER_SCENARIOS`] order, then [`EXTRA_SCENARIOS`].
    pub scenarios: Vec<Outcome>,
    /// The three connection-loss runs, in [`EXAMPLE_SCENARIOS`] order.
    pub examples: Vec<Outcome>,
    /// The horizon figure's data.
    pub horizons: HorizonFigure,
    /// The nominal prediction of the first plan of the connection-loss runs.
    pub predicted: Vec<[f64; 2]>,
    /// Wall time of the simulations, s.
    pub elapsed_s: f64,
}

impl PaperResult {
    /// A scenario's outcome by name.
    pub fn get(&self, name: &str) -> Option<&Outcome> {
        self.scenarios
            .iter()
            .chain(&self.examples)
            .find(|o| o.run.name == name)
    }
}

/// Progress on stderr: a bar on a terminal, one line per step otherwise.
#[derive(Debug)]
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
}

impl Progress {
    /// A progress display for `total` steps.
    pub fn new(total: u64, what: &str, quiet: bool) -> Progress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} {elapsed} {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_prefix(what.to_string());
            bar
        });
        Progress { bar, quiet }
    }

    /// One step done.
    pub fn step(&self, message: &str) {
        match &self.bar {
            Some(bar) => {
                bar.set_message(message.to_string());
                bar.inc(1);
            }
            None if !self.quiet => eprintln!("harness: {message}"),
            None => {}
        }
    }

    /// A line that is not a step (a warning: shown even when quiet).
    pub fn note(&self, message: &str) {
        match &self.bar {
            Some(bar) => bar.println(message),
            None => eprintln!("{message}"),
        }
    }

    /// Done.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// A one-line warning when invocations were rejected by, or could not reach, a real
/// function (the run then fell back to local control for them).
pub fn endpoint_warning(run: &RunResult) -> Option<String> {
    let mut first = None;
    let mut count = 0;
    for inv in &run.invocations {
        if let crate::sim::Fate::Rejected(why) | crate::sim::Fate::Failed(why) = &inv.fate {
            count += 1;
            first.get_or_insert_with(|| why.clone());
        }
    }
    first.map(|why| {
        format!(
            "warning: {}: {count} of {} invocations got no answer from the function, first: {why}",
            run.name,
            run.invocations.len()
        )
    })
}

/// Runs one scenario and computes its metrics.
pub fn run_one(
    scenario: &Scenario,
    problems: &Problems,
    options: &RunOptions,
) -> anyhow::Result<Outcome> {
    let run = sim::run(scenario, problems, options)?;
    let metrics = metrics::compute(&run);
    Ok(Outcome { run, metrics })
}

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
            let outcome = run_one(&scenario, problems, &run_options)?;
            if let Some(w) = endpoint_warning(&outcome.run) {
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
    let predicted = example::predicted_path(problems.engine(), 10)?;
    progress.step("section IV.E example");
    Ok(PaperResult {
        scenarios: outcomes,
        examples,
        horizons,
        predicted,
        elapsed_s: start.elapsed().as_secs_f64(),
    })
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

/// Writes every file of the paper's evaluation into `out`.
pub fn write_all(
    result: &PaperResult,
    options: &PaperOptions,
    out: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let inv_dir = out.join("invocations");
    std::fs::create_dir_all(&inv_dir).with_context(|| format!("creating {}", inv_dir.display()))?;
    let mut written = Vec::new();
    let mut put = |dir: &Path, name: &str, text: &str| -> anyhow::Result<()> {
        crate::output::write(dir, name, text)?;
        written.push(dir.join(name));
        Ok(())
    };
    for o in result.scenarios.iter().chain(&result.examples) {
        put(
            out,
            &format!("{}.csv", o.run.name),
            &crate::output::trajectory_csv(&o.run),
        )?;
        put(
            &inv_dir,
            &format!("{}.csv", o.run.name),
            &crate::output::invocations_csv(&o.run),
        )?;
    }
    let table: Vec<&Metrics> = result.scenarios.iter().map(|o| &o.metrics).collect();
    put(out, "table1.csv", &crate::output::table1_csv(&table))?;
    put(out, "summary.json", &summary_json(result, options))?;
    for stem in write_figures(result, out)? {
        written.push(out.join(format!("{stem}.svg")));
        written.push(out.join(format!("{stem}.png")));
    }
    let html = crate::report::paper_html(result, options);
    crate::output::write(out, "report.html", &html)?;
    written.push(out.join("report.html"));
    Ok(written)
}

/// `summary.json`: run parameters and every metric. Holds no wall-clock time, so it is
/// as reproducible as the CSVs.
pub fn summary_json(result: &PaperResult, options: &PaperOptions) -> String {
    let scenario = |o: &Outcome| {
        json!({
            "name": o.run.name,
            "description": o.run.description,
            "problem": o.run.problem,
            "transport": o.run.transport,
            "reproducible": o.run.reproducible,
            "accept_ms": o.run.accept_ms,
            "metrics": o.metrics,
            "controller_stats": {
                "steps": o.run.controller_stats.steps,
                "requests": o.run.controller_stats.requests,
                "responses": o.run.controller_stats.responses,
                "local": o.run.controller_stats.local,
                "assisted": o.run.controller_stats.assisted,
                "transition": o.run.controller_stats.transition,
            },
        })
    };
    let paper: Vec<_> = PAPER_TABLE1
        .iter()
        .map(|(name, label, pct, groups)| {
            json!({"scenario": name, "paper_label": label, "closed_loop_pct": pct, "groups": groups})
        })
        .collect();
    let doc = json!({
        "harness_version": env!("CARGO_PKG_VERSION"),
        "seed": options.seed,
        "realtime": options.realtime,
        "cloud": options.cloud.describe(),
        "edge": options.edge.describe(),
        "scenarios": result.scenarios.iter().map(scenario).collect::<Vec<_>>(),
        "examples": result.examples.iter().map(scenario).collect::<Vec<_>>(),
        "example_horizons": result.horizons.paths.iter().map(|p| json!({
            "label": p.label,
            "steps": p.points.len() - 1,
            "ended_infeasible": p.ended_infeasible,
            "max_abs_x2": p.points.iter().map(|q| q[1].abs()).fold(0.0, f64::max),
        })).collect::<Vec<_>>(),
        "paper_table1": paper,
    });
    let mut text = serde_json::to_string_pretty(&doc).unwrap_or_else(|_| "{}".into());
    text.push('\n');
    text
}

fn line<'a>(
    result: &'a PaperResult,
    name: &str,
    label: &str,
    c: plotters::style::RGBColor,
    dashed: bool,
) -> Option<TimeLine<'a>> {
    result.get(name).map(|o| TimeLine {
        run: &o.run,
        label: label.to_string(),
        color: c,
        dashed,
    })
}

fn run_path(o: &Outcome, label: &str) -> Path2 {
    Path2 {
        label: label.to_string(),
        points: o.run.rows.iter().map(|r| [r.x[0], r.x[1]]).collect(),
        ended_infeasible: false,
    }
}

/// Writes the figures; returns their file stems.
pub fn write_figures(result: &PaperResult, out: &Path) -> anyhow::Result<Vec<&'static str>> {
    let mut stems = Vec::new();
    let down = result
        .get("assisted-netdown")
        .map(|o| o.run.outages.clone())
        .unwrap_or_default();
    let fig5 = Fig5 {
        bound: 0.55,
        panels: vec![
            TimePanel {
                title: "I: local LQR, set-point steps in full (red) and limited to |r - x1| <= 0.4 (blue)".into(),
                lines: [
                    line(result, "lqr-full", "lqr-full", color::RED, false),
                    line(result, "lqr-limited", "lqr-limited", color::BLUE, false),
                ]
                .into_iter()
                .flatten()
                .collect(),
                shaded: Vec::new(),
            },
            TimePanel {
                title: "II: assisted, no network delay: longest (green) and shortest (red) horizon".into(),
                lines: [
                    line(result, "lqr-limited", "lqr-limited", color::BLUE, true),
                    line(result, "assisted-longest", "assisted-longest", color::GREEN, false),
                    line(result, "assisted-shortest", "assisted-shortest", color::RED, false),
                ]
                .into_iter()
                .flatten()
                .collect(),
                shaded: Vec::new(),
            },
            TimePanel {
                title: "III: connection lost 3.2-5.0 s (gray); dashed: without the loss".into(),
                lines: [
                    line(result, "assisted-shortest", "assisted-shortest", plotters::style::BLACK, true),
                    line(result, "assisted-netdown", "assisted-netdown", color::RED, false),
                ]
                .into_iter()
                .flatten()
                .collect(),
                shaded: down,
            },
            TimePanel {
                title: "IV: network delay A (green), B (blue), B with an edge node (orange); red: none".into(),
                lines: [
                    line(result, "assisted-shortest", "assisted-shortest", color::RED, false),
                    line(result, "assisted-lambda-a", "assisted-lambda-a", color::GREEN, false),
                    line(result, "assisted-badnet-b", "assisted-badnet-b", color::BLUE, false),
                    line(result, "assisted-badnet-b-edge", "assisted-badnet-b-edge", color::ORANGE, false),
                ]
                .into_iter()
                .flatten()
                .collect(),
                shaded: Vec::new(),
            },
            TimePanel {
                title: "V (beyond the paper): a wrong cloud, 20% of its answers unsafe (purple); dashed: an honest one".into(),
                lines: [
                    line(result, "assisted-shortest", "assisted-shortest", plotters::style::BLACK, true),
                    line(result, "assisted-wrong-cloud", "assisted-wrong-cloud", color::PURPLE, false),
                ]
                .into_iter()
                .flatten()
                .collect(),
                shaded: Vec::new(),
            },
        ],
    };
    plots::render(&fig5, out, "fig5")?;
    stems.push("fig5");

    // Fig. 6: every executed cloud invocation of the Fig. 5-IV scenarios.
    let mut exec: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for name in [
        "assisted-lambda-a",
        "assisted-badnet-b",
        "assisted-badnet-b-edge",
    ] {
        if let Some(o) = result.get(name) {
            for inv in o.run.invocations.iter().filter(|i| i.node == Node::Cloud) {
                for h in &inv.horizons {
                    if h.status != mpc_protocol::Status::Skipped {
                        exec.entry(h.horizon).or_default().push(h.exec_ms);
                    }
                }
            }
        }
    }
    let fig6 = Fig6 {
        boxes: exec
            .iter()
            .filter_map(|(h, v)| box_summary(v).map(|b| (*h, b)))
            .collect(),
        subtitle: "paper model 1 ms x iterations x N / 20, Fig. 5-IV runs".into(),
    };
    plots::render(&fig6, out, "fig6_exec_times")?;
    stems.push("fig6_exec_times");

    let cloud_latencies = |name: &str| -> Vec<f64> {
        result
            .get(name)
            .map(|o| {
                o.run
                    .invocations
                    .iter()
                    .filter(|i| i.node == Node::Cloud)
                    .map(|i| i.latency_ms)
                    .collect()
            })
            .unwrap_or_default()
    };
    let a = cloud_latencies("assisted-lambda-a");
    // The lower Lambda mode is not simulated (distribution A is the upper mode alone,
    // as in the paper); it is drawn for context from the bimodal default's component,
    // as many draws as A has, on a stream of its own.
    let mut low_sampler = LatencyModel::lognormal(Lognormal::LAMBDA_LOW).sampler(Path::new("."))?;
    let mut rng = crate::rng::stream(
        result.scenarios.first().map_or(1, |o| o.run.seed),
        "fig7",
        "lambda-low",
    );
    let low: Vec<f64> = (0..a.len()).map(|_| low_sampler.sample(&mut rng)).collect();
    let fig7 = Fig7 {
        panels: vec![
            Histogram {
                title: "A: 38 + exp(N(0.8, 0.8^2)) ms (green); gray: assumed lower Lambda mode"
                    .into(),
                start: 28.0,
                width: 1.0,
                bins: 34,
                series: vec![
                    (
                        low,
                        color::GRAY,
                        "lower mode 30 + LN(0.8, 0.5) (not simulated)".into(),
                    ),
                    (a, color::GREEN, "A, assisted-lambda-a".into()),
                ],
                marker_ms: Some(50.0),
            },
            Histogram {
                title: "B: 14 + exp(N(4, 0.5^2)) ms".into(),
                start: 20.0,
                width: 5.0,
                bins: 38,
                series: vec![(
                    cloud_latencies("assisted-badnet-b"),
                    color::BLUE,
                    "B, assisted-badnet-b".into(),
                )],
                marker_ms: Some(50.0),
            },
        ],
    };
    plots::render(&fig7, out, "fig7_latency")?;
    stems.push("fig7_latency");

    plots::render(
        &PhasePlane::horizons(&result.horizons),
        out,
        "example_horizons",
    )?;
    stems.push("example_horizons");

    let mut paths = Vec::new();
    for (name, label, c) in [
        (
            "example-open-loop",
            "connection lost: open loop",
            color::ORANGE,
        ),
        (
            "example-gradual",
            "connection lost: gradual shift",
            color::MAGENTA,
        ),
        ("example-continuous", "continuous connectivity", color::BLUE),
    ] {
        if let Some(o) = result.get(name) {
            paths.push(PlotPath {
                path: run_path(o, label),
                color: c,
                dashed: false,
                width: 2,
            });
        }
    }
    paths.push(PlotPath {
        path: Path2 {
            label: "predicted path of the plan (nominal model)".into(),
            points: result.predicted.clone(),
            ended_infeasible: false,
        },
        color: color::CYAN,
        dashed: true,
        width: 2,
    });
    let loss = PhasePlane {
        title: "Section IV.E: MPC N = 10 on the model-error plant, connection lost after the first answer".into(),
        bounds: result.horizons.bounds,
        terminal: result.horizons.terminal.clone(),
        paths,
        points: vec![(result.horizons.beta, "beta".into())],
    };
    plots::render(&loss, out, "example_connection_loss")?;
    stems.push("example_connection_loss");
    Ok(stems)
}
