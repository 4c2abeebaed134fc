//! The figures of `harness paper` and `harness run`, built from the results: which runs
//! each draws, in which colors, and titles whose facts (bounds, limits, windows, latency
//! models, execution-time models) are read from the scenarios and their specs.
//! [`crate::plots`] draws them.

use std::collections::BTreeMap;
use std::path::Path;

use controller_fmu::core::Node;
use plotters::style::RGBColor;

use crate::example::{self, HorizonFigure, Path2};
use crate::latency::{LatencyModel, Lognormal};
use crate::node::NodeConfig;
use crate::plots::{Fig5, Fig6, Fig7, Histogram, PhasePlane, PlotPath, TimeLine, TimePanel, color};
use crate::results::{Outcome, PaperResult};
use crate::scenario::NONLINEAR_SCENARIOS;
use crate::stats::box_summary;
use crate::text::{decimal, point, short};

fn line<'a>(
    result: &'a PaperResult,
    name: &str,
    c: RGBColor,
    dashed: bool,
) -> Option<TimeLine<'a>> {
    result.get(name).map(|o| TimeLine {
        run: &o.run,
        label: name.to_string(),
        color: c,
        dashed,
    })
}

fn panel<'a>(
    title: String,
    lines: impl IntoIterator<Item = Option<TimeLine<'a>>>,
    shaded: Vec<(f64, f64)>,
) -> TimePanel<'a> {
    TimePanel {
        title,
        lines: lines.into_iter().flatten().collect(),
        shaded,
    }
}

/// The cloud node of a scenario, if it has one.
fn cloud<'a>(result: &'a PaperResult, name: &str) -> Option<&'a NodeConfig> {
    result
        .get(name)
        .and_then(|o| o.run.prepared.scenario.file.cloud.as_ref())
}

/// `3.2-5.0 s`: connection-loss windows.
fn windows(outages: &[(f64, f64)]) -> String {
    let w: Vec<String> = outages
        .iter()
        .map(|(a, b)| format!("{}-{}", decimal(*a), decimal(*b)))
        .collect();
    format!("{} s", w.join(", "))
}

/// Fig. 5 I-V: the ball position of the paper's scenarios against time.
pub fn fig5(result: &PaperResult) -> Fig5<'_> {
    use color::{BLUE, GREEN, ORANGE, PURPLE, RED};
    let black = plotters::style::BLACK;
    let down = result
        .get("assisted-netdown")
        .map(|o| o.run.outages.clone())
        .unwrap_or_default();
    let limit = result
        .get("lqr-limited")
        .map_or(f64::NAN, |o| o.run.prepared.config.setpoint_limit);
    let unsafe_pct = cloud(result, "assisted-wrong-cloud")
        .and_then(|c| c.wrong_answers)
        .map_or(0.0, |w| 100.0 * w.total());
    Fig5 {
        bound: result
            .scenarios
            .first()
            .map_or(f64::INFINITY, |o| o.metrics.x1_bound),
        y_max: None,
        panels: vec![
            panel(
                format!(
                    "I: local LQR, set-point steps in full (red) and limited to |r - x1| <= {} (blue)",
                    short(limit)
                ),
                [
                    line(result, "lqr-full", RED, false),
                    line(result, "lqr-limited", BLUE, false),
                ],
                Vec::new(),
            ),
            panel(
                "II: assisted, no network delay: longest (green) and shortest (red) horizon".into(),
                [
                    line(result, "lqr-limited", BLUE, true),
                    line(result, "assisted-longest", GREEN, false),
                    line(result, "assisted-shortest", RED, false),
                ],
                Vec::new(),
            ),
            panel(
                format!(
                    "III: connection lost {} (gray); dashed: without the loss",
                    windows(&down)
                ),
                [
                    line(result, "assisted-shortest", black, true),
                    line(result, "assisted-netdown", RED, false),
                ],
                down,
            ),
            panel(
                "IV: network delay A (green), B (blue), B with an edge node (orange); red: none"
                    .into(),
                [
                    line(result, "assisted-shortest", RED, false),
                    line(result, "assisted-lambda-a", GREEN, false),
                    line(result, "assisted-badnet-b", BLUE, false),
                    line(result, "assisted-badnet-b-edge", ORANGE, false),
                ],
                Vec::new(),
            ),
            panel(
                format!(
                    "V (beyond the paper): a wrong cloud, {}% of its answers unsafe (purple); dashed: an honest one",
                    short(unsafe_pct)
                ),
                [
                    line(result, "assisted-shortest", black, true),
                    line(result, "assisted-wrong-cloud", PURPLE, false),
                ],
                Vec::new(),
            ),
        ],
    }
}

/// A line of `o` whose legend says what it ran on: `model M, plant P`, or `model and
/// plant M`.
fn labelled(o: &Outcome, c: RGBColor, dashed: bool) -> TimeLine<'_> {
    let (model, plant) = (&o.run.prepared.problem, &o.run.prepared.plant.name);
    TimeLine {
        run: &o.run,
        label: if model == plant {
            format!("model and plant {model}")
        } else {
            format!("model {model}, plant {plant}")
        },
        color: c,
        dashed,
    }
}

/// The nonlinear section's figure: the ball position of each of its scenarios
/// ([`NONLINEAR_SCENARIOS`]) in a panel of its own, with the run it is compared with
/// ([`PaperResult::counterpart`]) dashed. The y axis reaches the largest |x1| drawn, up
/// to three times the bound.
pub fn nonlinear(result: &PaperResult) -> Fig5<'_> {
    let panels: Vec<TimePanel<'_>> = NONLINEAR_SCENARIOS
        .iter()
        .filter_map(|name| result.get(name))
        .map(|o| {
            let other = result.counterpart(o.run.name());
            TimePanel {
                title: match other {
                    Some(c) => format!("{} (red), {} (dashed)", o.run.name(), c.run.name()),
                    None => format!("{} (red)", o.run.name()),
                },
                lines: std::iter::once(labelled(o, color::RED, false))
                    .chain(other.map(|c| labelled(c, plotters::style::BLACK, true)))
                    .collect(),
                shaded: Vec::new(),
            }
        })
        .collect();
    let bound = result
        .nonlinear
        .first()
        .map_or(f64::INFINITY, |o| o.metrics.x1_bound);
    let largest = panels
        .iter()
        .flat_map(|p| &p.lines)
        .flat_map(|l| &l.run.rows)
        .map(|r| r.x[0].abs())
        .fold(0.0, f64::max);
    Fig5 {
        bound,
        y_max: Some((1.1 * largest).clamp(1.3 * bound, 3.0 * bound)),
        panels,
    }
}

/// The scenarios of Fig. 5-IV, whose cloud invocations Fig. 6 and 7 draw.
pub const FIG5_IV: [&str; 3] = [
    "assisted-lambda-a",
    "assisted-badnet-b",
    "assisted-badnet-b-edge",
];

/// Fig. 6: the execution time per horizon of every executed cloud invocation of the
/// Fig. 5-IV runs.
pub fn fig6(result: &PaperResult) -> Fig6 {
    let mut exec: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for name in FIG5_IV {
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
    let model = cloud(result, FIG5_IV[0]).map_or_else(String::new, |c| c.exec.describe());
    Fig6 {
        boxes: exec
            .iter()
            .filter_map(|(h, v)| box_summary(v).map(|b| (*h, b)))
            .collect(),
        subtitle: format!("{model}, Fig. 5-IV runs"),
    }
}

/// Fig. 7: the network delays drawn in assisted-lambda-a (A) and assisted-badnet-b (B).
pub fn fig7(result: &PaperResult) -> anyhow::Result<Fig7> {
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
    let latency =
        |name: &str| cloud(result, name).map_or_else(String::new, |c| c.latency.describe());
    let a = cloud_latencies("assisted-lambda-a");
    // The lower Lambda mode is not simulated (distribution A is the upper mode alone,
    // as in the paper); it is drawn for context from the bimodal default's component,
    // as many draws as A has, on a stream of its own.
    let mut low_sampler = LatencyModel::Lognormal(Lognormal::LAMBDA_LOW).sampler(Path::new("."))?;
    let mut rng = crate::rng::stream(
        result.scenarios.first().map_or(1, |o| o.run.seed),
        "fig7",
        "lambda-low",
    );
    let low: Vec<f64> = (0..a.len()).map(|_| low_sampler.sample(&mut rng)).collect();
    let period_ms = |name: &str| result.get(name).map(|o| o.run.spec().dt_s * 1000.0);
    Ok(Fig7 {
        panels: vec![
            Histogram {
                title: format!(
                    "A: {} (green); gray: assumed lower Lambda mode",
                    latency("assisted-lambda-a")
                ),
                start: 28.0,
                width: 1.0,
                bins: 34,
                series: vec![
                    (
                        low,
                        color::GRAY,
                        format!(
                            "lower mode {} (not simulated)",
                            Lognormal::LAMBDA_LOW.short()
                        ),
                    ),
                    (a, color::GREEN, "A, assisted-lambda-a".into()),
                ],
                marker_ms: period_ms("assisted-lambda-a"),
            },
            Histogram {
                title: format!("B: {}", latency("assisted-badnet-b")),
                start: 20.0,
                width: 5.0,
                bins: 38,
                series: vec![(
                    cloud_latencies("assisted-badnet-b"),
                    color::BLUE,
                    "B, assisted-badnet-b".into(),
                )],
                marker_ms: period_ms("assisted-badnet-b"),
            },
        ],
    })
}

/// Section IV.E: the LQR and the MPCs from beta, on the nominal model.
pub fn example_horizons(fig: &HorizonFigure) -> PhasePlane {
    let colors = [
        color::BLUE,
        color::PURPLE,
        color::ORANGE,
        color::MAGENTA,
        color::CYAN,
    ];
    PhasePlane {
        title: format!(
            "Section IV.E: LQR and MPC from beta = {} (paper-example, nominal model)",
            point(fig.beta)
        ),
        bounds: fig.bounds,
        terminal: fig.terminal.clone(),
        paths: fig
            .paths
            .iter()
            .zip(colors.iter().cycle())
            .enumerate()
            .map(|(i, (p, c))| PlotPath {
                path: p.clone(),
                color: *c,
                dashed: false,
                // Later (longer) horizons thinner: equal trajectories stay visible.
                width: if i == 0 {
                    2
                } else {
                    6 - u32::try_from(i).unwrap_or(4).min(4)
                },
            })
            .collect(),
        points: vec![(fig.beta, "beta".into()), (example::ALPHA, "alpha".into())],
    }
}

/// Section IV.E: open loop, gradual shift and continuous connectivity after the
/// connection is lost, with the predicted path of the plan that arrived.
pub fn example_connection_loss(result: &PaperResult) -> PhasePlane {
    let run_path = |o: &Outcome, label: &str| Path2 {
        label: label.to_string(),
        points: o.run.rows.iter().map(|r| [r.x[0], r.x[1]]).collect(),
        ended_infeasible: false,
    };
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
    PhasePlane {
        title: format!(
            "Section IV.E: MPC N = {} on the model-error plant, connection lost after the first answer",
            result
                .example_horizon()
                .map_or_else(|| "-".into(), |n| n.to_string())
        ),
        bounds: result.horizons.bounds,
        terminal: result.horizons.terminal.clone(),
        paths,
        points: vec![(result.horizons.beta, "beta".into())],
    }
}

/// The figure of `harness run`: x1 of one run against time, with its bound and its
/// cloud's connection-loss windows.
pub fn run_figure(outcome: &Outcome) -> Fig5<'_> {
    let name = outcome.run.name();
    Fig5 {
        bound: outcome.run.x1_bounds().1,
        y_max: None,
        panels: vec![TimePanel {
            title: format!("{name}: x1 against time"),
            lines: vec![TimeLine {
                run: &outcome.run,
                label: name.to_string(),
                color: color::RED,
                dashed: false,
            }],
            shaded: outcome.run.outages.clone(),
        }],
    }
}
