//! The pointer-free byte format of [`Controller::save_state`].
//!
//! Little-endian throughout:
//!
//! ```text
//! "ACST" version:u16 (3) n:u32 m:u32 p:u32
//! next_seq:u64
//! x_prior:   flag:u8 [n f64]
//! output:    u[m f64] mode:u8 horizon:u32 beta:f64 x_hat[n f64]
//! pending:   flag:u8 [seq:u64 r:f64 r_local:f64 edge_horizon:u32 x_pred[n f64]]
//! plan:      flag:u8 [horizon:u32 first_seq:u64 inputs[horizon*m f64]]
//! stats:     count:u32 [count u64]   (the order of `stats_fields`)
//! ```
//!
//! The equilibria are not stored: they follow from `r` and the design. Written and read
//! with the crate's one state codec (`codec`), as the FMU's state is.

use nalgebra::DVector;

use super::config::MAX_HORIZON;
use super::{Controller, Mode, Pending, Plan, Stats};

pub use crate::codec::StateError;
use crate::codec::{Reader, Writer};

const MAGIC: &[u8; 4] = b"ACST";
const VERSION: u16 = 3;

/// Every counter of [`Stats`], in the saved order, by name: the one list that saving
/// and restoring walk. A new counter is one more line here (and a new [`VERSION`]).
fn stats_fields(s: &mut Stats) -> [(&'static str, &mut u64); 23] {
    let d = &mut s.discarded;
    [
        ("stats.steps", &mut s.steps),
        ("stats.step_errors", &mut s.step_errors),
        ("stats.requests", &mut s.requests),
        ("stats.responses", &mut s.responses),
        ("stats.valid", &mut s.valid),
        ("stats.stale_seq", &mut s.stale_seq),
        ("stats.infeasible", &mut s.infeasible),
        ("stats.skipped", &mut s.skipped),
        ("stats.failed", &mut s.failed),
        ("stats.local", &mut s.local),
        ("stats.assisted", &mut s.assisted),
        ("stats.transition", &mut s.transition),
        ("stats.edge_used", &mut s.edge_used),
        ("stats.guarded", &mut s.guarded),
        ("stats.discarded.problem", &mut d.problem),
        ("stats.discarded.fingerprint", &mut d.fingerprint),
        ("stats.discarded.horizon", &mut d.horizon),
        ("stats.discarded.malformed", &mut d.malformed),
        ("stats.discarded.input_bound", &mut d.input_bound),
        ("stats.discarded.first_state", &mut d.first_state),
        ("stats.discarded.model", &mut d.model),
        ("stats.discarded.state_bound", &mut d.state_bound),
        ("stats.discarded.terminal", &mut d.terminal),
    ]
}

fn write_stats(w: &mut Writer, stats: &Stats) {
    let mut copy = *stats;
    let fields = stats_fields(&mut copy);
    w.len(fields.len());
    for (_, v) in fields {
        w.u64(*v);
    }
}

fn read_stats(r: &mut Reader<'_>) -> Result<Stats, StateError> {
    let mut stats = Stats::default();
    let fields = stats_fields(&mut stats);
    if r.len("stats")? != fields.len() {
        return Err(StateError::Invalid("stats"));
    }
    for (what, v) in fields {
        *v = r.u64(what)?;
    }
    Ok(stats)
}

fn dim(v: usize) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}

pub(super) fn save(c: &Controller) -> Vec<u8> {
    let n = c.dims.states;
    let m = c.dims.inputs;
    let mut w = Writer::with_capacity(128 + 16 * n + 8 * m * 32);
    w.tag(MAGIC, VERSION);
    w.u32(dim(n));
    w.u32(dim(m));
    w.u32(dim(c.outputs));
    w.u64(c.next_seq);
    w.flag(c.x_prior.is_some());
    if let Some(x) = &c.x_prior {
        w.f64s(x.as_slice());
    }
    w.f64s(&c.output.u);
    w.u8(c.output.mode as u8);
    w.u32(c.output.horizon);
    w.f64(c.output.beta);
    w.f64s(&c.output.x_hat);
    w.flag(c.pending.is_some());
    if let Some(p) = &c.pending {
        w.u64(p.seq);
        w.f64(p.r);
        w.f64(p.r_local);
        w.u32(p.edge_horizon);
        w.f64s(p.x_pred.as_slice());
    }
    w.flag(c.plan.is_some());
    if let Some(p) = &c.plan {
        w.u32(p.horizon);
        w.u64(p.first_seq);
        w.f64s(&p.inputs);
    }
    write_stats(&mut w, &c.stats);
    w.0
}

pub(super) fn restore(c: &mut Controller, bytes: &[u8]) -> Result<(), StateError> {
    let n = c.dims.states;
    let m = c.dims.inputs;
    let mut r = Reader::new(bytes);
    r.tag(MAGIC, VERSION, "assisted controller")?;
    for (field, want) in [("states", n), ("inputs", m), ("outputs", c.outputs)] {
        let got = r.u32(field)?;
        if got != dim(want) {
            return Err(StateError::Dimension {
                field,
                got,
                want: dim(want),
            });
        }
    }
    let next_seq = r.u64("next_seq")?;
    if next_seq == 0 {
        return Err(StateError::Invalid("next_seq"));
    }
    let x_prior = if r.flag("x_prior")? {
        Some(DVector::from_vec(r.f64s(n, "x_prior")?))
    } else {
        None
    };
    let u = r.f64s(m, "output.u")?;
    let bounded = DVector::from_column_slice(&u);
    if !c.design.input_admissible(&bounded, 0.0) {
        return Err(StateError::Invalid("output.u"));
    }
    let mode = Mode::from_u8(r.u8("output.mode")?).ok_or(StateError::Invalid("output.mode"))?;
    let horizon = r.u32("output.horizon")?;
    let beta = r.f64("output.beta")?;
    if !(0.0..=1.0).contains(&beta) || horizon > MAX_HORIZON {
        return Err(StateError::Invalid("output"));
    }
    let x_hat = r.f64s(n, "output.x_hat")?;
    let pending = if r.flag("pending")? {
        let seq = r.u64("pending.seq")?;
        // The pending request is always the last sample begun.
        if seq.checked_add(1) != Some(next_seq) {
            return Err(StateError::Invalid("pending.seq"));
        }
        let r_cloud = r.f64("pending.r")?;
        let r_local = r.f64("pending.r_local")?;
        let edge_horizon = r.u32("pending.edge_horizon")?;
        let x_pred = DVector::from_vec(r.f64s(n, "pending.x_pred")?);
        if edge_horizon > MAX_HORIZON {
            return Err(StateError::Invalid("pending.edge_horizon"));
        }
        let eq_local = c
            .design
            .setpoint_equilibrium(r_local)
            .map_err(|_| StateError::Invalid("pending.r_local"))?;
        let x_req = super::snap_to_bounds(&c.design, &x_pred);
        // The reference the pending request was made for (a sample keeps `r` itself).
        let eq_cloud = c
            .design
            .setpoint_equilibrium(super::cloud_setpoint(&c.design, r_cloud))
            .map_err(|_| StateError::Invalid("pending.r"))?;
        let (terminal_rhs, terminal_limit) =
            super::certify::terminal_rows(&c.design, &eq_cloud.theta);
        Some(Pending {
            x_ref: eq_cloud.x,
            terminal_limit,
            terminal_rhs,
            seq,
            x_req,
            x_pred,
            r: r_cloud,
            r_local,
            eq_local,
            edge_horizon,
        })
    } else {
        None
    };
    let plan = if r.flag("plan")? {
        let horizon = r.u32("plan.horizon")?;
        if horizon == 0 || horizon > MAX_HORIZON {
            return Err(StateError::Invalid("plan.horizon"));
        }
        let first_seq = r.u64("plan.first_seq")?;
        if first_seq >= next_seq {
            return Err(StateError::Invalid("plan.first_seq"));
        }
        let inputs = r.f64s(horizon as usize * m, "plan.inputs")?;
        Some(Plan {
            horizon,
            first_seq,
            inputs,
        })
    } else {
        None
    };
    // The output's mode, horizon and beta agree with each other and with the plan.
    let consistent = match mode {
        Mode::Local => horizon == 0 && beta == 1.0,
        Mode::Assisted => beta == 0.0 && plan.as_ref().is_some_and(|p| p.horizon == horizon),
        Mode::Transition => plan.as_ref().is_some_and(|p| p.horizon == horizon),
    };
    if !consistent {
        return Err(StateError::Invalid("output.mode"));
    }
    let stats = read_stats(&mut r)?;
    r.finish()?;
    // Everything parsed: commit at once, so a bad state changes nothing.
    c.next_seq = next_seq;
    c.x_prior = x_prior;
    c.output.u = u;
    c.output.mode = mode;
    c.output.horizon = horizon;
    c.output.beta = beta;
    c.output.x_hat = x_hat;
    c.pending = pending;
    c.plan = plan;
    c.stats = stats;
    c.discards.clear();
    c.failure = None;
    Ok(())
}
