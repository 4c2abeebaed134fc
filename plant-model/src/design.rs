//! Control design derived from one [`ProblemSpec`]: the LQR (DARE), the equilibria
//! used for tracking, and the terminal set (maximal positively invariant set).
//!
//! # Terminal set for tracking
//!
//! The equilibria of `x+ = A x + B u` are the null space of `[A - I, B]`; with an
//! orthonormal basis `[M_x; M_u]` every equilibrium is `(x_r, u_r) = (M_x θ, M_u θ)`
//! for a parameter `θ ∈ R^p`. In deviations `e = x - x_r` the LQR closed loop is
//! `e+ = (A - BK) e` and the absolute bounds read
//!
//! ```text
//! x_min <= e + M_x θ <= x_max,     u_min <= -K e + M_u θ <= u_max.
//! ```
//!
//! The set is computed once, by Gilbert and Tan's algorithm, in the augmented space
//! `z = (e, θ)` with `θ+ = θ`, so that for any reference the terminal constraint is
//!
//! ```text
//! H e <= h - G θ
//! ```
//!
//! and only the right-hand side depends on the reference. The augmented set is finitely
//! determined once the steady state itself is kept a margin inside the bounds
//! ([`STEADY_STATE_MARGIN`] of each half-range); its slice at `θ = 0` is exactly the
//! maximal positively invariant set of the regulator problem.

use std::time::Duration;

use nalgebra::{DMatrix, DVector};

use crate::budget::{Budget, Exhausted};
use crate::dynamics::Dynamics;
use crate::linalg::{self, DareError};
use crate::polytope::{self, LpOutcome, LpSolver, Polytope};
use crate::robust::{self, RobustSet};
use crate::spec::{ProblemSpec, SpecError, TerminalKind};
use crate::tolerance::{SET_TOL, ZERO_ROW};

/// Fraction of each bound's half-range that an admissible steady state keeps free.
pub const STEADY_STATE_MARGIN: f64 = 0.01;

/// Largest number of closed-loop steps Gilbert and Tan's algorithm may stack.
pub const MAX_DETERMINEDNESS_INDEX: usize = 400;

/// Relative tolerance of the redundancy tests.
const REDUNDANCY_TOL: f64 = 1e-7;

/// Why a spec has no valid control design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// The spec itself is invalid.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The design's [`Budget`] was spent or cancelled before it was done.
    #[error("{0}")]
    Budget(#[from] Exhausted),
}

fn field_error(field: &str, message: impl Into<String>) -> DesignError {
    DesignError::Spec(SpecError::Field {
        field: field.to_string(),
        message: message.into(),
    })
}

/// A reference that is not an admissible equilibrium.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// Wrong length.
    #[error("reference has {got} entries, the problem has {want} states")]
    Dimension {
        /// Entries given.
        got: usize,
        /// States of the problem.
        want: usize,
    },
    /// A non-finite entry.
    #[error("reference[{0}] is not a finite number")]
    NonFinite(usize),
    /// No input holds the state there.
    #[error(
        "reference is not an equilibrium of the model (nearest equilibrium is {distance:.3e} away)"
    )]
    NotEquilibrium {
        /// Distance to the nearest equilibrium.
        distance: f64,
    },
    /// The first state cannot be chosen freely at equilibrium.
    #[error("the first state cannot be set independently at an equilibrium of this model")]
    FirstStateFixed,
    /// Tracked state indices out of range or repeated.
    #[error(
        "tracked states {} (1-based) are not distinct states of the model's {states}",
        one_based(tracked)
    )]
    Tracked {
        /// The tracked states, 0-based.
        tracked: Vec<usize>,
        /// States of the model.
        states: usize,
    },
    /// The tracked states cannot all be set independently at a steady state.
    #[error(
        "the tracked states {} (1-based) cannot be set independently at a steady state of this model (too few inputs, or states the steady states tie together)",
        one_based(tracked)
    )]
    TrackedTied {
        /// The tracked states, 0-based.
        tracked: Vec<usize>,
    },
    /// Newton's method found no fixed point of the model's step with the tracked states
    /// at the set-point ([`crate::steady`], "Nonlinear").
    #[error(
        "no steady state of the model has the tracked states at this set-point (the closest point Newton's method reached is {residual:.3e} from one)"
    )]
    NoSteadyState {
        /// `‖R‖∞` at the best point reached.
        residual: f64,
    },
}

/// [`ReferenceError::Dimension`] unless `r` has `want` entries,
/// [`ReferenceError::NonFinite`] at its first entry that is not finite.
pub(crate) fn check_reference(r: &[f64], want: usize) -> Result<(), ReferenceError> {
    if r.len() != want {
        return Err(ReferenceError::Dimension { got: r.len(), want });
    }
    match r.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(ReferenceError::NonFinite(i)),
        None => Ok(()),
    }
}

/// `[1, 3]` for the 0-based indices `[0, 2]`.
fn one_based(indices: &[usize]) -> String {
    let v: Vec<String> = indices.iter().map(|i| (i + 1).to_string()).collect();
    format!("[{}]", v.join(", "))
}

/// An equilibrium `(x_r, u_r)` with its parameter `θ`.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// Parameter in the equilibrium basis.
    pub theta: DVector<f64>,
    /// Equilibrium state.
    pub x: DVector<f64>,
    /// Equilibrium input.
    pub u: DVector<f64>,
}

/// The terminal set `{e : H e <= h - G θ}` in deviation coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct TerminalSet {
    /// `H` (rows x n).
    pub h_e: DMatrix<f64>,
    /// `G` (rows x p).
    pub g: DMatrix<f64>,
    /// `h` (rows).
    pub h: DVector<f64>,
    /// Number of closed-loop steps after which the constraints became redundant.
    pub determinedness_index: usize,
}

impl TerminalSet {
    /// Number of halfspaces.
    pub fn rows(&self) -> usize {
        self.h.len()
    }

    /// `h - G θ`.
    pub fn rhs(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.h - &self.g * theta
    }

    /// True when the deviation `e` is in the set for reference parameter `theta`.
    pub fn contains(&self, e: &DVector<f64>, theta: &DVector<f64>, tol: f64) -> bool {
        let v = &self.h_e * e - self.rhs(theta);
        v.iter().all(|&x| x <= tol)
    }

    /// The set for one reference as a polytope in `e`, with rows that do not involve
    /// `e` dropped. `None` when the reference is not admissible (the set is empty).
    pub fn slice(&self, theta: &DVector<f64>) -> Option<Polytope> {
        let rhs = self.rhs(theta);
        let mut keep = Vec::new();
        for i in 0..self.rows() {
            if self.h_e.row(i).amax() < ZERO_ROW {
                if rhs[i] < -SET_TOL {
                    return None;
                }
            } else {
                keep.push(i);
            }
        }
        let n = self.h_e.ncols();
        Some(Polytope::new(
            DMatrix::from_fn(keep.len(), n, |r, c| self.h_e[(keep[r], c)]),
            DVector::from_fn(keep.len(), |r, _| rhs[keep[r]]),
        ))
    }
}

/// Everything derived from a spec.
#[derive(Debug, Clone)]
pub struct Design {
    /// The spec the design was derived from.
    pub spec: ProblemSpec,
    /// LQR gain, u = -K x (m x n).
    pub k: DMatrix<f64>,
    /// Terminal cost, the DARE solution (n x n).
    pub p: DMatrix<f64>,
    /// Relative DARE residual of `p`.
    pub dare_residual: f64,
    /// Equilibrium basis, state part (n x p).
    pub m_x: DMatrix<f64>,
    /// Equilibrium basis, input part (m x p).
    pub m_u: DMatrix<f64>,
    /// Terminal set; `None` when the spec says `terminal = "none"`.
    pub terminal: Option<TerminalSet>,
    /// For a spec with nonlinear dynamics: how the terminal set was made robust to the
    /// linearization error, the safe set-point range and limit ([`crate::robust`]).
    pub robust: Option<RobustSet>,
}

/// Box bounds on states and inputs (deviations).
#[derive(Debug, Clone)]
struct Bounds {
    /// The steady-state margin, a fraction of each half-range.
    margin: f64,
    x_min: DVector<f64>,
    x_max: DVector<f64>,
    u_min: DVector<f64>,
    u_max: DVector<f64>,
}

impl Bounds {
    fn of(spec: &ProblemSpec) -> Self {
        Bounds {
            margin: STEADY_STATE_MARGIN,
            x_min: spec.x_min.clone(),
            x_max: spec.x_max.clone(),
            u_min: spec.u_min.clone(),
            u_max: spec.u_max.clone(),
        }
    }

    /// Each bound moved toward 0 by its factor: `scales` has one per state, then
    /// one per input.
    fn scaled_each(&self, scales: &[f64]) -> Self {
        let n = self.x_min.len();
        Bounds {
            margin: robust::STEADY_STATE_MARGIN,
            x_min: DVector::from_fn(n, |i, _| self.x_min[i] * scales[i]),
            x_max: DVector::from_fn(n, |i, _| self.x_max[i] * scales[i]),
            u_min: DVector::from_fn(self.u_min.len(), |i, _| self.u_min[i] * scales[n + i]),
            u_max: DVector::from_fn(self.u_max.len(), |i, _| self.u_max[i] * scales[n + i]),
        }
    }
}

/// The set-points `r1` of the first state with `c_i r1 <= d_i` for every row:
/// `Some((lo, hi))`, or `None` when there are none.
fn interval_of(rows: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (c, d) in rows {
        if c.abs() < ZERO_ROW {
            if d < -SET_TOL {
                return None;
            }
        } else if c > 0.0 {
            hi = hi.min(d / c);
        } else {
            lo = lo.max(d / c);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// The least time a spec's design takes, estimated before it starts
/// ([`Design::work_floor`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WorkFloor {
    /// The estimate.
    pub time: Duration,
    /// What it counts, for a message.
    pub what: String,
}

/// Nanoseconds per unit of [`Design::work_floor`] (one sub-step of one dual-interval
/// sample, per byte of `f` and per variable): a quarter of what one error bound of the
/// ball and beam with 40 sub-steps takes (5.7 ns per unit, 10.5 ms per bound, on a 2-core
/// development machine), so that a faster machine is not refused what it can do. The
/// test `the_work_floor_stays_below_the_design_time_and_refuses_what_takes_minutes`
/// checks that it stays below a design's time.
const NS_PER_ENCLOSURE_UNIT: f64 = 1.4;

impl Design {
    /// The least time [`Design::new`] takes on `spec`, from the sizes alone: for a
    /// nonlinear spec with a terminal set, one linearization error bound
    /// ([`robust::linearization_error_bound`]) integrates `n + m + 1` dual-interval
    /// samples over each of its `SUBDIVISIONS^(n + m)` boxes, and the robust set needs at
    /// least one. Other designs are counted as free (their cost is in LPs whose number
    /// depends on the set: the [`Budget`] bounds them).
    #[must_use]
    pub fn work_floor(spec: &ProblemSpec) -> WorkFloor {
        let free = WorkFloor {
            time: Duration::ZERO,
            what: "no robust terminal set".into(),
        };
        let (Some(d), TerminalKind::Invariant) = (&spec.dynamics, spec.terminal) else {
            return free;
        };
        let dims = spec.states() + spec.inputs();
        let boxes = (robust::SUBDIVISIONS as f64).powi(i32::try_from(dims).unwrap_or(i32::MAX));
        let integrator = d.integrator();
        let evaluations = match integrator.method {
            crate::dynamics::Method::Rk4 => 4.0,
            crate::dynamics::Method::Euler => 1.0,
        };
        let size: usize = d.f_text().iter().map(String::len).sum();
        let samples = boxes * (dims + 1) as f64;
        let units =
            samples * f64::from(integrator.substeps) * evaluations * size as f64 * dims as f64;
        let ns = units * NS_PER_ENCLOSURE_UNIT;
        WorkFloor {
            time: Duration::try_from_secs_f64(ns * 1e-9).unwrap_or(Duration::MAX),
            what: format!(
                "one bound of the linearization error: {samples:.0} samples of {} sub-steps over {size} bytes of f",
                integrator.substeps
            ),
        }
    }

    /// Derives LQR, equilibria and terminal set from a spec, without a time budget
    /// ([`Design::within`] with [`Budget::unlimited`]).
    ///
    /// # Errors
    ///
    /// [`DesignError::Spec`] when the spec has no valid design, naming the field.
    pub fn new(spec: ProblemSpec) -> Result<Design, DesignError> {
        Self::within(spec, &Budget::unlimited())
    }

    /// [`Design::new`] within `budget` ([`crate::budget`]): checked between the steps of
    /// the terminal set, so that a design stops soon after its time runs out or it is
    /// cancelled.
    ///
    /// # Errors
    ///
    /// [`DesignError::Spec`] as [`Design::new`]; [`DesignError::Budget`] when the budget
    /// was spent first.
    pub fn within(spec: ProblemSpec, budget: &Budget) -> Result<Design, DesignError> {
        let dare = linalg::dare(&spec.a, &spec.b, &spec.q, &spec.r).map_err(|e| match e {
            DareError::NotStabilizing(_) => field_error("Q", e.to_string()),
            _ => field_error("R", e.to_string()),
        })?;
        let n = spec.states();
        let m = spec.inputs();
        let mut stacked = DMatrix::<f64>::zeros(n, n + m);
        stacked
            .view_mut((0, 0), (n, n))
            .copy_from(&(&spec.a - DMatrix::<f64>::identity(n, n)));
        stacked.view_mut((0, n), (n, m)).copy_from(&spec.b);
        let basis = linalg::null_space(&stacked);
        let m_x = basis.rows(0, n).into_owned();
        let m_u = basis.rows(n, m).into_owned();
        let mut design = Design {
            spec,
            k: dare.k,
            p: dare.p,
            dare_residual: dare.relative_residual,
            m_x,
            m_u,
            terminal: None,
            robust: None,
        };
        if design.spec.terminal == TerminalKind::Invariant {
            if let Some(dynamics) = design.spec.dynamics.clone() {
                let (set, robust) = design.robust_invariant_set(&dynamics, budget)?;
                design.terminal = Some(set);
                design.robust = Some(robust);
            } else {
                let bounds = Bounds::of(&design.spec);
                design.terminal = Some(design.invariant_set(&bounds, None, budget)?);
            }
        }
        Ok(design)
    }

    /// `θ` per unit of the first state's set-point (the direction of
    /// [`Design::equilibrium_for_first_state`]); `None` when the first state cannot be
    /// set at an equilibrium.
    fn first_state_direction(&self) -> Option<DVector<f64>> {
        let row = self.m_x.row(0).transpose();
        let norm2 = row.norm_squared();
        (norm2 >= 1e-20).then(|| row / norm2)
    }

    /// Each row of `set` as a condition on the first-state set-point `r1` for the state
    /// `x`: `(x - x_r(r1), θ(r1))` meets row `i` when `c_i r1 <= d_i` (membership is
    /// linear in `r1`); also whether the row bounds only `θ` (an admissible-reference
    /// row). `None` when the first state cannot be set.
    fn setpoint_rows(&self, set: &TerminalSet, x: &DVector<f64>) -> Option<Vec<(f64, f64, bool)>> {
        let g = self.first_state_direction()?;
        let x_dir = &self.m_x * &g;
        let hx = &set.h_e * x;
        let hm = &set.h_e * &x_dir;
        let gg = &set.g * &g;
        Some(
            (0..set.rows())
                .map(|i| {
                    (
                        gg[i] - hm[i],
                        set.h[i] - hx[i],
                        set.h_e.row(i).amax() < ZERO_ROW,
                    )
                })
                .collect(),
        )
    }

    /// The first-state set-points `r1` whose terminal set contains the state `x`, an
    /// interval ([`Design::setpoint_rows`]). With `with_steady_rows` false the rows
    /// that bound only `θ` (the admissible references) are left out. `None` when the
    /// first state cannot be set, or when no set-point's set contains `x`.
    fn setpoint_interval_in(
        &self,
        set: &TerminalSet,
        x: &DVector<f64>,
        with_steady_rows: bool,
    ) -> Option<(f64, f64)> {
        let rows = self.setpoint_rows(set, x)?;
        interval_of(
            rows.into_iter()
                .filter(|&(_, _, steady)| with_steady_rows || !steady)
                .map(|(c, d, _)| (c, d)),
        )
    }

    /// The first-state set-points whose terminal set contains `x` (the reference
    /// governor's choice for a robust set, [`crate::robust`]).
    #[must_use]
    pub fn setpoint_interval(&self, x: &DVector<f64>) -> Option<(f64, f64)> {
        self.setpoint_interval_in(self.terminal.as_ref()?, x, true)
    }

    /// The reference governor of a robust set ([`crate::robust`]): the set-point
    /// nearest `target` whose terminal set contains `x`; when none does (noise or a
    /// disturbance beyond the set's margin pushed the state out), the set-point of the
    /// safe range whose set `x` violates least (largest row violation, each row scaled
    /// by its norm), so that the LQR pulls the state back instead of chasing `target`.
    /// `None` without a robust set.
    #[must_use]
    pub fn governed_setpoint(&self, x: &DVector<f64>, target: f64) -> Option<f64> {
        let robust = self.robust.as_ref()?;
        if let Some((lo, hi)) = self.setpoint_interval(x) {
            return Some(target.clamp(lo, hi));
        }
        let set = self.terminal.as_ref()?;
        let rows = self.setpoint_rows(set, x)?;
        let norms: Vec<f64> = (0..set.rows())
            .map(|i| set.h_e.row(i).norm().max(1e-12))
            .collect();
        let worst = |r1: f64| {
            rows.iter()
                .zip(&norms)
                .map(|(&(c, d, _), norm)| (c * r1 - d) / norm)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        // A maximum of affine functions is convex: golden-section search.
        let (mut a, mut b) = robust.setpoint_range;
        let phi = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..80 {
            let c = b - phi * (b - a);
            let d = a + phi * (b - a);
            if worst(c) <= worst(d) {
                b = d;
            } else {
                a = c;
            }
        }
        Some(0.5 * (a + b))
    }

    /// The robust terminal set of a nonlinear spec: the set of the first box, in the
    /// shrinking of [`crate::robust`], whose set is not empty, with what it allows.
    fn robust_invariant_set(
        &self,
        d: &Dynamics,
        budget: &Budget,
    ) -> Result<(TerminalSet, RobustSet), DesignError> {
        let base = Bounds::of(&self.spec);
        let finite = |v: &DVector<f64>| v.iter().all(|x| x.is_finite());
        if !(finite(&base.x_min)
            && finite(&base.x_max)
            && finite(&base.u_min)
            && finite(&base.u_max))
        {
            return Err(field_error(
                "terminal",
                "a nonlinear spec's terminal set bounds its linearization error over the \
                 state and input bounds: give finite x_min, x_max, u_min, u_max, or \
                 \"terminal\": \"none\"",
            ));
        }
        let contains_zero = |lo: &DVector<f64>, hi: &DVector<f64>| {
            lo.iter()
                .zip(hi.iter())
                .all(|(l, h)| *l <= 0.0 && *h >= 0.0)
        };
        if !(contains_zero(&base.x_min, &base.x_max) && contains_zero(&base.u_min, &base.u_max)) {
            return Err(field_error(
                "terminal",
                "the operating point is outside the state or input bounds",
            ));
        }
        let half: Vec<f64> = (0..self.spec.states())
            .map(|i| 0.5 * (base.x_max[i] - base.x_min[i]))
            .collect();
        let pairs = |lo: &DVector<f64>, hi: &DVector<f64>| -> Vec<(f64, f64)> {
            lo.iter().zip(hi.iter()).map(|(l, h)| (*l, *h)).collect()
        };
        let n = self.spec.states();
        let m = self.spec.inputs();
        let g = self.first_state_direction().ok_or_else(|| {
            field_error(
                "terminal",
                "the first state cannot be set at an equilibrium",
            )
        })?;
        let error_at = |scales: &[f64]| -> Result<_, Exhausted> {
            let bounds = base.scaled_each(scales);
            Ok(robust::linearization_error_bound(
                d,
                &self.spec.a,
                &self.spec.b,
                &pairs(&bounds.x_min, &bounds.x_max),
                &pairs(&bounds.u_min, &bounds.u_max),
                &half,
                budget,
            )?
            .map(|w| {
                (
                    w.iter().zip(&half).map(|(w, h)| w / h).sum::<f64>(),
                    w,
                    bounds,
                )
            }))
        };
        let mut scales = vec![1.0; n + m];
        for _ in 0..robust::MAX_SHRINKS {
            if let Some((_, w, bounds)) = error_at(&scales)? {
                // An empty or undetermined set is a reason to shrink; a spent budget
                // ends the design.
                let set = match self.invariant_set(&bounds, Some(&w), budget) {
                    Err(DesignError::Budget(spent)) => return Err(spent.into()),
                    other => other,
                };
                if let Ok(set) = set {
                    let gg = &set.g * &g;
                    if let Some((lo, hi)) = interval_of((0..set.rows()).map(|i| (gg[i], set.h[i])))
                    {
                        let x_dir = &self.m_x * &g;
                        let mut limit = f64::INFINITY;
                        for r0 in [lo, hi] {
                            match self.setpoint_interval_in(&set, &(&x_dir * r0), false) {
                                Some((a, b)) => limit = limit.min(b - r0).min(r0 - a),
                                None => limit = 0.0,
                            }
                        }
                        let robust = RobustSet {
                            scales: scales.clone(),
                            error_bound: w,
                            setpoint_range: (lo, hi),
                            setpoint_limit: limit.clamp(0.0, hi - lo),
                        };
                        return Ok((set, robust));
                    }
                }
            }
            // Shrink the bound whose shrinking lowers the error bound (relative to the
            // state ranges) the most; the first state's last, since it bounds the
            // set-points.
            let mut choice: Option<(f64, usize)> = None;
            for j in 0..n + m {
                let mut trial = scales.clone();
                trial[j] *= robust::SHRINK;
                let Some((err, ..)) = error_at(&trial)? else {
                    continue;
                };
                let err = if j == 0 { err * 1.5 } else { err };
                if choice.is_none_or(|(e, _)| err < e) {
                    choice = Some((err, j));
                }
            }
            let Some((_, j)) = choice else { break };
            scales[j] *= robust::SHRINK;
        }
        Err(field_error(
            "terminal",
            "no terminal set is robust to the linearization error of the dynamics \
             within the bounds, also after shrinking them; use \"terminal\": \"none\"",
        ))
    }

    /// Dimension p of the equilibrium parameter.
    pub fn reference_dim(&self) -> usize {
        self.m_x.ncols()
    }

    /// The LQR closed-loop matrix `A - BK`.
    pub fn closed_loop(&self) -> DMatrix<f64> {
        &self.spec.a - &self.spec.b * &self.k
    }

    /// The equilibrium at the origin.
    pub fn origin(&self) -> Equilibrium {
        Equilibrium {
            theta: DVector::zeros(self.reference_dim()),
            x: DVector::zeros(self.spec.states()),
            u: DVector::zeros(self.spec.inputs()),
        }
    }

    /// `(M_x, M_u)`: the orthonormal basis of the steady states of the linear model,
    /// `(x, u) = (M_x θ, M_u θ)` ([`Design::reference_dim`] columns).
    pub(crate) fn equilibrium_basis(&self) -> (&DMatrix<f64>, &DMatrix<f64>) {
        (&self.m_x, &self.m_u)
    }

    fn equilibrium_from_theta(&self, theta: DVector<f64>) -> Equilibrium {
        Equilibrium {
            x: &self.m_x * &theta,
            u: &self.m_u * &theta,
            theta,
        }
    }

    /// The equilibrium whose state is the full reference vector `r`.
    pub fn equilibrium_for_state(&self, r: &[f64]) -> Result<Equilibrium, ReferenceError> {
        check_reference(r, self.spec.states())?;
        let r = DVector::from_column_slice(r);
        if r.amax() == 0.0 {
            return Ok(self.origin());
        }
        // M_x has orthonormal-ish columns only jointly with M_u, so use the pseudo-inverse.
        let pinv = self
            .m_x
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|_| ReferenceError::NotEquilibrium { distance: r.norm() })?;
        let theta = pinv * &r;
        let eq = self.equilibrium_from_theta(theta);
        let distance = (&eq.x - &r).norm();
        if distance > 1e-8 * (1.0 + r.norm()) {
            return Err(ReferenceError::NotEquilibrium { distance });
        }
        Ok(eq)
    }

    /// The smallest equilibrium whose first state equals `r1` (the FMU's set-point).
    pub fn equilibrium_for_first_state(&self, r1: f64) -> Result<Equilibrium, ReferenceError> {
        if !r1.is_finite() {
            return Err(ReferenceError::NonFinite(0));
        }
        let row = self.m_x.row(0).transpose();
        let norm2 = row.norm_squared();
        if norm2 < 1e-20 {
            return if r1 == 0.0 {
                Ok(self.origin())
            } else {
                Err(ReferenceError::FirstStateFixed)
            };
        }
        Ok(self.equilibrium_from_theta(row * (r1 / norm2)))
    }

    /// The unsaturated LQR law for tracking: `u = u_r - K (x - x_r)`.
    pub fn lqr_input(&self, x: &DVector<f64>, eq: &Equilibrium) -> DVector<f64> {
        &eq.u - &self.k * (x - &eq.x)
    }

    /// Clamps an input to the spec's bounds.
    pub fn saturate(&self, u: &DVector<f64>) -> DVector<f64> {
        DVector::from_fn(u.len(), |i, _| {
            u[i].clamp(self.spec.u_min[i], self.spec.u_max[i])
        })
    }

    /// True when `x` is within the state bounds (within `tol`).
    pub fn state_admissible(&self, x: &DVector<f64>, tol: f64) -> bool {
        (0..x.len()).all(|i| x[i] >= self.spec.x_min[i] - tol && x[i] <= self.spec.x_max[i] + tol)
    }

    /// True when `u` is within the input bounds (within `tol`).
    pub fn input_admissible(&self, u: &DVector<f64>, tol: f64) -> bool {
        (0..u.len()).all(|i| u[i] >= self.spec.u_min[i] - tol && u[i] <= self.spec.u_max[i] + tol)
    }

    /// The output constraints of the augmented system `z = (e, θ)`: `F z <= f`, the
    /// state and input bounds written in `z`, and the steady-state rows on `θ`.
    fn augmented_constraints(
        &self,
        bounds: &Bounds,
    ) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let n = self.spec.states();
        let m = self.spec.inputs();
        let p = self.reference_dim();
        let mut f_rows: Vec<Vec<f64>> = Vec::new();
        let mut f_rhs: Vec<f64> = Vec::new();
        let mut ss_rows: Vec<Vec<f64>> = Vec::new();
        let mut ss_rhs: Vec<f64> = Vec::new();
        let mut add = |coef_e: Vec<f64>, coef_theta: Vec<f64>, lo: f64, hi: f64| {
            let tighten = if lo.is_finite() && hi.is_finite() {
                bounds.margin * 0.5 * (hi - lo)
            } else {
                let finite = if hi.is_finite() { hi.abs() } else { lo.abs() };
                bounds.margin * finite.max(1.0)
            };
            let mut up: Vec<f64> = coef_e.clone();
            up.extend(&coef_theta);
            let down: Vec<f64> = up.iter().map(|x| -x).collect();
            let mut ss_up = vec![0.0; n];
            ss_up.extend(&coef_theta);
            let ss_down: Vec<f64> = ss_up.iter().map(|x| -x).collect();
            if hi.is_finite() {
                f_rows.push(up);
                f_rhs.push(hi);
                ss_rows.push(ss_up);
                ss_rhs.push(hi - tighten);
            }
            if lo.is_finite() {
                f_rows.push(down);
                f_rhs.push(-lo);
                ss_rows.push(ss_down);
                ss_rhs.push(-lo - tighten);
            }
        };
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            let th: Vec<f64> = (0..p).map(|j| self.m_x[(i, j)]).collect();
            add(e, th, bounds.x_min[i], bounds.x_max[i]);
        }
        for i in 0..m {
            let e: Vec<f64> = (0..n).map(|j| -self.k[(i, j)]).collect();
            let th: Vec<f64> = (0..p).map(|j| self.m_u[(i, j)]).collect();
            add(e, th, bounds.u_min[i], bounds.u_max[i]);
        }
        let dim = n + p;
        let to_mat = |rows: &[Vec<f64>]| DMatrix::from_fn(rows.len(), dim, |r, c| rows[r][c]);
        (
            to_mat(&f_rows),
            DVector::from_vec(f_rhs),
            to_mat(&ss_rows),
            DVector::from_vec(ss_rhs),
        )
    }

    /// Gilbert and Tan (1991): stack `F A_z^k z <= f` for k = 0, 1, ... until the
    /// constraints of the next step are all redundant (checked by LP), then drop the
    /// redundant rows.
    ///
    /// With `w_bar`, the set is robust against a disturbance `|w_i| <= w_bar_i` added
    /// to `e+` every step: the rows of step `k` are tightened by
    /// `Σ_{j<k} |F A_z^j|_e w_bar` ([`crate::robust`]).
    fn invariant_set(
        &self,
        bounds: &Bounds,
        w_bar: Option<&[f64]>,
        budget: &Budget,
    ) -> Result<TerminalSet, DesignError> {
        let n = self.spec.states();
        let p = self.reference_dim();
        let dim = n + p;
        let (f, f_rhs, ss, ss_rhs) = self.augmented_constraints(bounds);
        // The accumulated tightening of each row of F, and F A_z^{k-1}.
        let mut tightening = DVector::<f64>::zeros(f.nrows());
        let mut previous = f.clone();
        let mut a_z = DMatrix::<f64>::identity(dim, dim);
        a_z.view_mut((0, 0), (n, n)).copy_from(&self.closed_loop());
        let mut h_rows: Vec<DVector<f64>> = Vec::new();
        let mut h_rhs: Vec<f64> = Vec::new();
        for i in 0..f.nrows() {
            h_rows.push(f.row(i).transpose());
            h_rhs.push(f_rhs[i]);
        }
        // Under the disturbance the state does not come to rest at the steady state but
        // within `Σ_j A_cl^j E W` of it: the admissible steady states keep that much
        // more room (then the rows of late steps are redundant, as without it).
        let mut ss_rhs = ss_rhs;
        if let Some(w) = w_bar {
            let f_e = f.columns(0, n).into_owned();
            let a_cl = self.closed_loop();
            let mut term = f_e.clone();
            for _ in 0..10 * MAX_DETERMINEDNESS_INDEX {
                let step: Vec<f64> = (0..f.nrows())
                    .map(|i| (0..n).map(|j| term[(i, j)].abs() * w[j]).sum())
                    .collect();
                for (r, v) in ss_rhs.iter_mut().zip(&step) {
                    *r -= v;
                }
                if step.iter().all(|v| *v < 1e-15) {
                    break;
                }
                term = &term * &a_cl;
            }
        }
        for i in 0..ss.nrows() {
            h_rows.push(ss.row(i).transpose());
            h_rhs.push(ss_rhs[i]);
        }
        let build = |rows: &[DVector<f64>], rhs: &[f64]| {
            (
                DMatrix::from_fn(rows.len(), dim, |r, c| rows[r][c]),
                DVector::from_column_slice(rhs),
            )
        };
        if f.nrows() == 0 {
            // No bounds at all: every state is admissible forever.
            return Ok(TerminalSet {
                h_e: DMatrix::zeros(0, n),
                g: DMatrix::zeros(0, p),
                h: DVector::zeros(0),
                determinedness_index: 0,
            });
        }
        let mut power = a_z.clone();
        let mut determined = None;
        // The box around O_0 bounds every later O_k: rows of high powers of the
        // (stable) closed loop shrink, and the box then proves them redundant without
        // an LP. Recomputing it per step costs more LPs than it saves (measured).
        let bbox = {
            let (hm, hv) = build(&h_rows, &h_rhs);
            LpSolver::new(&hm, &hv).bounding_box()
        };
        for k in 1..=MAX_DETERMINEDNESS_INDEX {
            // Test every row of step k against O_{k-1} with one solver, then add the
            // ones that are not redundant.
            let (hm, hv) = build(&h_rows, &h_rhs);
            let mut lp = LpSolver::new(&hm, &hv);
            if w_bar.is_some() && !matches!(lp.maximize(&vec![0.0; dim]), LpOutcome::Max(_)) {
                return Err(field_error(
                    "terminal",
                    "the robust invariant set is empty: the linearization error is too large for these bounds",
                ));
            }
            if let Some(w) = w_bar {
                for i in 0..f.nrows() {
                    tightening[i] += (0..n).map(|j| previous[(i, j)].abs() * w[j]).sum::<f64>();
                }
            }
            let cand = &f * &power;
            let mut new_rows = Vec::new();
            for i in 0..cand.nrows() {
                let row = cand.row(i).transpose();
                let bound = f_rhs[i] - tightening[i];
                let tol = REDUNDANCY_TOL * (1.0 + bound.abs());
                if let Some(bmax) = polytope::box_max(&bbox, row.as_slice()) {
                    if bmax <= bound + tol {
                        continue;
                    }
                }
                budget.check()?;
                let redundant = matches!(
                    lp.maximize(row.as_slice()),
                    LpOutcome::Max(v) if v <= bound + tol
                );
                if !redundant {
                    new_rows.push((row, bound));
                }
            }
            let added = !new_rows.is_empty();
            for (row, bound) in new_rows {
                h_rows.push(row);
                h_rhs.push(bound);
            }
            if !added {
                determined = Some(k - 1);
                break;
            }
            previous = cand;
            power = &power * &a_z;
        }
        let Some(determinedness_index) = determined else {
            return Err(field_error(
                "terminal",
                format!(
                    "the maximal invariant set of the LQR closed loop is not finitely determined within {MAX_DETERMINEDNESS_INDEX} steps; \
                     use \"terminal\": \"none\" or check the bounds"
                ),
            ));
        };
        let (hm, hv) = build(&h_rows, &h_rhs);
        let pruned = Polytope::new(hm, hv).remove_redundant_within(REDUNDANCY_TOL, budget)?;
        if pruned.rows() == 0 || matches!(pruned.maximize(&vec![0.0; dim]), LpOutcome::Empty) {
            return Err(field_error(
                "terminal",
                "the invariant set is empty: the bounds admit no equilibrium",
            ));
        }
        Ok(TerminalSet {
            h_e: pruned.h_mat.columns(0, n).into_owned(),
            g: pruned.h_mat.columns(n, p).into_owned(),
            h: pruned.h_vec,
            determinedness_index,
        })
    }
}
