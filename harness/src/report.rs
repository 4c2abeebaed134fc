//! `report.html`: one self-describing page with Table I, the metrics, every figure and
//! the run parameters, and a comparison with the paper's Table I. Figures are linked
//! files next to it (PNG shown, SVG linked), so the page opens from disk in any browser.

use std::fmt::Write as _;

use crate::metrics::{GROUP_COLUMNS, Metrics};
use crate::output::num;
use crate::paper::{Outcome, PAPER_TABLE1, PAPER_UNPRINTED_COLUMN, PaperOptions, PaperResult};

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}\
th{background:#eee}td:first-child,th:first-child{text-align:left}figure{margin:1.5em 0}img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:14px;color:#444;margin-top:.4em}code{background:#f4f4f4;padding:0 3px}.worse{color:#a00}.note{font-size:14px;color:#444}.params td{text-align:left}";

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
    out.push_str("<table><tr><th>scenario</th><th>closed loop %</th>");
    for c in GROUP_COLUMNS {
        let _ = write!(
            out,
            "<th>{}</th>",
            c.trim_start_matches('h').replace('_', "-")
        );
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
    out.push_str("</table>\n");
}

fn paper_table(out: &mut String) {
    out.push_str("<table><tr><th>paper column</th><th>closed loop %</th>");
    for c in GROUP_COLUMNS {
        let _ = write!(
            out,
            "<th>{}</th>",
            c.trim_start_matches('h').replace('_', "-")
        );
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
    out.push_str("</tr></table>\n");
}

fn metrics_table(out: &mut String, outcomes: &[&Outcome]) {
    out.push_str(
        "<table><tr><th>scenario</th><th>max |x1|</th><th>time outside (s)</th><th>IAE</th><th>ISE</th>\
         <th>rise (s)</th><th>settling (s)</th><th>overshoot %</th><th>invocations</th><th>delivered</th><th>late</th>\
         <th>lost</th><th>infeasible</th><th>wrong answers</th><th>discarded</th><th>local / assisted / transition</th></tr>\n",
    );
    for o in outcomes {
        let m: &Metrics = &o.metrics;
        let rise = mean_opt(m.steps.iter().map(|s| s.rise_time_s));
        let settle = mean_opt(m.steps.iter().map(|s| s.settling_time_s));
        let overshoot = m.steps.iter().map(|s| s.overshoot_pct).fold(0.0, f64::max);
        let lost =
            m.invocations.lost_request + m.invocations.lost_response + m.invocations.lost_outage;
        let cls = if m.leaves_x1_bounds {
            " class=\"worse\""
        } else {
            ""
        };
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td{cls}>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} / {} / {}</td></tr>",
            esc(&m.scenario),
            num(m.max_abs_x1, 4),
            num(m.time_outside_s, 2),
            num(m.iae, 3),
            num(m.ise, 4),
            opt_s(rise),
            opt_s(settle),
            num(overshoot, 1),
            m.invocations.total,
            m.invocations.delivered,
            m.invocations.late,
            lost,
            m.results.infeasible,
            m.invocations.wrong_delivered,
            esc(&discards(m)),
            m.modes.local,
            m.modes.assisted,
            m.modes.transition
        );
    }
    out.push_str("</table>\n");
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
                "the LQR with full set-point steps leaves +-0.55 (max |x1| = {}) and the limited one does not ({})",
                num(full.max_abs_x1, 4),
                num(lim.max_abs_x1, 4)
            ),
        ));
    }
    let assisted: Vec<&Outcome> = result
        .scenarios
        .iter()
        .filter(|o| o.run.name.starts_with("assisted"))
        .collect();
    let worst = assisted
        .iter()
        .map(|o| o.metrics.max_abs_x1)
        .fold(0.0, f64::max);
    checks.push((
        worst <= 0.55 + 1e-6,
        format!(
            "no assisted scenario leaves +-0.55 (largest max |x1| = {})",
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
            wrong.max_abs_x1 <= 0.55 + 1e-6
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
            .and_then(|m| m.horizon_groups.get("h6").copied())
            .unwrap_or(f64::NAN);
        let _ = writeln!(
            out,
            "<li>{label} ({name}): {}% here, {}% in the paper ({}{} points); horizon 6 used in {}% of the samples here, {}% there.</li>",
            num(ours, 1),
            num(paper_pct, 1),
            if ours >= paper_pct { "+" } else { "" },
            num(ours - paper_pct, 1),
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
    let h6_here = m("assisted-shortest")
        .and_then(|m| m.horizon_groups.get("h6").copied())
        .unwrap_or(f64::NAN);
    let _ = writeln!(
        out,
        "<p class=\"note\">In short: {within5} of the paper's 6 closed-loop shares are matched within 5 points; the \
         largest difference is {} points ({}). The horizon usage differs more: with the shortest-horizon \
         selection N = 6 carries {}% of the samples here against {}% in the paper. Likely causes, none of which \
         the paper lets us check: the MPC, its terminal set and the set-point steps follow this project's \
         ball-and-beam spec (Q = diag(400, 5, 0), R = 0.25, |x1| &lt;= 0.55, |u| &lt;= 10) and reference schedule \
         (the paper's ref.csv and controller tuning are unpublished), and they decide how often the short \
         horizons are feasible and how long the \"gradually decreasing horizon after a set-point change\" of \
         Fig. 5-II red lasts; \
         iteration counts come from Clarabel's interior-point method, not Matlab's quadprog, so the execution \
         times of eq. (exectime), and with them which invocations are late under distributions A and B, differ \
         from Fig. 6; a run has {samples} samples here (sample 0 is never assisted) where the paper's \
         percentages suggest about 400. The paper's source prints data column 8 under both II green and IV \
         orange and never prints column 5 (0.99 in 19-22, what a longest-horizon run gives; \
         assisted-longest has {longest} in 19-22 here), so its II green row is probably a typesetting error.</p>",
        num(worst_diff, 1),
        esc(worst_name),
        num(100.0 * h6_here, 1),
        num(100.0 * PAPER_TABLE1[0].3[0], 1),
        samples = m("assisted-shortest").map_or(0, |m| m.samples),
        longest = num(
            m("assisted-longest")
                .and_then(|m| m.horizon_groups.get("h19_22").copied())
                .unwrap_or(f64::NAN),
            2
        ),
    );
    paper_table(out);
}

/// The whole page.
pub fn paper_html(result: &PaperResult, options: &PaperOptions) -> String {
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Cloud-assisted control: the paper's evaluation</title>\
         <style>{STYLE}</style></head><body>\n<h1>Cloud-assisted control: the paper's evaluation</h1>\n"
    );
    let reproducible = result
        .scenarios
        .iter()
        .chain(&result.examples)
        .all(|o| o.run.reproducible);
    let _ = writeln!(
        out,
        "<h2>Run</h2><table class=\"params\"><tr><th>parameter</th><th>value</th></tr>\
         <tr><td>command</td><td><code>harness paper --seed {}</code></td></tr>\
         <tr><td>harness version</td><td>{}</td></tr>\
         <tr><td>cloud function</td><td>{}</td></tr><tr><td>edge function</td><td>{}</td></tr>\
         <tr><td>clock</td><td>{}</td></tr><tr><td>reproducible (same seed, same CSVs)</td><td>{}</td></tr>\
         <tr><td>simulation wall time</td><td>{} s</td></tr>\
         <tr><td>plant and controller</td><td>ball-and-beam, 20 Hz, horizons 6-22, per-horizon fan-out, set-point limit 0.4 in local mode, requests' deadline_ms 45</td></tr>\
         <tr><td>reference</td><td>0 -&gt; +0.52 at 0.5 s, -0.52 at 4.0 s, +0.52 at 6.5 s, -0.52 at 9.0 s, end 12 s</td></tr>\
         <tr><td>acceptance</td><td>a response counts if latency + execution time &lt;= 50 ms (the period)</td></tr>\
         <tr><td>execution time</td><td>1 ms x iterations x N / 20 (eq. exectime)</td></tr></table>",
        options.seed,
        env!("CARGO_PKG_VERSION"),
        esc(&options.cloud.describe()),
        esc(&options.edge.describe()),
        if options.realtime {
            "paced on the wall clock (--realtime)"
        } else {
            "simulated"
        },
        if reproducible {
            "yes"
        } else {
            "no (real endpoints, measured times or --realtime)"
        },
        num(result.elapsed_s, 2),
    );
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
        "Fig. 5 I-IV: ball position x1 against time, with the +-0.55 m ends of the beam and the reference (gray, dashed)",
    );
    figure(
        &mut out,
        "fig6_exec_times",
        "Fig. 6: execution time per horizon of every executed invocation of the Fig. 5-IV runs; boxes are quartiles, whiskers 1.5 IQR, outliers not drawn",
    );
    figure(
        &mut out,
        "fig7_latency",
        "Fig. 7: network delays drawn in assisted-lambda-a (A) and assisted-badnet-b (B); the dashed line is the 50 ms period",
    );
    figure(
        &mut out,
        "example_horizons",
        "Section IV.E (Fig. lqr_and_mpc, cloudcontrol): constraint box, terminal set, the LQR and MPCs with N = 5, 8, 10, 13 from beta = (3.0, 0.15); a cross marks where an MPC became infeasible. The paper's beta (3.2, 0.15) is infeasible for every horizon with the nominal model",
    );
    figure(
        &mut out,
        "example_connection_loss",
        "Section IV.E (Fig. openloop, finale): the assisted controller with N = 10 on the model-error plant (A[0][0] = 0.95); after the first answer the connection is lost: open loop (orange), gradual shift (magenta), no loss (blue)",
    );
    out.push_str("<h2>Metrics</h2>\n<p class=\"note\">Rise (10-90%) and settling (2%) times are means over the reference steps; \
        overshoot is the largest. Lost = request, response or connection-loss window. Every number is in \
        <a href=\"summary.json\">summary.json</a>.</p>\n");
    let all: Vec<&Outcome> = result.scenarios.iter().chain(&result.examples).collect();
    metrics_table(&mut out, &all);
    out.push_str("<h2>Files</h2><ul>\n");
    for o in &all {
        let _ = writeln!(
            out,
            "<li><a href=\"{0}.csv\">{0}.csv</a> (trajectory), <a href=\"invocations/{0}.csv\">invocations/{0}.csv</a>: {1}</li>",
            esc(&o.run.name),
            esc(&o.run.description)
        );
    }
    out.push_str("</ul>\n</body></html>\n");
    out
}
