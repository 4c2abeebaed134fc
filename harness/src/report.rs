//! `report.html`: one self-describing page with Table I, the metrics, every figure and
//! the run parameters, a comparison with the paper's Table I, and beside the paper a
//! section on the nonlinear ball and beam (`report::nonlinear`). Figures are linked
//! files next to it (PNG shown, SVG linked), so the page opens from disk in any browser.
//!
//! Every fact the page states is read from the results: the runs, the scenarios they
//! were run from and their problems' specs (bounds, weights, rates, horizons, limits,
//! the reference schedule, latency and execution-time models), so a changed scenario
//! or spec changes the page.

use std::fmt::Write as _;

use nalgebra::DMatrix;
use plant_model::ProblemSpec;

use crate::metrics::{GROUP_COLUMNS, Metrics};
use crate::results::{Outcome, PAPER_TABLE1, PAPER_UNPRINTED_COLUMN, PaperResult};
use crate::text::{decimal, horizons_text, interval, num, point, short};

mod nonlinear;

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page's style. A table's cells never wrap (a number or a name broken over two
/// lines reads as two values), except the run parameters' values and the cells of
/// class `text` (lists and descriptions), which are prose and wrap between words only; every table sits in a [`TABLE_OPEN`] box that scrolls
/// sideways when the table is wider than the page's column.
const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
.table{overflow-x:auto;max-width:100%;margin:1em 0}\
table{border-collapse:collapse;font-size:14px}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right;white-space:nowrap}\
th{background:#eee}td:first-child,th:first-child{text-align:left}figure{margin:1.5em 0}img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:14px;color:#444;margin-top:.4em}code{background:#f4f4f4;padding:0 3px}.worse{color:#a00}.note{font-size:14px;color:#444}\
.params td{text-align:left}.params td:last-child,td.text{white-space:normal;text-align:left}";

/// What every table opens with: the box that scrolls a wide table sideways (see
/// [`STYLE`]); [`TABLE_CLOSE`] closes both.
const TABLE_OPEN: &str = "<div class=\"table\"><table";

/// What every table closes with.
const TABLE_CLOSE: &str = "</table></div>";

fn figure(out: &mut String, stem: &str, caption: &str) {
    let _ = writeln!(
        out,
        "<figure id=\"{stem}\"><a href=\"{stem}.svg\"><img src=\"{stem}.png\" alt=\"{}\"></a>\
         <figcaption>{caption} (<a href=\"{stem}.svg\">SVG</a>)</figcaption></figure>",
        esc(caption)
    );
}

fn opt_s(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| num(x, 2))
}

fn mean_opt(vals: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = vals.collect::<Option<Vec<f64>>>()?;
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn table1(out: &mut String, result: &PaperResult) {
    out.push_str(TABLE_OPEN);
    out.push_str("><tr><th>scenario</th><th>closed loop %</th>");
    for c in GROUP_COLUMNS {
        let _ = write!(out, "<th>{}</th>", group_label(c));
    }
    out.push_str("<th>paper: closed loop %</th></tr>\n");
    for o in &result.scenarios {
        let m = &o.metrics;
        let paper = PAPER_TABLE1.iter().find(|p| p.0 == m.scenario);
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{}</td>",
            esc(&m.scenario),
            num(m.closed_loop_pct, 1)
        );
        for c in GROUP_COLUMNS {
            let _ = write!(
                out,
                "<td>{}</td>",
                num(m.horizon_groups.get(c).copied().unwrap_or(0.0), 3)
            );
        }
        let _ = writeln!(
            out,
            "<td>{}</td></tr>",
            paper.map_or("-".into(), |p| format!("{} ({})", num(p.2, 1), p.1))
        );
    }
    out.push_str(TABLE_CLOSE);
    out.push('\n');
}

fn paper_table(out: &mut String) {
    out.push_str(TABLE_OPEN);
    out.push_str("><tr><th>paper column</th><th>closed loop %</th>");
    for c in GROUP_COLUMNS {
        let _ = write!(out, "<th>{}</th>", group_label(c));
    }
    out.push_str("</tr>\n");
    for (name, label, pct, groups) in PAPER_TABLE1 {
        let _ = write!(out, "<tr><td>{label} ({name})</td><td>{}</td>", num(pct, 1));
        for g in groups {
            let _ = write!(out, "<td>{}</td>", num(g, 3));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("<tr><td>unprinted data column 5</td><td>-</td>");
    for g in PAPER_UNPRINTED_COLUMN {
        let _ = write!(out, "<td>{}</td>", num(g, 3));
    }
    out.push_str("</tr>");
    out.push_str(TABLE_CLOSE);
    out.push('\n');
}

/// The metrics of every run in two tables, the closed loop's and the invocations', each
/// narrow enough for the page (one table of all 16 columns overflowed a 1400 px window).
fn metrics_table(out: &mut String, outcomes: &[&Outcome]) {
    out.push_str(TABLE_OPEN);
    out.push_str(
        " class=\"metrics\"><tr><th>scenario</th><th>max |x1|</th><th>time outside (s)</th><th>IAE</th><th>ISE</th>\
         <th>rise (s)</th><th>settling (s)</th><th>overshoot %</th><th>local / assisted / transition</th></tr>\n",
    );
    for o in outcomes {
        let m: &Metrics = &o.metrics;
        let rise = mean_opt(m.steps.iter().map(|s| s.rise_time_s));
        let settle = mean_opt(m.steps.iter().map(|s| s.settling_time_s));
        let overshoot = m.steps.iter().map(|s| s.overshoot_pct).fold(0.0, f64::max);
        let cls = if m.leaves_x1_bounds {
            " class=\"worse\""
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td{cls}>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{} / {} / {}</td></tr>",
            esc(&m.scenario),
            num(m.max_abs_x1, 4),
            num(m.time_outside_s, 2),
            num(m.iae, 3),
            num(m.ise, 4),
            opt_s(rise),
            opt_s(settle),
            num(overshoot, 1),
            m.modes.local,
            m.modes.assisted,
            m.modes.transition
        );
    }
    out.push_str(TABLE_CLOSE);
    out.push('\n');
    out.push_str(TABLE_OPEN);
    out.push_str(
        " class=\"metrics\"><tr><th>scenario</th><th>invocations</th><th>delivered</th><th>late</th>\
         <th>lost</th><th>infeasible</th><th>wrong answers</th><th>discarded (by reason)</th></tr>\n",
    );
    for o in outcomes {
        let m: &Metrics = &o.metrics;
        let lost =
            m.invocations.lost_request + m.invocations.lost_response + m.invocations.lost_outage;
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"text\">{}</td></tr>",
            esc(&m.scenario),
            m.invocations.total,
            m.invocations.delivered,
            m.invocations.late,
            lost,
            m.results.infeasible,
            m.invocations.wrong_delivered,
            esc(&discards(m)),
        );
    }
    out.push_str(TABLE_CLOSE);
    out.push('\n');
}

/// `12 (model 7, terminal 5)`, or `0`.
fn discards(m: &Metrics) -> String {
    if m.results.discarded == 0 {
        return "0".into();
    }
    let reasons: Vec<String> = m
        .results
        .discarded_by_reason
        .iter()
        .map(|(reason, count)| format!("{reason} {count}"))
        .collect();
    format!("{} ({})", m.results.discarded, reasons.join(", "))
}

/// The comparison with the paper, computed from this run: which orderings hold and
/// how far the closed-loop shares are from the paper's.
fn comparison(out: &mut String, result: &PaperResult) {
    let m = |name: &str| result.get(name).map(|o| &o.metrics);
    let pct = |name: &str| m(name).map_or(f64::NAN, |m| m.closed_loop_pct);
    let mut checks: Vec<(bool, String)> = Vec::new();
    if let (Some(full), Some(lim)) = (m("lqr-full"), m("lqr-limited")) {
        checks.push((
            full.leaves_x1_bounds && !lim.leaves_x1_bounds,
            format!(
                "the LQR with full set-point steps leaves {} (max |x1| = {}) and the limited one does not ({})",
                x1_bounds(&result.scenarios, |o| o.run.name() == "lqr-full"),
                num(full.max_abs_x1, 4),
                num(lim.max_abs_x1, 4)
            ),
        ));
    }
    let assisted: Vec<&Outcome> = result
        .scenarios
        .iter()
        .filter(|o| o.run.name().starts_with("assisted"))
        .collect();
    let worst = assisted
        .iter()
        .map(|o| o.metrics.max_abs_x1)
        .fold(0.0, f64::max);
    checks.push((
        assisted.iter().all(|o| !o.metrics.leaves_x1_bounds),
        format!(
            "no assisted scenario leaves {} (largest max |x1| = {})",
            x1_bounds(&result.scenarios, |o| o.run.name().starts_with("assisted")),
            num(worst, 6)
        ),
    ));
    checks.push((
        pct("assisted-shortest") >= 95.0 && pct("assisted-longest") >= 95.0,
        format!(
            "without network delay the MPC runs in closed loop in at least 95% of the samples (shortest {}%, longest {}%)",
            num(pct("assisted-shortest"), 1),
            num(pct("assisted-longest"), 1)
        ),
    ));
    checks.push((
        pct("assisted-netdown") < pct("assisted-shortest") && pct("assisted-badnet-b") < pct("assisted-lambda-a"),
        format!(
            "the connection loss and distribution B lower the closed-loop share (netdown {}%, B {}%, A {}%)",
            num(pct("assisted-netdown"), 1),
            num(pct("assisted-badnet-b"), 1),
            num(pct("assisted-lambda-a"), 1)
        ),
    ));
    if let (Some(wrong), Some(honest)) = (m("assisted-wrong-cloud"), m("assisted-shortest")) {
        let share = 100.0 * wrong.invocations.wrong_delivered as f64
            / wrong.invocations.delivered.max(1) as f64;
        checks.push((
            !wrong.leaves_x1_bounds
                && wrong.results.discarded > 0
                && wrong.closed_loop_pct >= honest.closed_loop_pct - share,
            format!(
                "a wrong cloud ({}% of its answers unsafe) keeps the ball on the beam (max |x1| = {}), \
                 its unsafe plans are discarded ({}) and the closed-loop share drops by at most that \
                 share ({}% against {}% with an honest one)",
                num(share, 1),
                num(wrong.max_abs_x1, 4),
                esc(&discards(wrong)),
                num(wrong.closed_loop_pct, 1),
                num(honest.closed_loop_pct, 1)
            ),
        ));
    }
    let recovered = (pct("assisted-badnet-b-edge") - pct("assisted-badnet-b"))
        / (pct("assisted-shortest") - pct("assisted-badnet-b"));
    checks.push((
        recovered > 0.5,
        format!(
            "the edge node recovers most of what B loses ({}% of the gap to no delay; {}% closed loop)",
            num(100.0 * recovered, 0),
            num(pct("assisted-badnet-b-edge"), 1)
        ),
    ));
    out.push_str("<h3>Orderings of the paper</h3><ul>\n");
    for (ok, text) in &checks {
        let _ = writeln!(
            out,
            "<li>{} {}</li>",
            if *ok {
                "holds:"
            } else {
                "<b class=\"worse\">does not hold:</b>"
            },
            esc(text)
        );
    }
    out.push_str("</ul>\n<h3>Closed-loop share against the paper's Table I</h3><ul>\n");
    for (name, label, paper_pct, groups) in PAPER_TABLE1 {
        let ours = pct(name);
        let h6 = m(name)
            .and_then(|m| m.horizon_groups.get(GROUP_COLUMNS[0]).copied())
            .unwrap_or(f64::NAN);
        let _ = writeln!(
            out,
            "<li>{label} ({name}): {}% here, {}% in the paper ({}{} points); horizon {} used in {}% of the samples here, {}% there.</li>",
            num(ours, 1),
            num(paper_pct, 1),
            if ours >= paper_pct { "+" } else { "" },
            num(ours - paper_pct, 1),
            group_label(GROUP_COLUMNS[0]),
            num(100.0 * h6, 1),
            num(100.0 * groups[0], 1)
        );
    }
    out.push_str("</ul>\n");
    let diffs: Vec<(f64, &str)> = PAPER_TABLE1
        .iter()
        .map(|(name, _, paper_pct, _)| ((pct(name) - paper_pct).abs(), *name))
        .collect();
    let within5 = diffs.iter().filter(|d| d.0 <= 5.0).count();
    let (worst_diff, worst_name) = diffs
        .iter()
        .fold((0.0, ""), |a, d| if d.0 > a.0 { (d.0, d.1) } else { a });
    let shortest = result.get("assisted-shortest");
    let h6_here = m("assisted-shortest")
        .and_then(|m| m.horizon_groups.get(GROUP_COLUMNS[0]).copied())
        .unwrap_or(f64::NAN);
    let _ = writeln!(
        out,
        "<p class=\"note\">In short: {within5} of the paper's {papers} closed-loop shares are matched within 5 points; the \
         largest difference is {} points ({}). The horizon usage differs more: with the shortest-horizon \
         selection N = {first_group} carries {}% of the samples here against {}% in the paper. Likely causes, none of which \
         the paper lets us check: the MPC, its terminal set and the set-point steps follow this project's \
         {problem} spec ({spec}) and reference schedule \
         (the paper's ref.csv and controller tuning are unpublished), and they decide how often the short \
         horizons are feasible and how long the \"gradually decreasing horizon after a set-point change\" of \
         Fig. 5-II red lasts; \
         iteration counts come from the function's {solver} interior-point solver, not Matlab's quadprog, so the execution \
         times of eq. (exectime), and with them which invocations are late under distributions A and B, differ \
         from Fig. 6; a run has {samples} samples here (sample 0 is never assisted) where the paper's \
         percentages suggest about 400. The paper's source prints data column 8 under both II green and IV \
         orange and never prints column 5 ({unprinted} in {last_group}, what a longest-horizon run gives; \
         assisted-longest has {longest} in {last_group} here), so its II green row is probably a typesetting error.</p>",
        num(worst_diff, 1),
        esc(worst_name),
        num(100.0 * h6_here, 1),
        num(100.0 * PAPER_TABLE1[0].3[0], 1),
        papers = PAPER_TABLE1.len(),
        first_group = group_label(GROUP_COLUMNS[0]),
        problem = esc(shortest.map_or("-", |o| o.run.prepared.problem.as_str())),
        spec = esc(&shortest.map_or_else(|| "-".into(), |o| spec_text(o.run.prepared.spec()))),
        solver = result.solver,
        samples = m("assisted-shortest").map_or(0, |m| m.samples),
        unprinted = num(PAPER_UNPRINTED_COLUMN[5], 2),
        last_group = group_label(GROUP_COLUMNS[5]),
        longest = num(
            m("assisted-longest")
                .and_then(|m| m.horizon_groups.get(GROUP_COLUMNS[5]).copied())
                .unwrap_or(f64::NAN),
            2
        ),
    );
    paper_table(out);
}

/// `6` for the column `h6`, `19-22` for `h19_22`.
fn group_label(column: &str) -> String {
    column.trim_start_matches('h').replace('_', "-")
}

/// The bounds on x1 of the selected outcomes' problems (`+-0.55`), one per distinct
/// interval.
fn x1_bounds(outcomes: &[Outcome], select: impl Fn(&Outcome) -> bool) -> String {
    let mut seen: Vec<String> = Vec::new();
    for o in outcomes.iter().filter(|o| select(o)) {
        let (lo, hi) = o.run.x1_bounds();
        let text = interval(lo, hi);
        if !seen.contains(&text) {
            seen.push(text);
        }
    }
    seen.join(" or ")
}

/// A matrix: `0.25`, `diag(400, 5, 0)` or `[[1, 2], [3, 4]]`.
fn matrix_text(m: &DMatrix<f64>) -> String {
    if m.nrows() == 1 && m.ncols() == 1 {
        return short(m[(0, 0)]);
    }
    let diagonal =
        m.is_square() && (0..m.nrows()).all(|i| (0..m.ncols()).all(|j| i == j || m[(i, j)] == 0.0));
    if diagonal {
        let d: Vec<String> = m.diagonal().iter().map(|v| short(*v)).collect();
        return format!("diag({})", d.join(", "));
    }
    let rows: Vec<String> = m
        .row_iter()
        .map(|r| {
            let r: Vec<String> = r.iter().map(|v| short(*v)).collect();
            format!("[{}]", r.join(", "))
        })
        .collect();
    format!("[{}]", rows.join(", "))
}

/// `|x1| <= 0.55`, `-1 <= u <= 2`, `u >= 0`; `None` when unbounded.
fn bound_text(name: &str, lo: f64, hi: f64) -> Option<String> {
    match (lo.is_finite(), hi.is_finite()) {
        (true, true) if lo == -hi => Some(format!("|{name}| <= {}", short(hi))),
        (true, true) => Some(format!("{} <= {name} <= {}", short(lo), short(hi))),
        (false, true) => Some(format!("{name} <= {}", short(hi))),
        (true, false) => Some(format!("{name} >= {}", short(lo))),
        (false, false) => None,
    }
}

/// The weights and the bounds the comparison names: `Q = diag(400, 5, 0), R = 0.25,
/// |x1| <= 0.55, |u| <= 10` (the ball's position and the inputs).
fn spec_text(spec: &ProblemSpec) -> String {
    let mut parts = vec![
        format!("Q = {}", matrix_text(&spec.q)),
        format!("R = {}", matrix_text(&spec.r)),
    ];
    parts.extend(bound_text("x1", spec.x_min[0], spec.x_max[0]));
    for j in 0..spec.inputs() {
        let name = if spec.inputs() == 1 {
            "u".to_string()
        } else {
            format!("u{}", j + 1)
        };
        parts.extend(bound_text(&name, spec.u_min[j], spec.u_max[j]));
    }
    parts.join(", ")
}

/// Where the true plant differs from the controller's model: `A[0][0] = 0.95`, `the
/// nominal model`, or for a nonlinear plant `the nonlinear dynamics of NAME` (with `(the
/// controller's own model)` when the controller's spec is that very nonlinear spec).
fn model_error(o: &Outcome) -> String {
    let spec = o.run.prepared.spec();
    let plant = &o.run.prepared.plant;
    if plant.plant_dynamics().is_some() {
        let whose = if plant.plant.is_some() {
            format!("the plant section of {}", plant.name)
        } else {
            plant.name.clone()
        };
        let own = if plant.name == spec.name && spec.dynamics.is_some() {
            " (the controller's own model)"
        } else {
            ""
        };
        return format!("the nonlinear dynamics of {whose}{own}");
    }
    let (pa, pb) = plant.plant_model();
    let mut diffs = Vec::new();
    for (label, model, plant) in [("A", &spec.a, pa), ("B", &spec.b, pb)] {
        for i in 0..model.nrows() {
            for j in 0..model.ncols() {
                if model[(i, j)] != plant[(i, j)] {
                    diffs.push(format!("{label}[{i}][{j}] = {}", short(plant[(i, j)])));
                }
            }
        }
    }
    if diffs.is_empty() {
        "the nominal model".into()
    } else {
        diffs.join(", ")
    }
}

/// `value` for the most common text among the outcomes that have one, with the others
/// named: `0.4 (lqr-full: none)`.
fn shared(outcomes: &[Outcome], text: impl Fn(&Outcome) -> Option<String>) -> String {
    let texts: Vec<(&str, String)> = outcomes
        .iter()
        .filter_map(|o| text(o).map(|t| (o.run.name(), t)))
        .collect();
    let mut common: Option<(&String, usize)> = None;
    for (_, t) in &texts {
        let n = texts.iter().filter(|(_, u)| u == t).count();
        if common.is_none_or(|(_, m)| n > m) {
            common = Some((t, n));
        }
    }
    let Some((common, _)) = common else {
        return "-".into();
    };
    let others: Vec<String> = texts
        .iter()
        .filter(|(_, t)| t != common)
        .map(|(name, t)| format!("{name}: {t}"))
        .collect();
    if others.is_empty() {
        common.clone()
    } else {
        format!("{common} ({})", others.join("; "))
    }
}

/// The reference schedule: `0 -> +0.52 at 0.5 s, -0.52 at 4.0 s, end 12 s`.
fn reference_text(o: &Outcome) -> String {
    let file = &o.run.prepared.scenario.file;
    let signed = |v: f64| {
        if v > 0.0 {
            format!("+{}", short(v))
        } else {
            short(v)
        }
    };
    let mut text = format!("{} -&gt; ", short(file.reference.initial));
    let steps: Vec<String> = o
        .run
        .steps
        .iter()
        .map(|(t, _, to)| format!("{} at {} s", signed(*to), decimal(*t)))
        .collect();
    text.push_str(&steps.join(", "));
    let _ = write!(text, ", end {} s", short(file.duration_s));
    text
}

/// The rows of the run-parameter table, as HTML.
fn run_parameters(result: &PaperResult) -> Vec<(&'static str, String)> {
    let all = &result.scenarios;
    let reproducible = result.all().all(|o| o.run.reproducible);
    let clock = if result.realtime {
        "paced on the wall clock (--realtime)"
    } else {
        "simulated"
    };
    let controller = [
        shared(all, |o| Some(esc(&o.run.prepared.problem))),
        format!(
            "{} Hz",
            shared(all, |o| Some(short(1.0 / o.run.spec().dt_s)))
        ),
        format!(
            "horizons {}",
            shared(all, |o| Some(horizons_text(
                &o.run.prepared.config.horizons
            )))
        ),
        format!(
            "{} fan-out",
            shared(all, |o| Some(o.run.prepared.config.fanout.as_str().into()))
        ),
        format!(
            "set-point limit {}",
            shared(all, |o| {
                let limit = o.run.prepared.config.setpoint_limit;
                Some(if limit > 0.0 {
                    format!("{} in local mode", short(limit))
                } else {
                    "none".into()
                })
            })
        ),
        format!(
            "requests' deadline_ms {}",
            shared(all, |o| Some(short(o.run.prepared.config.deadline_ms)))
        ),
    ];
    let acceptance = shared(all, |o| {
        let period = (o.run.spec().dt_s * 1000.0 - o.run.prepared.accept_ms).abs() < 1e-9;
        Some(format!(
            "{} ms{}",
            short(o.run.prepared.accept_ms),
            if period { " (the period)" } else { "" }
        ))
    });
    let solver = match result.solver {
        mpc_function::SolverKind::Riccati => format!(
            "{} (in process; a horizon it hands to Clarabel counts the iterations of both)",
            result.solver
        ),
        mpc_function::SolverKind::Clarabel => format!("{} (in process)", result.solver),
    };
    let exec = shared(all, |o| {
        let cloud = o.run.prepared.scenario.file.cloud.as_ref()?;
        Some(match cloud.exec {
            crate::node::ExecModel::Paper { ms_at_n20 } => format!(
                "{} ms x iterations x N / 20 (eq. exectime), iterations of that solver",
                short(ms_at_n20)
            ),
            other => esc(&other.describe()),
        })
    });
    vec![
        (
            "command",
            format!("<code>harness paper --seed {}</code>", result.seed),
        ),
        ("harness version", env!("CARGO_PKG_VERSION").to_string()),
        ("cloud function", esc(&result.cloud)),
        ("edge function", esc(&result.edge)),
        ("clock", clock.to_string()),
        (
            "reproducible (same seed, same CSVs)",
            if reproducible {
                "yes"
            } else {
                "no (real endpoints, measured times or --realtime)"
            }
            .to_string(),
        ),
        (
            "simulation wall time",
            format!("{} s", num(result.elapsed_s, 2)),
        ),
        ("plant and controller", controller.join(", ")),
        ("reference", shared(all, |o| Some(reference_text(o)))),
        (
            "acceptance",
            format!("a response counts if latency + execution time &lt;= {acceptance}"),
        ),
        ("MPC solver", solver),
        ("execution time", exec),
    ]
}

/// The whole page.
pub fn paper_html(result: &PaperResult) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Cloud-assisted control: the paper's evaluation</title>\
         <style>{STYLE}</style></head><body>\n<h1>Cloud-assisted control: the paper's evaluation</h1>\n"
    );
    out.push_str("<h2>Run</h2>");
    out.push_str(TABLE_OPEN);
    out.push_str(" class=\"params\"><tr><th>parameter</th><th>value</th></tr>");
    for (parameter, value) in run_parameters(result) {
        let _ = write!(out, "<tr><td>{parameter}</td><td>{value}</td></tr>");
    }
    out.push_str(TABLE_CLOSE);
    out.push('\n');
    out.push_str("<h2>Table I: closed loop and horizon use</h2>\n<p class=\"note\">Closed loop %: samples whose input is a fresh MPC answer. \
        Group columns: fraction of all samples assisted by a horizon in the group (they add up to the closed-loop share). \
        From <a href=\"table1.csv\">table1.csv</a>.</p>\n");
    table1(&mut out, result);
    out.push_str("<h2>Comparison with the paper</h2>\n");
    comparison(&mut out, result);
    out.push_str("<h2>Figures</h2>\n");
    figure(
        &mut out,
        "fig5",
        &format!(
            "Fig. 5 I-IV: ball position x1 against time, with the {} m ends of the beam and the reference (gray, dashed)",
            x1_bounds(&result.scenarios, |_| true)
        ),
    );
    figure(
        &mut out,
        "fig6_exec_times",
        "Fig. 6: execution time per horizon of every executed invocation of the Fig. 5-IV runs; boxes are quartiles, whiskers 1.5 IQR, outliers not drawn",
    );
    figure(
        &mut out,
        "fig7_latency",
        &format!(
            "Fig. 7: network delays drawn in assisted-lambda-a (A) and assisted-badnet-b (B); the dashed line is the {} ms period",
            result
                .get("assisted-lambda-a")
                .map_or_else(|| "-".into(), |o| short(o.run.spec().dt_s * 1000.0))
        ),
    );
    let horizons: Vec<String> = crate::example::HORIZONS
        .iter()
        .map(u32::to_string)
        .collect();
    figure(
        &mut out,
        "example_horizons",
        &format!(
            "Section IV.E (Fig. lqr_and_mpc, cloudcontrol): constraint box, terminal set, the LQR and MPCs with N = {} from beta = {}; a cross marks where an MPC became infeasible. The paper's beta {} is infeasible for every horizon with the nominal model",
            horizons.join(", "),
            point(result.horizons.beta),
            point(crate::example::PAPER_BETA)
        ),
    );
    figure(
        &mut out,
        "example_connection_loss",
        &format!(
            "Section IV.E (Fig. openloop, finale): the assisted controller with N = {} on the model-error plant ({}); after the first answer the connection is lost: open loop (orange), gradual shift (magenta), no loss (blue)",
            result
                .example_horizon()
                .map_or_else(|| "-".into(), |n| n.to_string()),
            result
                .examples
                .first()
                .map_or_else(|| "-".into(), model_error)
        ),
    );
    out.push_str("<h2>Metrics</h2>\n<p class=\"note\">Rise (10-90%) and settling (2%) times are means over the reference steps; \
        overshoot is the largest. Lost = request, response or connection-loss window. Every number is in \
        <a href=\"summary.json\">summary.json</a>.</p>\n");
    let all: Vec<&Outcome> = result.all().collect();
    metrics_table(&mut out, &all);
    nonlinear::section(&mut out, result);
    out.push_str("<h2>Files</h2><ul>\n");
    for o in &all {
        file_item(&mut out, o);
    }
    out.push_str("</ul>\n</body></html>\n");
    out
}

/// One run's line of a file list: its trajectory and invocation CSVs.
fn file_item(out: &mut String, o: &Outcome) {
    let _ = writeln!(
        out,
        "<li><a href=\"{0}.csv\">{0}.csv</a> (trajectory), <a href=\"invocations/{0}.csv\">invocations/{0}.csv</a>: {1} (plant: {2})</li>",
        esc(o.run.name()),
        esc(&o.run.prepared.scenario.file.description),
        esc(&o.run.prepared.plant_source().describe())
    );
}

#[cfg(test)]
mod tests;
