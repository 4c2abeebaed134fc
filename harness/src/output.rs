//! Files of a run: trajectory CSVs, `table1.csv`, invocation logs, `nonlinear.csv`. Numbers are written
//! with a fixed number of decimals (and `-0` as `0`, see [`num`]), so the same run gives
//! the same bytes.

use std::fmt::Write as _;
use std::path::Path;

use controller_fmu::core::Node;

use crate::metrics::{GROUP_COLUMNS, Metrics};
use crate::results::Outcome;
use crate::results::RunResult;
use crate::text::num;

/// Header of `table1.csv`: the scenario, its closed-loop share and the six horizon-group
/// fractions of the paper's Table I.
pub const TABLE1_HEADER: &str = "scenario,closed_loop_pct,h6,h7_9,h10_12,h13_15,h16_18,h19_22";

/// The trajectory CSV: `t,r,x1..xn,u (u1..um),mode,horizon,beta`, one row per sample.
/// `mode` is the FMU's integer: 0 local, 1 assisted, 2 transition. With a plant FMU
/// without state variables the measured outputs stand in for the states, and their
/// columns are `y1..yp`.
pub fn trajectory_csv(run: &RunResult) -> String {
    let n = run.rows.first().map_or(0, |r| r.x.len());
    let m = run.rows.first().map_or(0, |r| r.u.len());
    let state = if run.states_recorded() { "x" } else { "y" };
    let mut out = String::from("t,r");
    for i in 1..=n {
        let _ = write!(out, ",{state}{i}");
    }
    if m == 1 {
        out.push_str(",u");
    } else {
        for j in 1..=m {
            let _ = write!(out, ",u{j}");
        }
    }
    out.push_str(",mode,horizon,beta\n");
    for row in &run.rows {
        let _ = write!(out, "{},{}", num(row.t_s, 3), num(row.r, 6));
        for x in &row.x {
            let _ = write!(out, ",{}", num(*x, 9));
        }
        for u in &row.u {
            let _ = write!(out, ",{}", num(*u, 9));
        }
        let _ = writeln!(
            out,
            ",{},{},{}",
            row.mode.as_i32(),
            row.horizon,
            num(row.beta, 6)
        );
    }
    out
}

/// Every invocation: `node,seq,depart_s,latency_ms,cold_start,exec_ms,rtt_ms,fate,wrong,horizons,statuses,iterations`
/// (`wrong`: the kind of a wrong answer, empty for an honest one).
pub fn invocations_csv(run: &RunResult) -> String {
    let mut out = String::from(
        "node,seq,depart_s,latency_ms,cold_start,exec_ms,rtt_ms,fate,wrong,horizons,statuses,iterations\n",
    );
    for inv in &run.invocations {
        let node = match inv.node {
            Node::Cloud => "cloud",
            Node::Edge => "edge",
        };
        let join = |f: &dyn Fn(&crate::sim::HorizonOutcome) -> String| {
            inv.horizons.iter().map(f).collect::<Vec<_>>().join(";")
        };
        let _ = writeln!(
            out,
            "{node},{},{},{},{},{},{},{},{},{},{},{}",
            inv.seq,
            num(inv.depart_s, 3),
            num(inv.latency_ms, 4),
            u8::from(inv.cold_start),
            inv.exec_ms.map_or(String::new(), |v| num(v, 4)),
            inv.rtt_ms.map_or(String::new(), |v| num(v, 3)),
            inv.fate.as_str(),
            inv.wrong.map_or("", |w| w.as_str()),
            join(&|h| h.horizon.to_string()),
            join(&|h| h.status.as_str().to_string()),
            join(&|h| h.iterations.to_string()),
        );
    }
    out
}

/// One `table1.csv` line.
pub fn table1_line(m: &Metrics) -> String {
    let mut line = format!("{},{}", m.scenario, num(m.closed_loop_pct, 2));
    for col in GROUP_COLUMNS {
        let _ = write!(
            line,
            ",{}",
            num(m.horizon_groups.get(col).copied().unwrap_or(0.0), 4)
        );
    }
    line
}

/// `table1.csv` for a set of runs, in the order given.
pub fn table1_csv(metrics: &[&Metrics]) -> String {
    let mut out = format!("{TABLE1_HEADER}\n");
    for m in metrics {
        out.push_str(&table1_line(m));
        out.push('\n');
    }
    out
}

/// Header of `nonlinear.csv`, the table of `harness paper`'s nonlinear section.
pub const NONLINEAR_HEADER: &str = "scenario,problem,plant,closed_loop_pct,max_abs_x1,x1_bound,samples,samples_outside_x1,first_outside_x1_s";

/// `nonlinear.csv`: one row per outcome, in the order given; `first_outside_x1_s` is
/// empty when x1 never leaves its bounds.
pub fn nonlinear_csv(outcomes: &[Outcome]) -> String {
    let mut out = format!("{NONLINEAR_HEADER}\n");
    for o in outcomes {
        let m = &o.metrics;
        let facts = crate::nonlinear::facts(o);
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            m.scenario,
            o.run.prepared.problem,
            o.run.prepared.plant.name,
            num(m.closed_loop_pct, 2),
            num(m.max_abs_x1, 6),
            num(m.x1_bound, 6),
            m.samples,
            facts.samples_outside_x1,
            facts
                .first_outside_x1
                .map_or(String::new(), |f| num(f.t_s, 3)),
        );
    }
    out
}

/// Writes `text` to `dir/name`, naming the file on failure.
pub fn write(dir: &Path, name: &str, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}
