//! The one-step guard of the transition mode: constraint satisfaction wins over the
//! exact convex blend of eq. (gradual).
//!
//! In transition mode the controller blends the LQR with the last certified plan,
//! `u_b = β sat(u_lqr) + (1 - β) u_mpc[j]`. Each term alone may keep the state bounds
//! while the blend runs along one and crosses it by a hair (or more, when the plan and
//! the LQR pull to opposite sides of a bound). The rule:
//!
//! * if the model's next state `x+ = A x̂ + B u_b` lies within the state bounds, `u_b`
//!   is applied as is;
//! * otherwise the input nearest to `u_b` (Euclidean distance) that keeps `x+` within
//!   the bounds, tightened by [`GUARD_MARGIN`], and `u` within the input bounds is
//!   applied: the projection of `u_b` onto
//!   `{u : u_min <= u <= u_max, x_min <= A x̂ + B u <= x_max}`, a QP of `m` variables
//!   solved with Clarabel only on the samples that need it;
//! * if no input keeps `x+` inside (the set is empty, or the solver cannot decide), the
//!   blend is applied: the guard never makes the input worse than eq. (gradual);
//! * if the model's `x+` under `u_b` is not finite (a nonlinear model that is not
//!   defined there, or an overflow), nothing can be said of it: the guard reports it, and
//!   the controller fails the sample rather than apply an input it cannot check.
//!
//! For a spec with nonlinear `dynamics`, `x+ = F(x̂, u)` (one sample of the spec's
//! integrator); the projection's constraints are its linearization in `u` at `u_b`,
//! `F(x̂, u_b) + B_b (u - u_b)` with `B_b = dF/du` exact, and the input it finds is
//! kept only when the nonlinear `F(x̂, u)` is inside the bounds.
//!
//! The guard is for the nominal model, like the plan it protects.

use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};
use plant_model::Design;
use plant_model::polytope::to_csc;

/// How far inside each state bound the guard aims: `GUARD_MARGIN · (1 + |bound|)`, so
/// that the solver's own tolerance cannot leave the next state a rounding error outside.
pub const GUARD_MARGIN: f64 = 1e-9;

/// What the guard did with a blended input.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Guarded {
    /// The blend keeps the next state inside: unchanged.
    Kept,
    /// Moved to the nearest input that keeps it inside.
    Moved(DVector<f64>),
    /// No input keeps it inside; the blend stays.
    Impossible,
    /// The model's next state under the blend, which is not finite.
    NotFinite(DVector<f64>),
}

/// Applies the rule of the [module docs](self) to the blended input `u_b` at the state
/// `x` (the state `u_b` is applied in).
pub(crate) fn guard(design: &Design, x: &DVector<f64>, u_b: &DVector<f64>) -> Guarded {
    let spec = &design.spec;
    let next = spec.model_step(x, u_b);
    if next.iter().any(|v| !v.is_finite()) {
        return Guarded::NotFinite(next);
    }
    if design.state_admissible(&next, 0.0) {
        return Guarded::Kept;
    }
    // x+ = free + B u: exact for a linear model, the linearization at u_b otherwise.
    let (free, b_mat) = match &spec.dynamics {
        None => (&spec.a * x, spec.b.clone()),
        Some(d) => {
            let (_, _, b_b) = d.step_jacobian(x.as_slice(), u_b.as_slice());
            (&next - &b_b * u_b, b_b)
        }
    };
    // Rows G u <= g: the state bounds of x+ (finite ones), then the input bounds.
    let (n, m) = (spec.states(), spec.inputs());
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::with_capacity(2 * (n + m));
    for i in 0..n {
        let b_row: Vec<f64> = (0..m).map(|j| b_mat[(i, j)]).collect();
        let (lo, hi) = (spec.x_min[i], spec.x_max[i]);
        if hi.is_finite() {
            rows.push((
                b_row.clone(),
                hi - GUARD_MARGIN * (1.0 + hi.abs()) - free[i],
            ));
        }
        if lo.is_finite() {
            let neg: Vec<f64> = b_row.iter().map(|v| -v).collect();
            rows.push((neg, -(lo + GUARD_MARGIN * (1.0 + lo.abs())) + free[i]));
        }
    }
    for j in 0..m {
        let mut unit = vec![0.0; m];
        if spec.u_max[j].is_finite() {
            unit[j] = 1.0;
            rows.push((unit.clone(), spec.u_max[j]));
        }
        if spec.u_min[j].is_finite() {
            unit[j] = -1.0;
            rows.push((unit, -spec.u_min[j]));
        }
    }
    let g = DMatrix::from_fn(rows.len(), m, |r, c| rows[r].0[c]);
    let rhs: Vec<f64> = rows.iter().map(|r| r.1).collect();
    if rhs.iter().any(|v| !v.is_finite()) {
        return Guarded::Impossible;
    }
    // minimize 1/2 |u - u_b|^2 = 1/2 u'u - u_b'u + const
    let p = to_csc(&DMatrix::identity(m, m));
    let q: Vec<f64> = u_b.iter().map(|v| -v).collect();
    let cones = [SupportedConeT::NonnegativeConeT(rows.len())];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_feas(1e-11)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .build()
        .unwrap_or_default();
    let Ok(mut solver) = DefaultSolver::new(&p, &q, &to_csc(&g), &rhs, &cones, settings) else {
        return Guarded::Impossible;
    };
    solver.solve();
    if !matches!(
        solver.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return Guarded::Impossible;
    }
    let u = design.saturate(&DVector::from_column_slice(&solver.solution.x));
    let moved_next = spec.model_step(x, &u);
    if u.iter().all(|v| v.is_finite()) && design.state_admissible(&moved_next, 0.0) {
        Guarded::Moved(u)
    } else {
        Guarded::Impossible
    }
}
