//! The pointer-free byte format of [`Controller::save_state`].
//!
//! Little-endian throughout:
//!
//! ```text
//! "ACST" version:u16 n:u32 m:u32 p:u32
//! next_seq:u64
//! x_prior:   flag:u8 [n f64]
//! output:    u[m f64] mode:u8 horizon:u32 beta:f64 x_hat[n f64]
//! pending:   flag:u8 [seq:u64 r:f64 r_local:f64 edge_horizon:u32 x_pred[n f64]]
//! plan:      flag:u8 [horizon:u32 first_seq:u64 inputs[horizon*m f64]]
//! stats:     count:u32 [count u64]
//! ```
//!
//! The equilibria are not stored: they follow from `r` and the design.

use nalgebra::DVector;

use super::config::MAX_HORIZON;
use super::{Controller, DiscardCounts, Mode, Pending, Plan, Stats};

const MAGIC: &[u8; 4] = b"ACST";
const VERSION: u16 = 2;
const STATS_FIELDS: usize = 23;

/// Why bytes could not be restored as a controller state.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Not a controller state at all.
    #[error("not an assisted-controller state (bad tag)")]
    Tag,
    /// A state of another format version.
    #[error("state format version {0}, this controller reads version {VERSION}")]
    Version(u16),
    /// A state of a problem with other dimensions.
    #[error("state is for a problem with {field} = {got}, this one has {want}")]
    Dimension {
        /// `states`, `inputs` or `outputs`.
        field: &'static str,
        /// In the state.
        got: u32,
        /// In this controller's problem.
        want: u32,
    },
    /// The bytes end early.
    #[error("state is truncated (reading {0})")]
    Truncated(&'static str),
    /// A value is out of its range.
    #[error("state field {0} is invalid")]
    Invalid(&'static str),
    /// Bytes remain after the state.
    #[error("{0} unexpected bytes after the state")]
    Trailing(usize),
}

fn stats_fields(s: &Stats) -> [u64; STATS_FIELDS] {
    let d = &s.discarded;
    [
        s.steps,
        s.step_errors,
        s.requests,
        s.responses,
        s.valid,
        s.stale_seq,
        s.infeasible,
        s.skipped,
        s.failed,
        s.local,
        s.assisted,
        s.transition,
        s.edge_used,
        s.guarded,
        d.problem,
        d.fingerprint,
        d.horizon,
        d.malformed,
        d.input_bound,
        d.first_state,
        d.model,
        d.state_bound,
        d.terminal,
    ]
}

fn stats_from(f: [u64; STATS_FIELDS]) -> Stats {
    Stats {
        steps: f[0],
        step_errors: f[1],
        requests: f[2],
        responses: f[3],
        valid: f[4],
        stale_seq: f[5],
        infeasible: f[6],
        skipped: f[7],
        failed: f[8],
        local: f[9],
        assisted: f[10],
        transition: f[11],
        edge_used: f[12],
        guarded: f[13],
        discarded: DiscardCounts {
            problem: f[14],
            fingerprint: f[15],
            horizon: f[16],
            malformed: f[17],
            input_bound: f[18],
            first_state: f[19],
            model: f[20],
            state_bound: f[21],
            terminal: f[22],
        },
    }
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], StateError> {
        if self.0.len() < N {
            return Err(StateError::Truncated(what));
        }
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        let mut out = [0; N];
        out.copy_from_slice(head);
        Ok(out)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, StateError> {
        Ok(self.take::<1>(what)?[0])
    }
    fn flag(&mut self, what: &'static str) -> Result<bool, StateError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(StateError::Invalid(what)),
        }
    }
    fn u16(&mut self, what: &'static str) -> Result<u16, StateError> {
        Ok(u16::from_le_bytes(self.take(what)?))
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, StateError> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, StateError> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, StateError> {
        let v = f64::from_le_bytes(self.take(what)?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(StateError::Invalid(what))
        }
    }
    fn f64s(&mut self, len: usize, what: &'static str) -> Result<Vec<f64>, StateError> {
        // Check the length first so that a corrupt count cannot make us allocate much.
        if self.0.len() / 8 < len {
            return Err(StateError::Truncated(what));
        }
        (0..len).map(|_| self.f64(what)).collect()
    }
}

fn dim(v: usize) -> u32 {
    u32::try_from(v).unwrap_or(u32::MAX)
}

pub(super) fn save(c: &Controller) -> Vec<u8> {
    let n = c.dims.states;
    let m = c.dims.inputs;
    let mut w = Writer(Vec::with_capacity(128 + 16 * n + 8 * m * 32));
    w.0.extend_from_slice(MAGIC);
    w.u16(VERSION);
    w.u32(dim(n));
    w.u32(dim(m));
    w.u32(dim(c.outputs));
    w.u64(c.next_seq);
    match &c.x_prior {
        Some(x) => {
            w.u8(1);
            w.f64s(x.as_slice());
        }
        None => w.u8(0),
    }
    w.f64s(&c.output.u);
    w.u8(c.output.mode as u8);
    w.u32(c.output.horizon);
    w.f64(c.output.beta);
    w.f64s(&c.output.x_hat);
    match &c.pending {
        Some(p) => {
            w.u8(1);
            w.u64(p.seq);
            w.f64(p.r);
            w.f64(p.r_local);
            w.u32(p.edge_horizon);
            w.f64s(p.x_pred.as_slice());
        }
        None => w.u8(0),
    }
    match &c.plan {
        Some(p) => {
            w.u8(1);
            w.u32(p.horizon);
            w.u64(p.first_seq);
            w.f64s(&p.inputs);
        }
        None => w.u8(0),
    }
    let fields = stats_fields(&c.stats);
    w.u32(dim(fields.len()));
    for v in fields {
        w.u64(v);
    }
    w.0
}

pub(super) fn restore(c: &mut Controller, bytes: &[u8]) -> Result<(), StateError> {
    let n = c.dims.states;
    let m = c.dims.inputs;
    let mut r = Reader(bytes);
    if r.take::<4>("tag").map_err(|_| StateError::Tag)? != *MAGIC {
        return Err(StateError::Tag);
    }
    let version = r.u16("version")?;
    if version != VERSION {
        return Err(StateError::Version(version));
    }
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
            .equilibrium_for_first_state(r_local)
            .map_err(|_| StateError::Invalid("pending.r_local"))?;
        let x_req = super::snap_to_bounds(&c.design, &x_pred);
        let eq_cloud = c
            .design
            .equilibrium_for_first_state(r_cloud)
            .map_err(|_| StateError::Invalid("pending.r"))?;
        let terminal_rhs = match &c.design.terminal {
            Some(set) => set.rhs(&eq_cloud.theta),
            None => DVector::zeros(0),
        };
        Some(Pending {
            x_ref: eq_cloud.x,
            terminal_limit: super::certify::terminal_limit(&terminal_rhs),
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
    let count = r.u32("stats")? as usize;
    if count != STATS_FIELDS {
        return Err(StateError::Invalid("stats"));
    }
    let mut fields = [0; STATS_FIELDS];
    for f in &mut fields {
        *f = r.u64("stats")?;
    }
    if !r.0.is_empty() {
        return Err(StateError::Trailing(r.0.len()));
    }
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
    c.stats = stats_from(fields);
    c.discards.clear();
    Ok(())
}
