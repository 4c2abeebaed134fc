//! Certification of one MPC result against the controller's own model and design.
//!
//! A result is a claim: "these inputs, from the state you asked about, keep every
//! constraint and end in the terminal set". `certify` checks the claim with the
//! controller's model instead of trusting it, and only then hands out a
//! `CertifiedPlan`, the one type the controller walks and applies. The rules, in the
//! order they are checked (the first that fails names the [`DiscardReason`]):
//!
//! 1. **Well formed** ([`DiscardReason::Malformed`]): `N` finite input rows of length
//!    `m`, `N + 1` finite state rows of length `n`, a finite cost if any.
//! 2. **Input bounds** ([`DiscardReason::InputBound`]): every `u_k` within
//!    `[u_min, u_max]` to [`BOUND_TOL`].
//! 3. **Requested state** ([`DiscardReason::FirstState`]): `x_0` equals the state asked
//!    about to [`MODEL_TOL`].
//! 4. **This model** ([`DiscardReason::Model`]): the controller rolls the inputs out
//!    itself, `x̄_0 = x_req`, `x̄_{k+1} = A x̄_k + B u_k` (for a spec with nonlinear
//!    `dynamics`, `x̄_{k+1} = F(x̄_k, u_k)`, one sample of the spec's integrator,
//!    `plant_model::Dynamics::step`), and every state of the result
//!    must match its `x̄_k` to [`MODEL_TOL`]. A plan whose states were predicted by
//!    another model (a skewed actuator gain, a version skew between controller and
//!    function) or invented is not a plan for this model; nor is one under which the
//!    model is not finite (the message names the state and input where it is not): it
//!    came from the network, so it is discarded like any plan that cannot be certified,
//!    and the controller goes on without it.
//! 5. **State bounds** ([`DiscardReason::StateBound`]): the controller's own `x̄_1 ..
//!    x̄_N` (not the result's) within `[x_min, x_max]` to [`BOUND_TOL`]. With
//!    `terminal: "none"` the MPC does not bound `x_N`, so only `x̄_1 .. x̄_{N-1}` are
//!    checked.
//! 6. **Terminal set** ([`DiscardReason::Terminal`]): with `terminal: "invariant"`,
//!    `H (x̄_N - x_r) + G θ <= h` to [`TERMINAL_TOL`], the very set the function
//!    constrains `x_N` to, for the reference `(x_r, θ)` of the request.
//!
//! # What a certified plan guarantees
//!
//! For the nominal model (`x+ = A x + B u` of the spec) and the state asked about,
//! walking a certified plan keeps every input and state bound (to the tolerances
//! above), and with `terminal: "invariant"` it ends in the maximal positively
//! invariant set of the LQR for the plan's reference, so that the LQR tracking that
//! reference keeps every bound forever afterwards: the plan is safe to walk open loop
//! and to hand over to the LQR. It says nothing about model error, disturbances or
//! noise beyond what the bounds' margins absorb, nor about the LQR tracking another
//! set-point (a `setpoint_limit` that moves the LQR's set-point moves it off the set
//! the plan ended in). With `terminal: "none"` a certified plan keeps the bounds up to
//! `x_{N-1}` and nothing is claimed about `x_N` or what follows; the transition
//! mode's one-step guard ([`super::guard`]) still keeps each next state inside the
//! bounds where an input can.
//!
//! The tolerances are the workspace's ([`plant_model::tolerance`], which says why they
//! have their values): the function accepts a request's state, and its solvers call a
//! plan `optimal`, by the same definitions.
//!
//! Every check is on the controller's own arithmetic: nothing a function sends can
//! make it panic, and a result that passes carries only finite numbers.

use mpc_protocol::{HorizonResult, ProblemDims, Rows, Status};
use nalgebra::DVector;
use plant_model::tolerance::{BOUND_TOL, MODEL_TOL, TERMINAL_TOL, allowance, within};
use plant_model::{Design, TerminalKind};

/// Why a result (or a whole response) was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DiscardReason {
    /// The response names another problem.
    Problem,
    /// The response was made for another spec (its fingerprint is not the controller's).
    Fingerprint,
    /// The result's horizon was not asked of the node that sent it.
    Horizon,
    /// Missing, mis-sized or non-finite plan.
    Malformed,
    /// An input outside the input bounds.
    InputBound,
    /// The plan starts from another state than the one asked about.
    FirstState,
    /// The plan's states are not the controller's model's response to its inputs.
    Model,
    /// The plan leaves the state bounds.
    StateBound,
    /// The plan does not end in the terminal set.
    Terminal,
}

impl DiscardReason {
    /// Every reason, in the order of [`DiscardCounts`]'s fields.
    pub const ALL: [DiscardReason; 9] = [
        DiscardReason::Problem,
        DiscardReason::Fingerprint,
        DiscardReason::Horizon,
        DiscardReason::Malformed,
        DiscardReason::InputBound,
        DiscardReason::FirstState,
        DiscardReason::Model,
        DiscardReason::StateBound,
        DiscardReason::Terminal,
    ];

    /// A short name for logs and reports (`state_bound`, `terminal`, ...).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            DiscardReason::Problem => "problem",
            DiscardReason::Fingerprint => "fingerprint",
            DiscardReason::Horizon => "horizon",
            DiscardReason::Malformed => "malformed",
            DiscardReason::InputBound => "input_bound",
            DiscardReason::FirstState => "first_state",
            DiscardReason::Model => "model",
            DiscardReason::StateBound => "state_bound",
            DiscardReason::Terminal => "terminal",
        }
    }
}

impl std::fmt::Display for DiscardReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Discarded results by reason (a response discarded as a whole counts once per
/// result it carried, at least once).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DiscardCounts {
    /// [`DiscardReason::Problem`].
    pub problem: u64,
    /// [`DiscardReason::Fingerprint`].
    pub fingerprint: u64,
    /// [`DiscardReason::Horizon`].
    pub horizon: u64,
    /// [`DiscardReason::Malformed`].
    pub malformed: u64,
    /// [`DiscardReason::InputBound`].
    pub input_bound: u64,
    /// [`DiscardReason::FirstState`].
    pub first_state: u64,
    /// [`DiscardReason::Model`].
    pub model: u64,
    /// [`DiscardReason::StateBound`].
    pub state_bound: u64,
    /// [`DiscardReason::Terminal`].
    pub terminal: u64,
}

impl DiscardCounts {
    fn slot(&mut self, reason: DiscardReason) -> &mut u64 {
        match reason {
            DiscardReason::Problem => &mut self.problem,
            DiscardReason::Fingerprint => &mut self.fingerprint,
            DiscardReason::Horizon => &mut self.horizon,
            DiscardReason::Malformed => &mut self.malformed,
            DiscardReason::InputBound => &mut self.input_bound,
            DiscardReason::FirstState => &mut self.first_state,
            DiscardReason::Model => &mut self.model,
            DiscardReason::StateBound => &mut self.state_bound,
            DiscardReason::Terminal => &mut self.terminal,
        }
    }

    /// The count of one reason.
    #[must_use]
    pub fn get(&self, reason: DiscardReason) -> u64 {
        let mut copy = *self;
        *copy.slot(reason)
    }

    /// Adds `count` discards of `reason`.
    pub fn add(&mut self, reason: DiscardReason, count: u64) {
        let slot = self.slot(reason);
        *slot = slot.saturating_add(count);
    }

    /// All discards.
    #[must_use]
    pub fn total(&self) -> u64 {
        DiscardReason::ALL.iter().map(|&r| self.get(r)).sum()
    }

    /// `(reason, count)` for every reason with a non-zero count, in [`DiscardReason::ALL`]
    /// order.
    pub fn nonzero(&self) -> impl Iterator<Item = (DiscardReason, u64)> + '_ {
        DiscardReason::ALL
            .iter()
            .map(|&r| (r, self.get(r)))
            .filter(|&(_, c)| c > 0)
    }

    /// `model 3, terminal 1`, or `none`.
    #[must_use]
    pub fn summary(&self) -> String {
        let parts: Vec<String> = self
            .nonzero()
            .map(|(reason, count)| format!("{reason} {count}"))
            .collect();
        if parts.is_empty() {
            "none".to_owned()
        } else {
            parts.join(", ")
        }
    }
}

/// One discarded result (or response), with the message that explains it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Discard {
    /// Which rule it broke.
    pub reason: DiscardReason,
    /// What exactly, naming the node, the horizon and the entry.
    pub message: String,
}

/// What a result is checked against: the request of this sample, in the controller's
/// coordinates.
pub(crate) struct Claim<'a> {
    /// The state asked about.
    pub x_req: &'a DVector<f64>,
    /// The reference's state `x_r`.
    pub x_ref: &'a DVector<f64>,
    /// `h - G θ` of the reference (empty without a terminal set).
    pub terminal_rhs: &'a DVector<f64>,
    /// `terminal_rhs` widened by [`TERMINAL_TOL`]: `rhs + allowance(TERMINAL_TOL, rhs)`.
    pub terminal_limit: &'a [f64],
}

/// An `optimal` result that passed every rule of the [module docs](self); only
/// [`certify`] makes one.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CertifiedPlan {
    horizon: u32,
    /// `horizon` rows of `m` inputs, moved out of the result (certifying allocates
    /// nothing).
    inputs: Rows,
}

impl CertifiedPlan {
    pub(crate) fn horizon(&self) -> u32 {
        self.horizon
    }

    /// The first input.
    pub(crate) fn first_input(&self) -> &[f64] {
        &self.inputs[0]
    }

    /// The inputs, `horizon` rows of `m`, row-major.
    pub(crate) fn into_inputs(self) -> Vec<f64> {
        self.inputs.into_row_major()
    }
}

/// The controller's model in the form the check reads fastest (row-major slices), and
/// its scratch state, kept by the controller so that a check allocates nothing.
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    n: usize,
    m: usize,
    /// `A`, n x n, row-major.
    a: Vec<f64>,
    /// `B`, n x m, row-major.
    b: Vec<f64>,
    /// `H` of the terminal set, rows x n, row-major (empty without one).
    h_e: Vec<f64>,
    /// The state bounds widened by [`BOUND_TOL`] (infinite where unbounded).
    x_lo: Vec<f64>,
    x_hi: Vec<f64>,
    x: Vec<f64>,
    next: Vec<f64>,
    /// The nonlinear model, when the spec has one (then `a`, `b` are unused).
    dynamics: Option<std::sync::Arc<plant_model::Dynamics>>,
}

impl Scratch {
    pub(crate) fn new(design: &Design) -> Self {
        let spec = &design.spec;
        let row_major = |m: &nalgebra::DMatrix<f64>| -> Vec<f64> {
            (0..m.nrows())
                .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
                .map(|(i, j)| m[(i, j)])
                .collect()
        };
        let n = spec.states();
        let widen = |b: f64, sign: f64| b + sign * allowance(BOUND_TOL, b);
        Self {
            n,
            m: spec.inputs(),
            a: row_major(&spec.a),
            b: row_major(&spec.b),
            h_e: design
                .terminal
                .as_ref()
                .map_or_else(Vec::new, |t| row_major(&t.h_e)),
            x_lo: spec.x_min.iter().map(|&b| widen(b, -1.0)).collect(),
            x_hi: spec.x_max.iter().map(|&b| widen(b, 1.0)).collect(),
            x: vec![0.0; n],
            next: vec![0.0; n],
            dynamics: spec.dynamics.clone(),
        }
    }
}

/// Certifies an `optimal` result, or says which rule it broke.
pub(crate) fn certify(
    design: &Design,
    dims: ProblemDims,
    claim: &Claim<'_>,
    result: HorizonResult,
    scratch: &mut Scratch,
) -> Result<CertifiedPlan, (DiscardReason, String)> {
    debug_assert_eq!(result.status, Status::Optimal);
    let h = result.horizon;
    if !plan_is_well_formed(dims, &result) {
        // The slow path names the offending entry (it formats a field name per row,
        // which costs more than the whole check, hence only on failure).
        let why = match result.validate_plan(dims) {
            Err(err) => err.to_string(),
            Ok(()) => "malformed plan".to_owned(),
        };
        return Err((DiscardReason::Malformed, format!("horizon {h}: {why}")));
    }
    let (Some(inputs), Some(states)) = (result.inputs, result.states) else {
        return Err((DiscardReason::Malformed, format!("horizon {h}: no plan")));
    };
    let spec = &design.spec;
    for (row, u) in inputs.iter().enumerate() {
        for (i, &value) in u.iter().enumerate() {
            if !within(value, spec.u_min[i], spec.u_max[i], BOUND_TOL) {
                return Err((
                    DiscardReason::InputBound,
                    format!(
                        "horizon {h}: inputs[{row}][{i}] = {value} is outside [{}, {}]",
                        spec.u_min[i], spec.u_max[i]
                    ),
                ));
            }
        }
    }
    for (i, (&got, &want)) in states[0].iter().zip(claim.x_req.iter()).enumerate() {
        if (got - want).abs() > allowance(MODEL_TOL, want) {
            return Err((
                DiscardReason::FirstState,
                format!("horizon {h}: states[0][{i}] = {got} is not the requested state {want}"),
            ));
        }
    }
    let last_bounded = match spec.terminal {
        TerminalKind::Invariant => inputs.len(),
        TerminalKind::None => inputs.len().saturating_sub(1),
    };
    let Scratch {
        n,
        m,
        a,
        b,
        h_e,
        x_lo,
        x_hi,
        x,
        next,
        dynamics,
    } = scratch;
    let (n, m) = (*n, *m);
    x.copy_from_slice(claim.x_req.as_slice());
    let mut out_of_bounds: Option<(usize, usize, f64)> = None;
    for (k, u) in inputs.iter().enumerate() {
        if let Some(d) = dynamics {
            // x̄_{k+1} = F(x̄_k, u_k)
            next.copy_from_slice(&d.step::<f64>(x, u));
        } else {
            // x̄_{k+1} = A x̄_k + B u_k
            for i in 0..n {
                let mut v = 0.0;
                for j in 0..n {
                    v += a[i * n + j] * x[j];
                }
                for j in 0..m {
                    v += b[i * m + j] * u[j];
                }
                next[i] = v;
            }
        }
        std::mem::swap(x, next);
        let claimed = &states[k + 1];
        for i in 0..n {
            let (ours, theirs) = (x[i], claimed[i]);
            if !ours.is_finite() {
                // `next` holds x̄_k again (swapped above): the model is not finite at a
                // finite state and input (not defined there, or it overflows).
                return Err((
                    DiscardReason::Model,
                    format!(
                        "horizon {h}: the model is not finite at x = {:?}, u = {u:?} (step {k} \
                         of this controller's rollout of the plan's inputs): it gives {x:?}",
                        &next[..]
                    ),
                ));
            }
            if (theirs - ours).abs() > allowance(MODEL_TOL, ours) {
                return Err((
                    DiscardReason::Model,
                    format!(
                        "horizon {h}: states[{}][{i}] = {theirs}, but this controller's model \
                         predicts {ours} from the requested state under the plan's inputs",
                        k + 1
                    ),
                ));
            }
            // `ours` is finite here (checked just above). Rule 5 comes after rule 4 for
            // the whole plan, so the first violation is kept while the model is checked.
            if out_of_bounds.is_none() && k < last_bounded && (ours < x_lo[i] || ours > x_hi[i]) {
                out_of_bounds = Some((k + 1, i, ours));
            }
        }
    }
    if let Some((step, i, value)) = out_of_bounds {
        return Err((
            DiscardReason::StateBound,
            format!(
                "horizon {h}: state x[{i}] = {value} at step {step} is outside [{}, {}]",
                spec.x_min[i], spec.x_max[i]
            ),
        ));
    }
    if spec.terminal == TerminalKind::Invariant {
        if design.terminal.is_none() {
            // Design::new derives the set for every invariant spec; without it nothing
            // can be certified.
            return Err((
                DiscardReason::Terminal,
                format!("horizon {h}: the design has no terminal set to check against"),
            ));
        }
        // e = x̄_N - x_r, in place.
        for (xi, ri) in x.iter_mut().zip(claim.x_ref.iter()) {
            *xi -= ri;
        }
        for (row, (normal, &limit)) in h_e
            .chunks_exact(n)
            .zip(claim.terminal_limit.iter())
            .enumerate()
        {
            let lhs: f64 = normal.iter().zip(x.iter()).map(|(hv, ev)| hv * ev).sum();
            // NaN-safe: a NaN row (impossible with finite states) is a violation.
            if lhs.is_nan() || lhs > limit {
                let rhs = claim.terminal_rhs[row];
                return Err((
                    DiscardReason::Terminal,
                    format!(
                        "horizon {h}: the last state is outside the terminal set (row {row}: \
                         {lhs} > {rhs})"
                    ),
                ));
            }
        }
    }
    Ok(CertifiedPlan { horizon: h, inputs })
}

/// The terminal rows of a claim for the reference parameter `theta`: `h - G θ`, and it
/// widened by [`TERMINAL_TOL`] (`rhs + allowance(TERMINAL_TOL, rhs)`, what [`certify`]
/// compares each row with). Both empty without a terminal set.
pub(crate) fn terminal_rows(design: &Design, theta: &DVector<f64>) -> (DVector<f64>, Vec<f64>) {
    let rhs = match &design.terminal {
        Some(set) => set.rhs(theta),
        None => DVector::zeros(0),
    };
    let limit = rhs
        .iter()
        .map(|&r| r + allowance(TERMINAL_TOL, r))
        .collect();
    (rhs, limit)
}

/// What [`HorizonResult::validate_plan`] checks, without building error messages:
/// `N` finite input rows of length `m`, `N + 1` finite state rows of length `n`, a
/// finite cost if any.
fn plan_is_well_formed(dims: ProblemDims, result: &HorizonResult) -> bool {
    let rows_ok = |rows: &Option<Rows>, count: usize, len: usize| {
        rows.as_ref().is_some_and(|rows| {
            rows.len() == count
                && rows.width() == Some(len)
                && rows.row_major().iter().all(|v| v.is_finite())
        })
    };
    let horizon = result.horizon as usize;
    horizon > 0
        && result.cost.is_none_or(f64::is_finite)
        && rows_ok(&result.inputs, horizon, dims.inputs)
        && rows_ok(&result.states, horizon + 1, dims.states)
}
