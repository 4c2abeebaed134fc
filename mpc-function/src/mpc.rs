//! The MPC QP of one horizon in sparse form, built once on Clarabel and re-solved by
//! updating its right-hand side `b` only.
//!
//! # The QP
//!
//! For a design with `n` states, `m` inputs and an equilibrium `(x_r, u_r)` of the
//! reference, the variables are the deviations `v_k = u_k - u_r` and
//! `e_{k+1} = x_{k+1} - x_r`, interleaved per stage as `z = (v_0, e_1, v_1, e_2, ...,
//! v_{N-1}, e_N)`. The deviation of the measured state, `e_0 = x_0 - x_r`, is data, not a
//! variable, so that fixing it costs no equality rows and no degenerate bound rows.
//!
//! ```text
//! minimize    Σ_{k<N} e_k'Q e_k + v_k'R v_k + e_N'P e_N         (no factor 1/2)
//! subject to  e_1 - B v_0               = A e_0
//!             e_{k+1} - A e_k - B v_k   = 0                     k = 1..N-1
//!             x_min - x_r <= e_k <= x_max - x_r                 k = 1..N-1
//!             u_min - u_r <= v_k <= u_max - u_r                 k = 0..N-1
//!             H e_N <= h - G θ                                  (unless `terminal: none`)
//! ```
//!
//! The bound on `x_0` (k = 0) is checked directly on the request state. Clarabel
//! minimizes `1/2 z'P z + q'z`, so its `P` is twice the block diagonal of `R`, `Q` and the
//! DARE solution, and `q = 0`. Rows of infinite bounds are left out of the structure (the
//! spec's bounds are fixed per problem), and so are the rows of the terminal set that do not
//! involve `e` (they only say whether the reference is admissible and are checked per
//! request). Only `b` depends on the state and the reference: a solver is built once per
//! (problem, N) and updated in place with `update_b`, which keeps its symbolic
//! factorization. Clarabel solves from scratch every time (no warm start), so the result of
//! a solve does not depend on the solver's history.
//!
//! The returned plan is absolute: inputs `u_k = u_r + v_k`, clamped to the input bounds
//! (they may overshoot by the solver tolerance), and states predicted by the model
//! `x_{k+1} = A x_k + B u_k` from the request state under those inputs, so the plan is
//! exactly consistent with the model. Its `cost` is eq. (1) evaluated on that plan.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use mpc_protocol::{Rows, Status};
use plant_model::tolerance::{BOUND_TOL, SET_TOL, ZERO_ROW, within};
use plant_model::{Design, Equilibrium};

/// Slack (distance, the rows having unit norm) by which every terminal row must hold at
/// the optimum for the terminal constraint to count as inactive. Far above the solver's
/// accuracy (inputs and states within about 1e-5), so an inactive verdict is never an
/// artefact of tolerance.
pub const INACTIVE_SLACK: f64 = 1e-4;

/// Interior-point settings of every MPC solve.
///
/// Chosen by measurement (`cargo run --release -p mpc-function --bin mpc-bench --
/// tolerances`; the tests in `tests/accuracy.rs` pin the outcome). Clarabel stops when the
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

/// One finite box bound on a state or input entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoundRow {
    /// Entry of the state or input vector.
    pub(crate) index: usize,
    /// `true` for `<= max`, `false` for `>= min`.
    pub(crate) upper: bool,
}

/// The horizon-independent data of a design's MPC: model, costs and the rows that the
/// QP of every horizon is assembled from. Built once per problem.
#[derive(Debug, Clone)]
pub struct QpShape {
    pub(crate) n: usize,
    pub(crate) m: usize,
    /// Row-major `A` (n x n), `B` (n x m), `Q`, `R`, `P`.
    pub(crate) a: Vec<f64>,
    pub(crate) b: Vec<f64>,
    pub(crate) q: Vec<f64>,
    pub(crate) r: Vec<f64>,
    pub(crate) p: Vec<f64>,
    /// Row-major LQR gain `K` (m x n).
    pub(crate) k: Vec<f64>,
    /// Whether the design has a terminal set (as opposed to `terminal: none`).
    pub(crate) has_terminal: bool,
    pub(crate) x_min: Vec<f64>,
    pub(crate) x_max: Vec<f64>,
    pub(crate) u_min: Vec<f64>,
    pub(crate) u_max: Vec<f64>,
    pub(crate) state_rows: Vec<BoundRow>,
    pub(crate) input_rows: Vec<BoundRow>,
    /// Terminal rows that involve `e`: `H` (row-major, rows x n), `h`, `G` (row-major,
    /// rows x p).
    pub(crate) terminal_h_e: Vec<f64>,
    pub(crate) terminal_h: Vec<f64>,
    pub(crate) terminal_g: Vec<f64>,
    /// Euclidean norm of each terminal row of `H`, to measure slacks as distances.
    pub(crate) terminal_norms: Vec<f64>,
    /// Terminal rows that only involve `θ`: `0 <= h - G θ` says the reference is
    /// admissible.
    pub(crate) theta_h: Vec<f64>,
    pub(crate) theta_g: Vec<f64>,
    /// Dimension of `θ`.
    pub(crate) theta_dim: usize,
}

fn row_major(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.len());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// `out = M x` for a row-major `M` with `x.len()` columns.
pub(crate) fn mat_vec(m: &[f64], x: &[f64], out: &mut [f64]) {
    let cols = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = m[i * cols..(i + 1) * cols]
            .iter()
            .zip(x)
            .map(|(a, b)| a * b)
            .sum();
    }
}

/// `x' M x` for a row-major square `M`.
fn quad_form(m: &[f64], x: &[f64]) -> f64 {
    let k = x.len();
    let mut sum = 0.0;
    for i in 0..k {
        let row: f64 = m[i * k..(i + 1) * k]
            .iter()
            .zip(x)
            .map(|(a, b)| a * b)
            .sum();
        sum += x[i] * row;
    }
    sum
}

fn bound_rows(lo: &[f64], hi: &[f64]) -> Vec<BoundRow> {
    let mut rows = Vec::new();
    for (index, (l, h)) in lo.iter().zip(hi).enumerate() {
        if h.is_finite() {
            rows.push(BoundRow { index, upper: true });
        }
        if l.is_finite() {
            rows.push(BoundRow {
                index,
                upper: false,
            });
        }
    }
    rows
}

impl QpShape {
    /// The QP data of a design.
    #[must_use]
    pub fn new(design: &Design) -> Self {
        let spec = &design.spec;
        let n = spec.states();
        let m = spec.inputs();
        let vec = |v: &nalgebra::DVector<f64>| v.iter().copied().collect::<Vec<f64>>();
        let (x_min, x_max, u_min, u_max) = (
            vec(&spec.x_min),
            vec(&spec.x_max),
            vec(&spec.u_min),
            vec(&spec.u_max),
        );
        let theta_dim = design.reference_dim();
        let mut shape = Self {
            n,
            m,
            a: row_major(&spec.a),
            b: row_major(&spec.b),
            q: row_major(&spec.q),
            r: row_major(&spec.r),
            p: row_major(&design.p),
            k: row_major(&design.k),
            has_terminal: design.terminal.is_some(),
            state_rows: bound_rows(&x_min, &x_max),
            input_rows: bound_rows(&u_min, &u_max),
            x_min,
            x_max,
            u_min,
            u_max,
            terminal_h_e: Vec::new(),
            terminal_h: Vec::new(),
            terminal_g: Vec::new(),
            terminal_norms: Vec::new(),
            theta_h: Vec::new(),
            theta_g: Vec::new(),
            theta_dim,
        };
        if let Some(terminal) = &design.terminal {
            for i in 0..terminal.rows() {
                let g_row = (0..theta_dim).map(|j| terminal.g[(i, j)]);
                if terminal.h_e.row(i).amax() < ZERO_ROW {
                    shape.theta_h.push(terminal.h[i]);
                    shape.theta_g.extend(g_row);
                } else {
                    shape.terminal_h.push(terminal.h[i]);
                    shape.terminal_g.extend(g_row);
                    shape
                        .terminal_h_e
                        .extend((0..n).map(|j| terminal.h_e[(i, j)]));
                    shape.terminal_norms.push(terminal.h_e.row(i).norm());
                }
            }
        }
        shape
    }

    /// The QP data of a design specialized to one reference: the terminal set's slice
    /// `{e : H e <= h - G θ}` for the equilibrium's `θ`, with the rows that are redundant
    /// for this `θ` removed (one LP each). The feasible set is the same as with
    /// [`QpShape::new`], but the solver has fewer rows and needs fewer iterations (on
    /// `ball-and-beam` at r = 0.52, 31 of 82 rows remain and a solve takes a third less).
    /// An inadmissible reference (empty slice) gives a shape whose target is inadmissible.
    #[must_use]
    pub fn for_reference(design: &Design, eq: &Equilibrium) -> Self {
        let mut shape = Self::new(design);
        let Some(terminal) = &design.terminal else {
            return shape;
        };
        let Some(slice) = terminal.slice(&eq.theta) else {
            // Keep the θ-only rows: they make the target inadmissible.
            return shape;
        };
        let pruned = slice.remove_redundant(SET_TOL);
        let n = shape.n;
        shape.terminal_h_e = row_major(&pruned.h_mat);
        shape.terminal_h = pruned.h_vec.iter().copied().collect();
        shape.terminal_g = vec![0.0; pruned.rows() * shape.theta_dim];
        shape.terminal_norms = (0..pruned.rows())
            .map(|i| pruned.h_mat.row(i).norm())
            .collect();
        shape.theta_h.clear();
        shape.theta_g.clear();
        debug_assert_eq!(shape.terminal_h_e.len(), pruned.rows() * n);
        shape
    }

    /// Rows of the terminal constraint in the QP.
    #[must_use]
    pub fn terminal_rows(&self) -> usize {
        self.terminal_h.len()
    }

    /// Number of states `n`.
    #[must_use]
    pub fn states(&self) -> usize {
        self.n
    }

    /// Number of inputs `m`.
    #[must_use]
    pub fn inputs(&self) -> usize {
        self.m
    }

    /// The reference-dependent right-hand sides for the equilibrium `eq` (of the same
    /// design), computed once per request and shared by all its horizons.
    #[must_use]
    pub fn target(&self, eq: &Equilibrium) -> Target {
        let x_r: Vec<f64> = eq.x.iter().copied().collect();
        let u_r: Vec<f64> = eq.u.iter().copied().collect();
        let theta: Vec<f64> = eq.theta.iter().copied().collect();
        let bound_rhs = |rows: &[BoundRow], lo: &[f64], hi: &[f64], at: &[f64]| {
            rows.iter()
                .map(|row| {
                    if row.upper {
                        hi[row.index] - at[row.index]
                    } else {
                        at[row.index] - lo[row.index]
                    }
                })
                .collect::<Vec<f64>>()
        };
        let state_rhs = bound_rhs(&self.state_rows, &self.x_min, &self.x_max, &x_r);
        let input_rhs = bound_rhs(&self.input_rows, &self.u_min, &self.u_max, &u_r);
        let rhs = |h: &[f64], g: &[f64]| {
            let mut out = vec![0.0; h.len()];
            if self.theta_dim > 0 {
                mat_vec(g, &theta, &mut out);
            }
            h.iter()
                .zip(&out)
                .map(|(h, gt)| h - gt)
                .collect::<Vec<f64>>()
        };
        let terminal_rhs = rhs(&self.terminal_h, &self.terminal_g);
        let admissible = rhs(&self.theta_h, &self.theta_g)
            .iter()
            .all(|&v| v >= -SET_TOL);
        Target {
            x_r,
            u_r,
            state_rhs,
            input_rhs,
            terminal_rhs,
            admissible,
        }
    }

    /// Index in `z` of `v_k`.
    fn v_index(&self, k: usize) -> usize {
        k * (self.n + self.m)
    }

    /// Index in `z` of `e_k`, `k >= 1`.
    fn e_index(&self, k: usize) -> usize {
        (k - 1) * (self.n + self.m) + self.m
    }

    fn variables(&self, horizon: usize) -> usize {
        horizon * (self.n + self.m)
    }

    fn equality_rows(&self, horizon: usize) -> usize {
        horizon * self.n
    }

    fn inequality_rows(&self, horizon: usize) -> usize {
        horizon * self.input_rows.len()
            + (horizon - 1) * self.state_rows.len()
            + self.terminal_h.len()
    }
}

/// The reference-dependent data of one request: equilibrium and right-hand sides.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub(crate) x_r: Vec<f64>,
    pub(crate) u_r: Vec<f64>,
    /// `x_max - x_r` or `x_r - x_min` per finite state bound row.
    pub(crate) state_rhs: Vec<f64>,
    /// `u_max - u_r` or `u_r - u_min` per finite input bound row.
    pub(crate) input_rhs: Vec<f64>,
    /// `h - G θ` of the terminal rows that involve `e`.
    pub(crate) terminal_rhs: Vec<f64>,
    /// Whether the rows of the terminal set that only involve `θ` hold.
    pub(crate) admissible: bool,
}

impl Target {
    /// Whether the terminal set for this reference is non-empty (the equilibrium keeps
    /// the margin from the bounds the terminal set was computed with).
    #[must_use]
    pub fn is_admissible(&self) -> bool {
        self.admissible
    }
}

/// The result of one horizon's solve, before timing is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// `optimal`, `infeasible` or `failed` (never `skipped`).
    pub status: Status,
    /// Cost of eq. (1) of the returned plan, when optimal.
    pub cost: Option<f64>,
    /// `N` rows of `m` absolute inputs, when optimal.
    pub inputs: Option<Rows>,
    /// `N + 1` rows of `n` absolute predicted states, when optimal.
    pub states: Option<Rows>,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Why the solve is not optimal (or how an optimal plan was obtained), for humans.
    pub message: Option<String>,
    /// Optimal, with the terminal set present and every terminal row at least
    /// [`INACTIVE_SLACK`] from active: the plan then solves every longer horizon too once
    /// continued by the LQR ([`extend_with_lqr`]).
    pub terminal_inactive: bool,
}

impl Outcome {
    /// An outcome with the given status and no plan.
    #[must_use]
    pub fn without_plan(status: Status, iterations: u32, message: Option<String>) -> Self {
        Self {
            status,
            cost: None,
            inputs: None,
            states: None,
            iterations,
            message,
            terminal_inactive: false,
        }
    }
}

/// The outcome decided without a solver, if any: `infeasible` when the reference is not
/// admissible or `x0` violates the state bounds (the bound at k = 0 of eq. 1, which the
/// QP does not carry because `e_0` is data).
#[must_use]
pub fn precheck(shape: &QpShape, x0: &[f64], target: &Target) -> Option<Outcome> {
    if !target.admissible {
        return Some(Outcome::without_plan(
            Status::Infeasible,
            0,
            Some(
                "the reference is not admissible: its terminal set is empty (the \
                 equilibrium is outside the bounds or within their steady-state margin)"
                    .to_owned(),
            ),
        ));
    }
    // A client that sends the prediction of a plan this function returned sees the
    // bounds met only to solver tolerance (e.g. -0.20000000002 for a bound of -0.2);
    // `x_0` is data, not a variable, so accepting it changes no constraint of the QP.
    let outside = |i: usize| !within(x0[i], shape.x_min[i], shape.x_max[i], BOUND_TOL);
    let i = (0..shape.n).find(|&i| outside(i))?;
    Some(Outcome::without_plan(
        Status::Infeasible,
        0,
        Some(format!(
            "state[{i}] = {} is outside its bounds [{}, {}]",
            x0[i], shape.x_min[i], shape.x_max[i]
        )),
    ))
}

/// Why a horizon's solver could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    /// The horizon is 0.
    #[error("horizon must be at least 1")]
    ZeroHorizon,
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
        let (n, m) = (shape.n, shape.m);
        let vars = shape.variables(horizon);
        let eq_rows = shape.equality_rows(horizon);
        let ineq_rows = shape.inequality_rows(horizon);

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
            block(shape.v_index(k), &shape.r, m);
            let terminal_cost = if k + 1 == horizon { &shape.p } else { &shape.q };
            block(shape.e_index(k + 1), terminal_cost, n);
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
            for i in 0..n {
                push(row0 + i, shape.e_index(k + 1) + i, 1.0);
                for j in 0..m {
                    push(row0 + i, shape.v_index(k) + j, -shape.b[i * m + j]);
                }
                if k >= 1 {
                    for j in 0..n {
                        push(row0 + i, shape.e_index(k) + j, -shape.a[i * n + j]);
                    }
                }
            }
        }
        let mut row = eq_rows;
        for k in 0..horizon {
            for bound in &shape.input_rows {
                let sign = if bound.upper { 1.0 } else { -1.0 };
                push(row, shape.v_index(k) + bound.index, sign);
                row += 1;
            }
            if k >= 1 {
                for bound in &shape.state_rows {
                    let sign = if bound.upper { 1.0 } else { -1.0 };
                    push(row, shape.e_index(k) + bound.index, sign);
                    row += 1;
                }
            }
        }
        let e_n = shape.e_index(horizon);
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
        let rows = shape.equality_rows(horizon) + shape.inequality_rows(horizon);
        let fits = x0.len() == n
            && self.b.len() == rows
            && target.x_r.len() == n
            && target.input_rhs.len() == shape.input_rows.len()
            && target.state_rhs.len() == shape.state_rows.len()
            && target.terminal_rhs.len() == shape.terminal_h.len();
        if !fits {
            // A caller's mix-up (state, target or solver of another shape): report it.
            return Outcome::without_plan(
                Status::Failed,
                0,
                Some("state, target and solver do not belong to the same QP".to_owned()),
            );
        }
        if let Some(outcome) = precheck(shape, x0, target) {
            return outcome;
        }

        let e0: Vec<f64> = x0.iter().zip(&target.x_r).map(|(x, r)| x - r).collect();
        self.b.fill(0.0);
        mat_vec(&shape.a, &e0, &mut self.b[..n]);
        let mut row = shape.equality_rows(horizon);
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
                let v = &z[shape.v_index(k)..shape.v_index(k) + m];
                (0..m).map(|j| (target.u_r[j] + v[j]).clamp(shape.u_min[j], shape.u_max[j]))
            })
            .collect();
        let inputs = Rows::from_row_major(inputs, m);
        plan_outcome(shape, target, x0, inputs, iterations)
    }
}

/// The optimal outcome of a plan: the states predicted by the model from `x0` under
/// `inputs`, the cost of eq. (1) of that plan, and whether its terminal constraint is
/// inactive; `failed` if anything is not finite.
pub(crate) fn plan_outcome(
    shape: &QpShape,
    target: &Target,
    x0: &[f64],
    inputs: Rows,
    iterations: u32,
) -> Outcome {
    let (n, m) = (shape.n, shape.m);
    let horizon = inputs.len();
    // The states row-major in one buffer, then one scratch buffer for the deviations
    // (n, then m): two allocations besides the returned rows.
    let mut states = vec![0.0; (horizon + 1) * n];
    states[..n].copy_from_slice(x0);
    let mut cost = 0.0;
    let mut dev = vec![0.0; n + m];
    for (k, u) in inputs.iter().enumerate() {
        let (past, next) = states.split_at_mut((k + 1) * n);
        let x = &past[k * n..];
        for ((d, a), b) in dev.iter_mut().zip(x).zip(&target.x_r) {
            *d = a - b;
        }
        cost += quad_form(&shape.q, &dev[..n]);
        for ((d, a), b) in dev.iter_mut().zip(u).zip(&target.u_r) {
            *d = a - b;
        }
        cost += quad_form(&shape.r, &dev[..m]);
        let next = &mut next[..n];
        mat_vec(&shape.a, x, next);
        for (i, xi) in next.iter_mut().enumerate() {
            *xi += shape.b[i * m..(i + 1) * m]
                .iter()
                .zip(u)
                .map(|(b, u)| b * u)
                .sum::<f64>();
        }
    }
    let e_n: Vec<f64> = states[horizon * n..]
        .iter()
        .zip(&target.x_r)
        .map(|(a, b)| a - b)
        .collect();
    cost += quad_form(&shape.p, &e_n);
    if !cost.is_finite() || states.iter().any(|v| !v.is_finite()) {
        return Outcome::without_plan(
            Status::Failed,
            iterations,
            Some("the predicted trajectory is not finite".to_owned()),
        );
    }
    let states = Rows::from_row_major(states, n);
    let terminal_inactive = shape.has_terminal && {
        let mut he = vec![0.0; shape.terminal_h.len()];
        mat_vec(&shape.terminal_h_e, &e_n, &mut he);
        (0..he.len())
            .all(|i| target.terminal_rhs[i] - he[i] >= INACTIVE_SLACK * shape.terminal_norms[i])
    };
    Outcome {
        status: Status::Optimal,
        cost: Some(cost),
        inputs: Some(inputs),
        states: Some(states),
        iterations,
        message: None,
        terminal_inactive,
    }
}

/// The optimal plan of a longer horizon from an optimal plan whose terminal constraint is
/// inactive: that plan continued by the LQR `u = u_r - K (x - x_r)` up to `horizon`.
///
/// Why it is optimal: with the terminal constraint inactive, the plan of horizon N also
/// solves the problem without it, whose cost bounds the infinite-horizon constrained
/// cost from below (`e_N'P e_N` is the unconstrained cost-to-go); continued by the LQR
/// inside the terminal set (invariant and admissible) it is feasible for the infinite
/// horizon at the same cost. So it attains the infinite-horizon optimum, and so does its
/// continuation for every horizon M > N, whose cost cannot be lower; the MPC of horizon M
/// is strictly convex (R > 0), so this is its unique solution. The continuation reports
/// 0 iterations: no solve was needed.
///
/// `None` if `base` is not such a plan (of this shape), or `horizon` is not longer.
#[must_use]
pub fn extend_with_lqr(
    shape: &QpShape,
    target: &Target,
    base: &Outcome,
    horizon: usize,
) -> Option<Outcome> {
    let (inputs, states) = (base.inputs.as_ref()?, base.states.as_ref()?);
    let (n, m) = (shape.n, shape.m);
    let fits = states.len() == inputs.len() + 1
        && states.iter().all(|x| x.len() == n)
        && inputs.iter().all(|u| u.len() == m)
        && target.x_r.len() == n
        && target.terminal_rhs.len() == shape.terminal_h.len();
    if !fits || !base.terminal_inactive || base.status != Status::Optimal {
        return None;
    }
    if horizon <= inputs.len() {
        return None;
    }
    let mut plan = inputs.clone();
    let mut x = states[inputs.len()].to_vec();
    let mut kx = vec![0.0; m];
    let mut ax = vec![0.0; n];
    let mut bu = vec![0.0; n];
    while plan.len() < horizon {
        let e: Vec<f64> = x.iter().zip(&target.x_r).map(|(x, r)| x - r).collect();
        mat_vec(&shape.k, &e, &mut kx);
        let u: Vec<f64> = (0..m)
            .map(|j| (target.u_r[j] - kx[j]).clamp(shape.u_min[j], shape.u_max[j]))
            .collect();
        mat_vec(&shape.a, &x, &mut ax);
        mat_vec(&shape.b, &u, &mut bu);
        x = ax.iter().zip(&bu).map(|(a, b)| a + b).collect();
        plan.push(&u);
    }
    let x0 = &states[0];
    let mut outcome = plan_outcome(shape, target, x0, plan, 0);
    outcome.message = Some(format!(
        "horizon {} with its inactive terminal constraint, continued by the LQR (no solve needed)",
        inputs.len()
    ));
    Some(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_model::catalog;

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
        assert_eq!(shape.inequality_rows(5), 10);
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
}
