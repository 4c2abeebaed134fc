//! The MPC QP of [`crate::qp`] on Clarabel, in sparse form: built once per (problem, N)
//! and re-solved by updating its right-hand side `b` only. The reference the Riccati
//! solver is tested against, and the solver it hands undecided horizons to.
//!
//! # Layout
//!
//! The variables are interleaved per stage as `z = (v_0, e_1, v_1, e_2, ..., v_{N-1},
//! e_N)`, the rows are the dynamics (`e_1 - B_0 v_0 = A_0 e_0 + c_0`,
//! `e_{k+1} - A_k e_k - B_k v_k = c_k`) as equalities, then the finite input and state
//! bounds stage by stage and the terminal rows as inequalities. Clarabel minimizes
//! `1/2 z'P z + q'z`, so its `P` is twice the block diagonal of `R`, `Q` and the DARE
//! solution, and `q = 0`. Only `b` depends on the state and the reference: a solver is
//! updated in place with `update_b`, which keeps its symbolic factorization. Clarabel
//! solves from scratch every time (no warm start), so the result of a solve does not
//! depend on the solver's history. Its plan and status go through the same check as every
//! solver's ([`crate::qp::plan_outcome`]).

use ::clarabel::algebra::CscMatrix;
use ::clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use mpc_protocol::{Rows, Status};

use crate::qp::{Outcome, QpShape, Target, before_solve, mat_vec, plan_outcome};

/// Interior-point settings of every MPC solve.
///
/// Chosen by measurement (`cargo run --release -p mpc-bench -- tolerances`; the tests in `tests/accuracy.rs` pin the outcome). Clarabel stops when the
/// duality gap is below the absolute *or* the relative tolerance. The MPC costs of
/// `ball-and-beam` run to the thousands while the cost's curvature in some input
/// directions is only `2R = 0.5`, so Clarabel's default relative gap of `1e-8` still
/// leaves the first input up to `1e-4` and later ones up to `8e-4` away from a
/// [`SolverSettings::tight`] solve on closed-loop trajectories. The defaults stop on an
/// absolute gap of `1e-7` instead (the relative `1e-10` only matters for costs above
/// `1e3`), which keeps every input within `6e-6` of the tight solve (the first within
/// `3e-6`) at about the iteration count of Clarabel's defaults. Iterative refinement is
/// off: it doubled the solve time at these sizes without making the inputs more accurate.
/// Equilibration stays on: without it the solves took 2 fewer iterations but the inputs
/// were up to `4e-4` off.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverSettings {
    /// Absolute duality-gap tolerance.
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance.
    pub tol_feas: f64,
    /// Absolute infeasibility-certificate tolerance.
    pub tol_infeas_abs: f64,
    /// Relative infeasibility-certificate tolerance.
    pub tol_infeas_rel: f64,
    /// Largest number of interior-point iterations; a solve that needs more is `failed`.
    pub max_iter: u32,
    /// Iterative refinement of each KKT solve.
    pub iterative_refinement: bool,
    /// Ruiz equilibration of the data.
    pub equilibrate: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            tol_gap_abs: 1e-7,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-7,
            tol_infeas_abs: 1e-8,
            tol_infeas_rel: 1e-8,
            max_iter: 100,
            iterative_refinement: false,
            equilibrate: true,
        }
    }
}

impl SolverSettings {
    /// The reference the defaults are measured against: an absolute gap and feasibility
    /// of `1e-9` (the relative gap `1e-12`, so that it does not stop earlier), iterative
    /// refinement on.
    #[must_use]
    pub fn tight() -> Self {
        Self {
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-12,
            tol_feas: 1e-9,
            tol_infeas_abs: 1e-9,
            tol_infeas_rel: 1e-9,
            max_iter: 200,
            iterative_refinement: true,
            equilibrate: true,
        }
    }

    /// Checks that every tolerance is a positive finite number and `max_iter >= 1`.
    ///
    /// # Errors
    ///
    /// A message naming the offending setting.
    pub fn validate(&self) -> Result<(), String> {
        let tolerances = [
            ("tol_gap_abs", self.tol_gap_abs),
            ("tol_gap_rel", self.tol_gap_rel),
            ("tol_feas", self.tol_feas),
            ("tol_infeas_abs", self.tol_infeas_abs),
            ("tol_infeas_rel", self.tol_infeas_rel),
        ];
        for (name, value) in tolerances {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("solver setting {name} is {value}, expected > 0"));
            }
        }
        if self.max_iter == 0 {
            return Err("solver setting max_iter is 0, expected >= 1".to_owned());
        }
        Ok(())
    }

    fn to_clarabel(&self) -> DefaultSettings<f64> {
        // Presolve must stay off so that `update_b` is allowed, and zeros must not be
        // dropped for the same reason. Clarabel's `time_limit` is never set: with a reused
        // solver its clock includes earlier solves (Clarabel.rs issue 233).
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .tol_gap_abs(self.tol_gap_abs)
            .tol_gap_rel(self.tol_gap_rel)
            .tol_feas(self.tol_feas)
            .tol_infeas_abs(self.tol_infeas_abs)
            .tol_infeas_rel(self.tol_infeas_rel)
            .max_iter(self.max_iter)
            .iterative_refinement_enable(self.iterative_refinement)
            .equilibrate_enable(self.equilibrate)
            .build()
            .unwrap_or_default()
    }
}

/// Index in `z` of `v_k`.
fn v_index(shape: &QpShape, k: usize) -> usize {
    k * (shape.n + shape.m)
}

/// Index in `z` of `e_k`, `k >= 1`.
fn e_index(shape: &QpShape, k: usize) -> usize {
    (k - 1) * (shape.n + shape.m) + shape.m
}

fn variables(shape: &QpShape, horizon: usize) -> usize {
    horizon * (shape.n + shape.m)
}

fn equality_rows(shape: &QpShape, horizon: usize) -> usize {
    horizon * shape.n
}

fn inequality_rows(shape: &QpShape, horizon: usize) -> usize {
    horizon * shape.input_rows.len()
        + (horizon - 1) * shape.state_rows.len()
        + shape.terminal_h.len()
}

/// Why a horizon's solver could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// The horizon is 0.
    #[error("horizon must be at least 1")]
    ZeroHorizon,
    /// The QP's dynamics have fewer stages than the horizon.
    #[error("the QP has the dynamics of fewer than {horizon} stages")]
    Stages {
        /// The horizon.
        horizon: usize,
    },
    /// The QP has stage costs of its own ([`crate::qp::StageCost`]), which this solver
    /// does not read.
    #[error("the QP has stage costs of its own, which the Clarabel solver does not take")]
    StageCosts,
    /// Clarabel rejected the problem data or the settings.
    #[error("cannot set up the QP of horizon {horizon}: {message}")]
    Solver {
        /// The horizon.
        horizon: usize,
        /// Clarabel's message.
        message: String,
    },
}

/// The Clarabel solver of one horizon, built once and re-solved with new `b`.
pub struct HorizonSolver {
    horizon: usize,
    solver: DefaultSolver<f64>,
    /// Scratch `b`, rewritten on every solve.
    b: Vec<f64>,
}

impl std::fmt::Debug for HorizonSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HorizonSolver")
            .field("horizon", &self.horizon)
            .field("rows", &self.b.len())
            .finish_non_exhaustive()
    }
}

impl HorizonSolver {
    /// Builds the QP of `horizon` for `shape` and its Clarabel solver (symbolic and first
    /// numeric factorization happen here, once).
    ///
    /// # Errors
    ///
    /// [`BuildError::ZeroHorizon`] for `horizon == 0`, [`BuildError::Solver`] if Clarabel
    /// rejects the data or settings.
    pub fn new(
        shape: &QpShape,
        horizon: usize,
        settings: &SolverSettings,
    ) -> Result<Self, BuildError> {
        if horizon == 0 {
            return Err(BuildError::ZeroHorizon);
        }
        if !shape.stages.covers(horizon) {
            return Err(BuildError::Stages { horizon });
        }
        if shape.stages.has_costs() {
            return Err(BuildError::StageCosts);
        }
        let (n, m) = (shape.n, shape.m);
        let vars = variables(shape, horizon);
        let eq_rows = equality_rows(shape, horizon);
        let ineq_rows = inequality_rows(shape, horizon);

        // P: twice the block diagonal, upper triangle only.
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        let mut block = |offset: usize, mat: &[f64], dim: usize| {
            for r in 0..dim {
                for c in r..dim {
                    let v = mat[r * dim + c];
                    if v != 0.0 {
                        pi.push(offset + r);
                        pj.push(offset + c);
                        pv.push(2.0 * v);
                    }
                }
            }
        };
        for k in 0..horizon {
            block(v_index(shape, k), &shape.r, m);
            let terminal_cost = if k + 1 == horizon { &shape.p } else { &shape.q };
            block(e_index(shape, k + 1), terminal_cost, n);
        }
        let p_mat = CscMatrix::new_from_triplets(vars, vars, pi, pj, pv);

        // A: equality rows (dynamics), then inequality rows (bounds, terminal set).
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut push = |row: usize, col: usize, v: f64| {
            if v != 0.0 {
                ai.push(row);
                aj.push(col);
                av.push(v);
            }
        };
        for k in 0..horizon {
            let row0 = k * n;
            let stage = shape.stages.at(k);
            for i in 0..n {
                push(row0 + i, e_index(shape, k + 1) + i, 1.0);
                for j in 0..m {
                    push(row0 + i, v_index(shape, k) + j, -stage.b[i * m + j]);
                }
                if k >= 1 {
                    for j in 0..n {
                        push(row0 + i, e_index(shape, k) + j, -stage.a[i * n + j]);
                    }
                }
            }
        }
        let mut row = eq_rows;
        for k in 0..horizon {
            for bound in &shape.input_rows {
                let sign = if bound.upper { 1.0 } else { -1.0 };
                push(row, v_index(shape, k) + bound.index, sign);
                row += 1;
            }
            if k >= 1 {
                for bound in &shape.state_rows {
                    let sign = if bound.upper { 1.0 } else { -1.0 };
                    push(row, e_index(shape, k) + bound.index, sign);
                    row += 1;
                }
            }
        }
        let e_n = e_index(shape, horizon);
        for t in 0..shape.terminal_h.len() {
            for j in 0..n {
                push(row, e_n + j, shape.terminal_h_e[t * n + j]);
            }
            row += 1;
        }
        debug_assert_eq!(row, eq_rows + ineq_rows);
        let a_mat = CscMatrix::new_from_triplets(eq_rows + ineq_rows, vars, ai, aj, av);

        let mut cones = vec![SupportedConeT::ZeroConeT(eq_rows)];
        if ineq_rows > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(ineq_rows));
        }
        // The data equilibration depends on P and A only, so the initial b is irrelevant.
        let b = vec![0.0; eq_rows + ineq_rows];
        let q = vec![0.0; vars];
        let solver = DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings.to_clarabel())
            .map_err(|e| BuildError::Solver {
                horizon,
                message: e.to_string(),
            })?;
        Ok(Self { horizon, solver, b })
    }

    /// The horizon `N` of this solver.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Solves the MPC from the absolute state `x0` towards `target` (both of `shape`, the
    /// one this solver was built for). A state, target or shape that does not fit is a
    /// `failed` outcome, a non-finite state an `infeasible` one; neither panics.
    pub fn solve(&mut self, shape: &QpShape, x0: &[f64], target: &Target) -> Outcome {
        let (n, m) = (shape.n, shape.m);
        let horizon = self.horizon;
        let rows = equality_rows(shape, horizon) + inequality_rows(shape, horizon);
        if !(shape.stages.covers(horizon) && self.b.len() == rows) {
            return Outcome::mismatch();
        }
        if let Some(outcome) = before_solve(shape, x0, target) {
            return outcome;
        }

        let e0: Vec<f64> = x0.iter().zip(&target.x_r).map(|(x, r)| x - r).collect();
        self.b.fill(0.0);
        mat_vec(&shape.stages.at(0).a, &e0, &mut self.b[..n]);
        for k in 0..horizon {
            for (b, c) in self.b[k * n..(k + 1) * n]
                .iter_mut()
                .zip(&shape.stages.at(k).c)
            {
                *b += c;
            }
        }
        let mut row = equality_rows(shape, horizon);
        for k in 0..horizon {
            let len = target.input_rhs.len();
            self.b[row..row + len].copy_from_slice(&target.input_rhs);
            row += len;
            if k >= 1 {
                let len = target.state_rhs.len();
                self.b[row..row + len].copy_from_slice(&target.state_rhs);
                row += len;
            }
        }
        let len = target.terminal_rhs.len();
        self.b[row..row + len].copy_from_slice(&target.terminal_rhs);

        if let Err(e) = self.solver.update_b(&self.b) {
            // Cannot happen: same length as built and presolve is off. Report, don't panic.
            return Outcome::without_plan(
                Status::Failed,
                0,
                Some(format!("cannot update the QP: {e}")),
            );
        }
        self.solver.solve();
        let solution = &self.solver.solution;
        let iterations = solution.iterations;
        match solution.status {
            SolverStatus::Solved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Outcome::without_plan(Status::Infeasible, iterations, None);
            }
            other => {
                return Outcome::without_plan(
                    Status::Failed,
                    iterations,
                    Some(format!("solver stopped with status {other:?}")),
                );
            }
        }
        let z = &solution.x;
        if z.iter().any(|v| !v.is_finite()) {
            return Outcome::without_plan(
                Status::Failed,
                iterations,
                Some("solver returned a non-finite solution".to_owned()),
            );
        }

        let inputs = (0..horizon)
            .flat_map(|k| {
                let v = &z[v_index(shape, k)..v_index(shape, k) + m];
                (0..m).map(|j| (target.u_r[j] + v[j]).clamp(shape.u_min[j], shape.u_max[j]))
            })
            .collect();
        let inputs = Rows::from_row_major(inputs, m);
        plan_outcome(shape, target, x0, inputs, iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::extend_with_lqr;
    use plant_model::{Design, catalog};

    fn design(name: &str) -> Design {
        Design::new(catalog::get(name).unwrap()).unwrap()
    }

    fn solve(design: &Design, horizon: usize, x0: &[f64], r: &[f64]) -> Outcome {
        let shape = QpShape::new(design);
        let eq = design.equilibrium_for_state(r).unwrap();
        let target = shape.target(&eq);
        let mut solver = HorizonSolver::new(&shape, horizon, &SolverSettings::default()).unwrap();
        solver.solve(&shape, x0, &target)
    }

    #[test]
    fn lqr_continuation_equals_the_longer_solve_and_needs_an_inactive_base() {
        let d = design("paper-example");
        let eq = d.origin();
        let shape = QpShape::for_reference(&d, &eq);
        let target = shape.target(&eq);
        let settings = SolverSettings::default();
        let solve = |horizon: usize, x0: &[f64]| {
            HorizonSolver::new(&shape, horizon, &settings)
                .unwrap()
                .solve(&shape, x0, &target)
        };
        // alpha = (-1, 0.16) lies inside the terminal set: inactive from N = 1.
        let base = solve(1, &[-1.0, 0.16]);
        assert!(base.terminal_inactive);
        let derived = extend_with_lqr(&shape, &target, &base, 12).unwrap();
        let direct = solve(12, &[-1.0, 0.16]);
        assert_eq!(derived.iterations, 0);
        for (a, b) in derived
            .inputs
            .unwrap()
            .iter()
            .zip(direct.inputs.unwrap().iter())
        {
            assert!((a[0] - b[0]).abs() < 1e-6, "{} vs {}", a[0], b[0]);
        }
        assert!((derived.cost.unwrap() - direct.cost.unwrap()).abs() < 1e-6);
        assert!(extend_with_lqr(&shape, &target, &base, 1).is_none());
        // From (3.0, 0.15) at N = 9 the terminal constraint is active: no continuation.
        let active = solve(9, &[3.0, 0.15]);
        assert_eq!(active.status, Status::Optimal);
        assert!(!active.terminal_inactive);
        assert!(extend_with_lqr(&shape, &target, &active, 12).is_none());
    }

    #[test]
    fn mismatched_inputs_fail_without_panicking() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        let mut solver = HorizonSolver::new(&shape, 5, &SolverSettings::default()).unwrap();
        assert_eq!(solver.solve(&shape, &[0.0], &target).status, Status::Failed);
        let other = design("ball-and-beam");
        let other_shape = QpShape::new(&other);
        let out = solver.solve(
            &other_shape,
            &[0.0; 3],
            &other_shape.target(&other.origin()),
        );
        assert_eq!(out.status, Status::Failed);
        assert_eq!(
            solver.solve(&shape, &[f64::NAN, 0.0], &target).status,
            Status::Infeasible
        );
    }

    #[test]
    fn zero_horizon_is_rejected() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let err = HorizonSolver::new(&shape, 0, &SolverSettings::default()).unwrap_err();
        assert_eq!(err, BuildError::ZeroHorizon);
    }

    #[test]
    fn structure_leaves_out_infinite_bounds_and_theta_only_rows() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        assert_eq!(shape.state_rows.len(), 4);
        assert_eq!(shape.input_rows.len(), 2);
        let terminal = d.terminal.as_ref().unwrap();
        assert_eq!(
            shape.terminal_h.len() + shape.theta_h.len(),
            terminal.rows()
        );
        assert!(!shape.terminal_h.is_empty());

        let mut raw = catalog::raw("paper-example").unwrap();
        raw.x_min = None;
        raw.x_max = None;
        raw.terminal = Some("none".into());
        let free = Design::new(plant_model::ProblemSpec::from_raw(&raw).unwrap()).unwrap();
        let shape = QpShape::new(&free);
        assert!(shape.state_rows.is_empty());
        assert!(shape.terminal_h.is_empty());
        assert_eq!(inequality_rows(&shape, 5), 10);
    }

    #[test]
    fn unconstrained_solution_is_the_lqr() {
        // Without active constraints, the MPC with terminal cost P is the LQR: u_0 = -K x.
        let d = design("paper-example");
        let x0 = [-1.0, 0.16];
        for horizon in [1, 2, 5, 20] {
            let out = solve(&d, horizon, &x0, &[0.0, 0.0]);
            assert_eq!(out.status, Status::Optimal, "N = {horizon}");
            let u0 = out.inputs.as_ref().unwrap()[0][0];
            let lqr = -(d.k[(0, 0)] * x0[0] + d.k[(0, 1)] * x0[1]);
            assert!((u0 - lqr).abs() < 1e-5, "N = {horizon}: {u0} vs {lqr}");
            // The optimal cost of the unconstrained problem is x0' P x0.
            let v = x0[0] * (d.p[(0, 0)] * x0[0] + d.p[(0, 1)] * x0[1])
                + x0[1] * (d.p[(1, 0)] * x0[0] + d.p[(1, 1)] * x0[1]);
            assert!((out.cost.unwrap() - v).abs() < 1e-4 * v, "N = {horizon}");
        }
    }

    #[test]
    fn state_outside_bounds_is_infeasible_without_solving() {
        let d = design("paper-example");
        let out = solve(&d, 10, &[0.0, 0.25], &[0.0, 0.0]);
        assert_eq!(out.status, Status::Infeasible);
        assert_eq!(out.iterations, 0);
        assert!(out.message.unwrap().contains("state[1]"));
    }

    #[test]
    fn plan_follows_the_model_and_respects_the_bounds() {
        let d = design("ball-and-beam");
        let out = solve(&d, 15, &[0.1, 0.0, 0.0], &[0.52, 0.0, 0.0]);
        assert_eq!(out.status, Status::Optimal);
        let inputs = out.inputs.unwrap();
        let states = out.states.unwrap();
        assert_eq!(inputs.len(), 15);
        assert_eq!(states.len(), 16);
        assert_eq!(states[0], vec![0.1, 0.0, 0.0]);
        for k in 0..15 {
            let x = nalgebra::DVector::from_column_slice(&states[k]);
            let u = nalgebra::DVector::from_column_slice(&inputs[k]);
            let next = &d.spec.a * &x + &d.spec.b * &u;
            for i in 0..3 {
                assert!((next[i] - states[k + 1][i]).abs() < 1e-12);
            }
            assert!(d.input_admissible(&u, 0.0));
            assert!(d.state_admissible(&x, 1e-6));
        }
    }

    #[test]
    fn inadmissible_reference_is_infeasible() {
        let d = design("ball-and-beam");
        // 0.549 is an equilibrium inside the bound but within its steady-state margin.
        let out = solve(&d, 10, &[0.1, 0.0, 0.0], &[0.549, 0.0, 0.0]);
        assert_eq!(out.status, Status::Infeasible);
        assert!(out.message.unwrap().contains("not admissible"));
    }

    #[test]
    fn reused_solver_gives_bit_identical_results() {
        let d = design("ball-and-beam");
        let shape = QpShape::new(&d);
        let settings = SolverSettings::default();
        let eq = d.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
        let target = shape.target(&eq);
        let origin = shape.target(&d.origin());
        let mut fresh = HorizonSolver::new(&shape, 12, &settings).unwrap();
        let first = fresh.solve(&shape, &[0.1, 0.0, 0.0], &target);
        let mut used = HorizonSolver::new(&shape, 12, &settings).unwrap();
        used.solve(&shape, &[-0.4, 1.0, 0.3], &origin);
        used.solve(&shape, &[0.5, -2.0, -0.7], &target);
        let again = used.solve(&shape, &[0.1, 0.0, 0.0], &target);
        assert_eq!(first, again);
    }

    #[test]
    fn specialized_shape_has_fewer_rows_and_the_same_solution() {
        let d = design("ball-and-beam");
        let eq = d.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
        let general = QpShape::new(&d);
        let special = QpShape::for_reference(&d, &eq);
        assert!(special.terminal_rows() < general.terminal_rows() / 2);
        let settings = SolverSettings::tight();
        for x0 in [[0.1, 0.0, 0.0], [-0.4, 1.0, 0.5], [0.5, -0.5, -0.2]] {
            for horizon in [6, 14, 22] {
                let a = HorizonSolver::new(&general, horizon, &settings)
                    .unwrap()
                    .solve(&general, &x0, &general.target(&eq));
                let b = HorizonSolver::new(&special, horizon, &settings)
                    .unwrap()
                    .solve(&special, &x0, &special.target(&eq));
                assert_eq!(a.status, b.status, "{x0:?} N = {horizon}");
                if let (Some(ua), Some(ub)) = (&a.inputs, &b.inputs) {
                    for (ra, rb) in ua.iter().zip(ub) {
                        assert!((ra[0] - rb[0]).abs() < 1e-5, "{x0:?} N = {horizon}");
                    }
                }
            }
        }
        // An inadmissible reference stays inadmissible.
        let edge = d.equilibrium_for_state(&[0.549, 0.0, 0.0]).unwrap();
        assert!(
            !QpShape::for_reference(&d, &edge)
                .target(&edge)
                .is_admissible()
        );
    }

    #[test]
    fn settings_validation_names_the_setting() {
        let bad = SolverSettings {
            tol_feas: 0.0,
            ..SolverSettings::default()
        };
        assert!(bad.validate().unwrap_err().contains("tol_feas"));
        let bad = SolverSettings {
            max_iter: 0,
            ..SolverSettings::default()
        };
        assert!(bad.validate().unwrap_err().contains("max_iter"));
        assert_eq!(SolverSettings::default().validate(), Ok(()));
        assert_eq!(SolverSettings::tight().validate(), Ok(()));
    }

    #[test]
    fn an_optimal_whose_plan_misses_a_bound_is_failed() {
        // Stopped on a loose gap and feasibility (1e-2), Clarabel calls its answer solved
        // while the plan's states overshoot an active bound by more than PLAN_TOL: the
        // shared check makes that `failed`, naming the bound, as it does for Riccati.
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        let loose = SolverSettings {
            tol_gap_abs: 1e-2,
            tol_gap_rel: 1e-2,
            tol_feas: 1e-2,
            ..SolverSettings::default()
        };
        let x0 = [3.0, 0.15];
        let out = HorizonSolver::new(&shape, 9, &loose)
            .unwrap()
            .solve(&shape, &x0, &target);
        assert_eq!(out.status, Status::Failed, "{out:?}");
        assert!(out.inputs.is_none());
        let message = out.message.unwrap();
        assert!(message.contains("violates"), "{message}");
        let tight = HorizonSolver::new(&shape, 9, &SolverSettings::default())
            .unwrap()
            .solve(&shape, &x0, &target);
        assert_eq!(tight.status, Status::Optimal);
    }
}
