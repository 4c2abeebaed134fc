//! Metrics of a run: Table I (closed-loop share, horizon groups), constraint
//! violations, tracking errors, step responses, invocation fates, execution times.
//!
//! Definitions, per run of `S` samples (`t_k`, `k = 0 .. S-1`, period `dt`):
//!
//! * **closed-loop percentage**: `100 x (samples in assisted mode) / S`, the share of
//!   samples whose input is a fresh MPC answer (the paper's "MPC operates in closed
//!   loop"). Sample 0 never is: nothing can have been asked before it.
//! * **horizon-group fractions** (Table I): the fraction of *all* samples whose input
//!   is a fresh answer of a horizon in the group `6`, `7-9`, `10-12`, `13-15`, `16-18`,
//!   `19-22`; they add up to the closed-loop share, as the paper's columns do.
//! * **constraint violation**: `max |x1|`; time outside = `dt x` the samples where any
//!   state is outside its bounds (by more than `plant_model::tolerance::BOUND_TOL`);
//!   the largest violation.
//! * **IAE / ISE**: `Σ |r - x1| dt` and `Σ (r - x1)^2 dt`.
//! * **per reference step** (from `a` to `b` at `t_s`, until the next step): 10-90%
//!   rise time, 2% settling time (after which `|x1 - b| <= 0.02 |b - a|` to the end of
//!   the window; `null` if it never settles), overshoot in % of `|b - a|`.

use std::collections::BTreeMap;

use controller_fmu::core::{Mode, Node};
use mpc_protocol::Status;
// A state counts as outside its bounds when it is beyond them by more than the
// workspace's tolerance: the MPC meets its constraints to the solver's feasibility
// tolerance, so a plan that rides a bound may pass it by a few 1e-8.
use plant_model::tolerance::{BOUND_TOL, allowance, within};
use serde::Serialize;

use crate::results::run::RunResult;
use crate::sim::{Fate, Invocation};
use crate::stats::{BoxSummary, box_summary, quantile_sorted};

/// The horizon groups of the paper's Table I, inclusive.
pub const HORIZON_GROUPS: [(u32, u32); 6] =
    [(6, 6), (7, 9), (10, 12), (13, 15), (16, 18), (19, 22)];

/// Column names of the groups in `table1.csv`.
pub const GROUP_COLUMNS: [&str; 6] = ["h6", "h7_9", "h10_12", "h13_15", "h16_18", "h19_22"];

/// Step-response figures of one reference step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Time of the step, s.
    pub t_s: f64,
    /// Set-point before.
    pub from: f64,
    /// Set-point after.
    pub to: f64,
    /// 10-90% rise time, s.
    pub rise_time_s: Option<f64>,
    /// 2% settling time, s.
    pub settling_time_s: Option<f64>,
    /// Overshoot, % of the step.
    pub overshoot_pct: f64,
}

/// What became of the invocations.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct InvocationCounts {
    /// Invocations made.
    pub total: u64,
    /// Arrived in time.
    pub delivered: u64,
    /// Arrived too late (or timed out).
    pub late: u64,
    /// Request packet lost.
    pub lost_request: u64,
    /// Response packet lost.
    pub lost_response: u64,
    /// Lost in a connection-loss window.
    pub lost_outage: u64,
    /// Rejected by the function.
    pub rejected: u64,
    /// Failed connection to a real endpoint.
    pub failed: u64,
    /// Cold starts drawn.
    pub cold_starts: u64,
    /// Wrong answers (see `harness::wrong`) that arrived in time.
    pub wrong_delivered: u64,
}

/// What the controller saw in the responses handed to it.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ResultCounts {
    /// Optimal results that the controller certified.
    pub valid: u64,
    /// Results with status infeasible.
    pub infeasible: u64,
    /// Results with status skipped.
    pub skipped: u64,
    /// Results with status failed.
    pub failed: u64,
    /// Results the controller discarded (wrong problem or spec, horizon not asked, a
    /// plan that failed certification).
    pub discarded: u64,
    /// [`ResultCounts::discarded`] by reason (`model`, `terminal`, ...; the reasons of
    /// `controller_fmu::core::DiscardReason`), the reasons that occurred only.
    pub discarded_by_reason: std::collections::BTreeMap<String, u64>,
    /// Transition samples whose blended input the one-step guard moved.
    pub guarded: u64,
    /// Responses for another sample.
    pub stale_seq: u64,
    /// Assisted samples whose plan came from the edge.
    pub edge_used: u64,
}

/// Quantiles of a set of delays, ms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DelaySummary {
    /// Number of values.
    pub n: usize,
    /// Mean.
    pub mean_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

fn delay_summary(xs: &[f64]) -> Option<DelaySummary> {
    if xs.is_empty() {
        return None;
    }
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    Some(DelaySummary {
        n: s.len(),
        mean_ms: crate::stats::mean(&s),
        p50_ms: quantile_sorted(&s, 0.5),
        p95_ms: quantile_sorted(&s, 0.95),
        max_ms: s[s.len() - 1],
    })
}

/// Samples per mode.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ModeCounts {
    /// Local LQR.
    pub local: u64,
    /// Fresh MPC answer.
    pub assisted: u64,
    /// Gradual shift on a stored plan.
    pub transition: u64,
}

/// All metrics of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Scenario.
    pub scenario: String,
    /// Samples simulated.
    pub samples: usize,
    /// % of samples in closed loop with the MPC.
    pub closed_loop_pct: f64,
    /// Fractions of all samples per Table I group (keys as [`GROUP_COLUMNS`]).
    pub horizon_groups: BTreeMap<String, f64>,
    /// Fraction of all samples assisted by each horizon.
    pub horizon_fractions: BTreeMap<u32, f64>,
    /// Samples per mode.
    pub modes: ModeCounts,
    /// Largest |x1|.
    pub max_abs_x1: f64,
    /// Bound of x1 the figures draw (the upper state bound).
    pub x1_bound: f64,
    /// |x1| exceeded its bound.
    pub leaves_x1_bounds: bool,
    /// Time with any state outside its bounds, s.
    pub time_outside_s: f64,
    /// Largest amount by which a state left its bounds (0 if never).
    pub max_violation: f64,
    /// Integral of |r - x1|, m s.
    pub iae: f64,
    /// Integral of (r - x1)^2, m^2 s.
    pub ise: f64,
    /// Per reference step.
    pub steps: Vec<StepMetrics>,
    /// Invocation fates, both nodes.
    pub invocations: InvocationCounts,
    /// Invocation fates of the edge node alone.
    pub edge_invocations: InvocationCounts,
    /// What the controller saw.
    pub results: ResultCounts,
    /// Simulated execution time per horizon, of every executed invocation, ms.
    pub exec_ms_by_horizon: BTreeMap<u32, BoxSummary>,
    /// Drawn cloud network latencies.
    pub cloud_latency: Option<DelaySummary>,
    /// Measured round trips of real endpoints.
    pub measured_rtt: Option<DelaySummary>,
}

fn count(inv: &[&Invocation]) -> InvocationCounts {
    let mut c = InvocationCounts::default();
    for i in inv {
        c.total += 1;
        c.cold_starts += u64::from(i.cold_start);
        c.wrong_delivered += u64::from(i.wrong.is_some() && i.fate == Fate::Delivered);
        match i.fate {
            Fate::Delivered => c.delivered += 1,
            Fate::Late => c.late += 1,
            Fate::LostRequest => c.lost_request += 1,
            Fate::LostResponse => c.lost_response += 1,
            Fate::LostOutage => c.lost_outage += 1,
            Fate::Rejected(_) => c.rejected += 1,
            Fate::Failed(_) => c.failed += 1,
        }
    }
    c
}

/// Computes every metric of a run.
pub fn compute(run: &RunResult) -> Metrics {
    let s = run.rows.len().max(1) as f64;
    let dt = run.spec().dt_s;
    let mut modes = ModeCounts::default();
    let mut per_horizon: BTreeMap<u32, u64> = BTreeMap::new();
    for row in &run.rows {
        match row.mode {
            Mode::Local => modes.local += 1,
            Mode::Assisted => {
                modes.assisted += 1;
                *per_horizon.entry(row.horizon).or_default() += 1;
            }
            Mode::Transition => modes.transition += 1,
        }
    }
    let horizon_fractions: BTreeMap<u32, f64> = per_horizon
        .iter()
        .map(|(&h, &c)| (h, c as f64 / s))
        .collect();
    let horizon_groups = HORIZON_GROUPS
        .iter()
        .zip(GROUP_COLUMNS)
        .map(|(&(lo, hi), name)| {
            let c: u64 = per_horizon.range(lo..=hi).map(|(_, c)| *c).sum();
            (name.to_string(), c as f64 / s)
        })
        .collect();

    let x1_bound = run.x1_bounds().1;
    let bounds = run.recorded_bounds();
    let mut max_abs_x1: f64 = 0.0;
    let mut outside = 0usize;
    let mut max_violation: f64 = 0.0;
    let (mut iae, mut ise) = (0.0, 0.0);
    for row in &run.rows {
        let x1 = row.x.first().copied().unwrap_or(0.0);
        max_abs_x1 = max_abs_x1.max(x1.abs());
        let mut out = false;
        for (i, &x) in row.x.iter().enumerate() {
            let (lo, hi) = bounds[i];
            if !within(x, lo, hi, BOUND_TOL) {
                let v = (x - hi).max(lo - x);
                out = true;
                max_violation = max_violation.max(v);
            }
        }
        outside += usize::from(out);
        let e = row.r - x1;
        iae += e.abs() * dt;
        ise += e * e * dt;
    }

    let steps = run
        .steps
        .iter()
        .enumerate()
        .map(|(i, &(t_s, from, to))| {
            let end = run.steps.get(i + 1).map_or(f64::INFINITY, |s| s.0);
            step_metrics(run, t_s, end, from, to)
        })
        .collect();

    let all: Vec<&Invocation> = run.invocations.iter().collect();
    let edge: Vec<&Invocation> = run
        .invocations
        .iter()
        .filter(|i| i.node == Node::Edge)
        .collect();
    let st = &run.controller_stats;
    let mut exec: BTreeMap<u32, Vec<f64>> = BTreeMap::new();
    for inv in &run.invocations {
        for h in &inv.horizons {
            if h.status != Status::Skipped {
                exec.entry(h.horizon).or_default().push(h.exec_ms);
            }
        }
    }
    let exec_ms_by_horizon = exec
        .into_iter()
        .filter_map(|(h, xs)| box_summary(&xs).map(|b| (h, b)))
        .collect();
    let latencies: Vec<f64> = run
        .invocations
        .iter()
        .filter(|i| i.node == Node::Cloud)
        .map(|i| i.latency_ms)
        .collect();
    let rtts: Vec<f64> = run.invocations.iter().filter_map(|i| i.rtt_ms).collect();
    Metrics {
        scenario: run.name().to_string(),
        samples: run.rows.len(),
        closed_loop_pct: 100.0 * modes.assisted as f64 / s,
        horizon_groups,
        horizon_fractions,
        modes,
        max_abs_x1,
        x1_bound,
        leaves_x1_bounds: max_abs_x1 > x1_bound + allowance(BOUND_TOL, x1_bound),
        time_outside_s: outside as f64 * dt,
        max_violation,
        iae,
        ise,
        steps,
        invocations: count(&all),
        edge_invocations: count(&edge),
        results: ResultCounts {
            valid: st.valid,
            infeasible: st.infeasible,
            skipped: st.skipped,
            failed: st.failed,
            discarded: st.discarded.total(),
            discarded_by_reason: st
                .discarded
                .nonzero()
                .map(|(reason, count)| (reason.as_str().to_owned(), count))
                .collect(),
            guarded: st.guarded,
            stale_seq: st.stale_seq,
            edge_used: st.edge_used,
        },
        exec_ms_by_horizon,
        cloud_latency: delay_summary(&latencies),
        measured_rtt: delay_summary(&rtts),
    }
}

fn step_metrics(run: &RunResult, t_s: f64, end_s: f64, from: f64, to: f64) -> StepMetrics {
    let delta = to - from;
    let window: Vec<(f64, f64)> = run
        .rows
        .iter()
        .filter(|r| r.t_s >= t_s - 1e-9 && r.t_s < end_s - 1e-9)
        .map(|r| (r.t_s, r.x.first().copied().unwrap_or(0.0)))
        .collect();
    if delta == 0.0 || window.is_empty() {
        return StepMetrics {
            t_s,
            from,
            to,
            rise_time_s: None,
            settling_time_s: None,
            overshoot_pct: 0.0,
        };
    }
    let progress = |x: f64| (x - from) / delta;
    let t10 = window
        .iter()
        .find(|(_, x)| progress(*x) >= 0.1)
        .map(|p| p.0);
    let t90 = window
        .iter()
        .find(|(_, x)| progress(*x) >= 0.9)
        .map(|p| p.0);
    let rise_time_s = match (t10, t90) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let band = 0.02 * delta.abs();
    let settling_time_s = match window.iter().rposition(|(_, x)| (x - to).abs() > band) {
        None => Some(0.0),
        Some(i) if i + 1 < window.len() => Some(window[i + 1].0 - t_s),
        Some(_) => None,
    };
    let overshoot = window
        .iter()
        .map(|(_, x)| (x - to) * delta.signum())
        .fold(0.0, f64::max);
    StepMetrics {
        t_s,
        from,
        to,
        rise_time_s,
        settling_time_s,
        overshoot_pct: 100.0 * overshoot / delta.abs(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Row;

    /// A one-state problem with `dt = 0.1` s and `-1 <= x <= 1`, prepared once.
    fn prepared() -> std::sync::Arc<crate::sim::Prepared> {
        static PREPARED: std::sync::OnceLock<std::sync::Arc<crate::sim::Prepared>> =
            std::sync::OnceLock::new();
        PREPARED
            .get_or_init(|| {
                let dir = std::env::temp_dir();
                let spec = dir.join(format!("harness-metrics-{}.toml", std::process::id()));
                std::fs::write(
                    &spec,
                    "name = \"metrics-unit-box\"\ndt = 0.1\nA = 1.0\nB = 0.1\nQ = 1.0\nR = 1.0\n\
                     x_min = [-1.0]\nx_max = [1.0]\nu_min = [-10.0]\nu_max = [10.0]\n",
                )
                .unwrap();
                let text = format!(
                    "name = \"t\"\nproblem = {:?}\nduration_s = 0.6\n[controller]\nhorizons = \"6,7\"\n",
                    spec.display().to_string()
                );
                let scenario = crate::scenario::Scenario::from_toml(&text, "t", &dir).unwrap();
                let engine = mpc_function::Engine::empty(Default::default()).unwrap();
                let prepared =
                    crate::sim::Prepared::new(&scenario, &crate::sim::Problems::new(engine));
                std::fs::remove_file(&spec).unwrap();
                std::sync::Arc::new(prepared.unwrap())
            })
            .clone()
    }

    fn run_with(rows: Vec<Row>) -> RunResult {
        RunResult {
            prepared: prepared(),
            seed: 1,
            rows,
            invocations: Vec::new(),
            controller_stats: Default::default(),
            steps: vec![(0.0, 0.0, 1.0)],
            outages: Vec::new(),
            transport: String::new(),
            reproducible: true,
        }
    }

    fn row(k: usize, x: f64, mode: Mode, horizon: u32) -> Row {
        Row {
            t_s: k as f64 * 0.1,
            r: 1.0,
            x: vec![x],
            u: vec![0.0],
            mode,
            horizon,
            beta: 0.0,
        }
    }

    #[test]
    fn table_one_columns_add_up_to_the_closed_loop_share() {
        let rows = vec![
            row(0, 0.0, Mode::Local, 0),
            row(1, 0.05, Mode::Assisted, 6),
            row(2, 0.5, Mode::Assisted, 7),
            row(3, 0.95, Mode::Transition, 7),
            row(4, 1.1, Mode::Assisted, 22),
            row(5, 1.0, Mode::Local, 0),
            row(6, 1.0, Mode::Local, 0),
        ];
        let m = compute(&run_with(rows));
        assert!((m.closed_loop_pct - 300.0 / 7.0).abs() < 1e-12);
        let sum: f64 = m.horizon_groups.values().sum();
        assert!((sum * 100.0 - m.closed_loop_pct).abs() < 1e-9);
        assert!((m.horizon_groups["h6"] - 1.0 / 7.0).abs() < 1e-12);
        assert!((m.horizon_groups["h7_9"] - 1.0 / 7.0).abs() < 1e-12);
        assert!((m.horizon_groups["h19_22"] - 1.0 / 7.0).abs() < 1e-12);
        assert_eq!(m.modes.transition, 1);
        // x1 = 1.1 leaves the unit box by 0.1 for one sample.
        assert!(m.leaves_x1_bounds);
        assert!((m.max_violation - 0.1).abs() < 1e-12);
        assert!((m.time_outside_s - 0.1).abs() < 1e-12);
        // Step 0 -> 1: 10% reached at 0.2 s (0.5), 90% at 0.3 s, rise 0.1 s.
        let st = &m.steps[0];
        assert!((st.rise_time_s.unwrap() - 0.1).abs() < 1e-12);
        assert!((st.overshoot_pct - 10.0).abs() < 1e-9);
        // Inside the 2% band from 0.5 s on.
        assert!((st.settling_time_s.unwrap() - 0.5).abs() < 1e-12);
        let iae: f64 = [1.0, 0.95, 0.5, 0.05, 0.1, 0.0, 0.0].iter().sum::<f64>() * 0.1;
        assert!((m.iae - iae).abs() < 1e-12);
    }

    proptest::proptest! {
        #[test]
        fn groups_add_up_and_times_are_bounded(
            samples in proptest::collection::vec((0u8..3, 6u32..=22, -2.0..2.0f64), 1..200),
        ) {
            let rows: Vec<Row> = samples
                .iter()
                .enumerate()
                .map(|(k, &(mode, h, x))| {
                    let mode = Mode::from_u8(mode).unwrap();
                    row(k, x, mode, if mode == Mode::Local { 0 } else { h })
                })
                .collect();
            let n = rows.len();
            let m = compute(&run_with(rows));
            let sum: f64 = m.horizon_groups.values().sum();
            proptest::prop_assert!((100.0 * sum - m.closed_loop_pct).abs() < 1e-9);
            proptest::prop_assert!(m.closed_loop_pct >= 0.0 && m.closed_loop_pct <= 100.0);
            proptest::prop_assert!(m.time_outside_s <= n as f64 * 0.1 + 1e-12);
            proptest::prop_assert_eq!(m.modes.local + m.modes.assisted + m.modes.transition, n as u64);
            proptest::prop_assert_eq!(m.leaves_x1_bounds, m.max_abs_x1 > 1.0 + 2.0 * BOUND_TOL);
        }
    }

    #[test]
    fn unsettled_step_has_no_settling_time() {
        let rows = (0..5).map(|k| row(k, 0.5, Mode::Local, 0)).collect();
        let m = compute(&run_with(rows));
        assert_eq!(m.steps[0].settling_time_s, None);
        assert_eq!(m.steps[0].rise_time_s, None);
        assert!(!m.leaves_x1_bounds);
        assert_eq!(m.closed_loop_pct, 0.0);
    }
}
