//! The structure-exploiting QP solver of one horizon: a primal-dual interior-point
//! method (Mehrotra predictor-corrector) whose Newton steps are Riccati recursions over
//! the stages, `O(N (n + m)^3)` per iteration and no allocation per solve.
//!
//! # The QP
//!
//! Exactly the QP of [`crate::mpc`] (the same [`QpShape`] and [`Target`]), with the
//! objective halved (the minimizer is the same):
//!
//! ```text
//! minimize    ½ Σ_{k=1}^{N-1} e_k'Q e_k + ½ Σ_{k=0}^{N-1} v_k'R v_k + ½ e_N'P e_N
//! subject to  e_{k+1} = A e_k + B v_k                 k = 0..N-1, e_0 = x_0 - x_r (data)
//!             C_k v_k <= d_k                          k = 0..N-1 (finite input bounds)
//!             S_k e_k <= c_k                          k = 1..N-1 (finite state bounds)
//!             H e_N <= h - G θ                        (every row of the terminal set that
//!                                                      involves e)
//! ```
//!
//! Each row of `C_k` and `S_k` is `±` a unit vector, and the right-hand sides are the
//! bounds shifted by the reference (`u_max - u_r`, `u_r - u_min`, ...). All the rows of
//! the terminal set are used, for every reference: only `h - G θ` changes with the
//! reference, so one solver per (problem, N) serves every reference at the same cost.
//! The terminal rows that only involve `θ` and the bound on `x_0` are checked before any
//! solve ([`crate::mpc::precheck`]).
//!
//! Writing all inequalities as `G z <= g` with slacks `s >= 0` and multipliers
//! `λ >= 0`, the iterates keep the dynamics exactly (the states are rolled out from the
//! inputs), and the costates `ν` follow from the stationarity in `e`:
//!
//! ```text
//! ν_{N-1} = P e_N + H'λ_N,    ν_{k-1} = Q e_k + S_k'λ_k^x + A'ν_k
//! r_k     = R v_k + C_k'λ_k^u + B'ν_k                 (dual residual, per stage)
//! r_p     = G z + s - g                               (primal residual)
//! ```
//!
//! # The Newton step
//!
//! With `W = diag(λ / s)` and a complementarity target `r_c` (`s∘λ` for the affine
//! predictor, `s∘λ + Δs_aff∘Δλ_aff - σμ` for the corrector, `σ = (μ_aff/μ)^3`), the step
//! in `z` minimizes the equality-constrained LQ problem
//!
//! ```text
//! ½ Σ Δe_k'(Q + S_k'W S_k)Δe_k + Δv_k'(R + C_k'W C_k)Δv_k + ½ Δe_N'(P + H'W H)Δe_N
//!   + linear terms (r_k + G't, with t = (λ∘r_p - r_c) / s)
//! subject to Δe_{k+1} = A Δe_k + B Δv_k,  Δe_0 = 0
//! ```
//!
//! whose `W` terms are diagonal on the box rows and `H'WH` on the last stage. The Riccati
//! recursion runs backward,
//!
//! ```text
//! M_k = R̂_k + B'P_{k+1}B,  K_k = -M_k⁻¹ B'P_{k+1}A,  P_k = Q̂_k + A'P_{k+1}A + A'P_{k+1}B K_k
//! κ_k = -M_k⁻¹ (r̂_k + B'p_{k+1}),  p_k = q̂_k + A'p_{k+1} + K_k'(r̂_k + B'p_{k+1})
//! ```
//!
//! from `P_N = P + H'WH`, and the step forward, `Δv_k = K_k Δe_k + κ_k`. The
//! factorization (`K_k` and the Cholesky factor of `M_k`) is shared by predictor and
//! corrector; `P_k` is updated in Joseph form,
//! `P_k = Q̂_k + (A + BK_k)'P_{k+1}(A + BK_k) + K_k'R̂_k K_k` (a sum of positive
//! semidefinite terms, so rounding cannot make it indefinite). Then `Δλ = W G Δz + t`,
//! `Δs = -r_p - G Δz`, and the step is `α = max(0.99, 1 - μ)` of the longest that keeps
//! `s` and `λ` positive (capped at 1).
//!
//! `μ_aff` needs no pass of its own: `(s + αΔs)'(λ + αΔλ) = s'λ + α (s'Δλ + λ'Δs) +
//! α² Δs'Δλ`, whose sums are taken while `Δs` and `Δλ` are formed. The step in `z` keeps
//! the dynamics (`Δe` is the rollout of `Δv`), so `z + αΔz` is again a rollout and
//! `G z` is updated as `G z + α G Δz` instead of recomputed.
//!
//! # Cost per iteration
//!
//! Every inequality row is touched in four fused passes: (1) the update of `s`, `λ` and
//! `G z`, the residual `r_p`, `W`, the predictor's `t` and the sums `s'λ`, `‖r_p‖∞`,
//! followed by the scatters `G'λ` and `G't`; (2) the predictor's `G Δz`, `Δs`, `Δλ`, the
//! step to the boundary and the sums for `μ_aff`; (3) the corrector's `t` and `G't`; (4)
//! as (2) for the corrector. The per-row loop of a pass has no sum in it (so that it
//! vectorizes); the sums of (1), (2) and (4) are taken right after it, over the same rows
//! still in cache, in independent accumulators. A box row is `±` one entry of `z` (an
//! index and a sign, no multiply by `G`); the terminal rows are dense rows of `H` on
//! `e_N`, and `H'WH` is summed from the products `h_i h_j` (`i <= j`) of each row,
//! computed once per solver (they do not depend on the reference). `1/s` and `1/λ`
//! are computed once per iteration (for `W`, the corrector's `t` and the steps), so the
//! step to the boundary takes no division or branch per row: it is
//! `1 / max(-Δs/s, -Δλ/λ)` over the rows, a vectorizable maximum of products. The stage recursions are the
//! costates with the dual residual (and the certificate below), the factorization, and
//! two solves (each a backward and a forward recursion). They run as backward sweeps that
//! do several of them stage by stage, so that their independent dependency chains
//! overlap: while `r_p` is not within tolerance (the iteration cannot stop converged) the
//! dual residual, the factorization and the predictor's backward solve are one sweep;
//! otherwise the dual residual runs first (for the stopping test) and the factorization
//! with the predictor's backward solve after it. Nothing is allocated.
//!
//! # Start
//!
//! The LQR policy `v_k = -K e_k` (the unconstrained optimum, since `P` solves the DARE),
//! clamped to the input bounds, rolled out from `e_0`; `s = max(g - G z, 0.03)`, `λ = 1`.
//! (From `v = 0`, `s >= 1` the ball-and-beam cases near the constraints took 15 % more
//! iterations; with the floor 0.1 instead of 0.03, horizons 6..22 of the `mpc-bench`
//! states near the constraints took 5-10 % more, and 0.02-0.04 are equally good.)
//!
//! A **warm start** ([`RiccatiSolver::solve_warm`], [`WarmStart`]) begins instead from
//! the solution of another horizon of the same QP, from the same state and reference:
//! its inputs on the stages both horizons have (the LQR policy after them), the slacks of
//! that plan floored at 0.03 as above, and its multipliers on the rows both have, floored
//! at 0.01 (the other rows start at 0.01). Multipliers of a converged solve are near 0 on
//! the inactive rows and large on the active ones, so the first Newton step already
//! sees which constraints matter. The inputs alone do not help (from them with `λ = 1`,
//! 6.5 iterations instead of 6.1); with the multipliers, horizons 6..22 of the
//! `mpc-bench` states, each started from the one before, take 3.8 iterations instead of
//! 5.7 (floors 0.001-0.03 are equally good), and from two horizons before 4.0. The
//! engine solves a request's horizons in such chains ([`crate::EngineConfig::warm_chains`]).
//! A start changes the path, not the tests that end the solve: the statuses below are
//! certified the same way.
//!
//! # Statuses
//!
//! - **optimal** when `‖r_p‖∞ <= tol (1 + ‖g‖∞)`, `‖r‖∞ <= tol (1 + scale)` and
//!   `s'λ <= tol_gap`, and the returned plan (inputs clamped to their bounds, states rolled
//!   out by the model from `x_0`) meets every state bound and terminal row to within
//!   [`PLAN_TOL`]` (1 + |rhs|)` ([`plant_model::tolerance`]). A converged solve whose plan fails that check is
//!   `failed`, never `optimal`.
//! - **infeasible** only with a certificate: for `λ ≥ 0` on the state and terminal rows
//!   (the current multipliers, which grow along a Farkas direction when the QP is
//!   infeasible), eliminate the states with the costates `μ_{N-1} = H'λ_N`,
//!   `μ_{k-1} = S_k'λ_k + A'μ_k`; every feasible plan then has
//!   `λ'g >= Σ_k min_{v_k in the input box} (B'μ_k)'v_k + μ_0'A e_0`. When `λ'g` is below
//!   that bound (by more than rounding), no plan is feasible. The input box enters exactly,
//!   so the certificate is rigorous, not a tolerance. The test runs in the backward pass
//!   of the dual residual (the same recursion with `Q`, `P`, `R` and `e` left out) at
//!   the start and after every step shorter than 0.5 while the primal residual is not yet
//!   within tolerance (a long step makes progress towards feasibility; on an infeasible
//!   QP the steps stay short).
//! - **failed** when neither happens within `max_iter` iterations, or a Cholesky pivot is
//!   not positive. The engine hands such horizons to Clarabel
//!   ([`crate::solvers`]); standing alone, this solver never turns them into `optimal`.

// The dense kernels index small row-major matrices by row and column; index loops mirror
// the formulas above.
#![allow(clippy::needless_range_loop)]

use mpc_protocol::{Rows, Status};

use plant_model::tolerance::{PLAN_TOL, allowance};

use crate::mpc::{Outcome, QpShape, Target, plan_outcome, precheck};

/// The infeasibility certificate is tested after a step shorter than this (and at the
/// start): a long step makes progress towards feasibility, and on an infeasible QP the
/// steps stay short.
const CERTIFY_BELOW_STEP: f64 = 0.5;

/// Smallest slack of the starting point.
const START_SLACK: f64 = 0.03;

/// Smallest multiplier of a warm start (and the multiplier of a row the other horizon
/// does not have).
const WARM_MULTIPLIER: f64 = 0.01;

/// Independent accumulators of the reductions over the rows.
const LANES: usize = 4;

/// Smallest value of a slack or multiplier after a step.
const POSITIVE_FLOOR: f64 = 1e-14;

/// Smallest fraction of the step to the boundary of `s >= 0, λ >= 0` that is taken
/// (`1 - μ` once that is larger, so that the last iterations converge quadratically).
const STEP_FRACTION: f64 = 0.99;

/// Settings of the Riccati interior-point solver.
#[derive(Debug, Clone, PartialEq)]
pub struct RiccatiSettings {
    /// Primal and dual residual tolerance (relative, see the module docs).
    pub tol: f64,
    /// Absolute tolerance on the complementarity `s'λ` (in the halved objective's units).
    pub tol_gap: f64,
    /// Largest number of iterations; a solve that needs more is `failed`.
    pub max_iter: u32,
}

impl Default for RiccatiSettings {
    fn default() -> Self {
        Self {
            tol: 1e-9,
            tol_gap: 1e-9,
            max_iter: 50,
        }
    }
}

impl RiccatiSettings {
    /// Checks that the tolerances are positive and finite and `max_iter >= 1`.
    ///
    /// # Errors
    ///
    /// A message naming the offending setting.
    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [("tol", self.tol), ("tol_gap", self.tol_gap)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("riccati setting {name} is {value}, expected > 0"));
            }
        }
        if self.max_iter == 0 {
            return Err("riccati setting max_iter is 0, expected >= 1".to_owned());
        }
        Ok(())
    }
}

/// The Riccati interior-point solver of one horizon of one [`QpShape`]: every buffer is
/// allocated here, so [`RiccatiSolver::solve`] allocates nothing until it builds the
/// returned plan.
#[derive(Debug, Clone)]
pub struct RiccatiSolver {
    n: usize,
    m: usize,
    horizon: usize,
    /// Rows per stage: input bounds, state bounds; terminal rows.
    niu: usize,
    nix: usize,
    nt: usize,
    /// Box rows (input and state bounds, `off_t` of them), then the terminal rows.
    nbox: usize,
    rows: usize,
    settings: RiccatiSettings,
    /// The primal iterate `z = (v, e)`: `v_k` at `k m`, `e_k` at `N m + k n` (`e_0` is
    /// data), and the step `Δz` in the same layout (`Δe_0 = 0`).
    z: Vec<f64>,
    dz: Vec<f64>,
    /// Box row `i` is `sign[i] z[index[i]] <= g[i]`.
    index: Vec<usize>,
    /// The terminal `H` (rows x n) this solver was built for, and per row the products
    /// `h_i h_j` (`i <= j`, row by row) that `H'WH` sums with the weights.
    terminal_h_e: Vec<f64>,
    terminal_hh: Vec<f64>,
    sign: Vec<f64>,
    // Per row: slacks, multipliers, right-hand sides, G z, residual, weights, linear
    // term of the step, G Δz, the step in s and λ and the predictor's step.
    s: Vec<f64>,
    lam: Vec<f64>,
    g: Vec<f64>,
    gz: Vec<f64>,
    rp: Vec<f64>,
    w: Vec<f64>,
    inv_s: Vec<f64>,
    inv_lam: Vec<f64>,
    t: Vec<f64>,
    gdz: Vec<f64>,
    ds: Vec<f64>,
    dlam: Vec<f64>,
    ds_aff: Vec<f64>,
    dlam_aff: Vec<f64>,
    /// `G'λ` and the linear terms of the step (`G't`, plus the dual residual in the `v`
    /// part), in the layout of `z`.
    glam: Vec<f64>,
    lin: Vec<f64>,
    /// Dual residual `r_k` (N m).
    rv: Vec<f64>,
    // Factorization: K_k (m x n row-major) and the Cholesky factor of M_k (m x m).
    gain: Vec<f64>,
    chol: Vec<f64>,
    // Scratch matrices and vectors.
    p_next: Vec<f64>,
    p_cur: Vec<f64>,
    pa: Vec<f64>,
    acl: Vec<f64>,
    pb: Vec<f64>,
    bpa: Vec<f64>,
    vec_n: Vec<f64>,
    vec_n2: Vec<f64>,
    vec_n3: Vec<f64>,
    sol_p: Vec<f64>,
    sol_p2: Vec<f64>,
    vec_m: Vec<f64>,
}

/// The solution of one horizon, kept to start another horizon of the same [`QpShape`]
/// from ([`RiccatiSolver::solve_warm`]): the inputs and the multipliers of every row.
///
/// Empty until a solve leaves an optimal solution in it; a solve that ends otherwise
/// empties it, so a chain of warm starts never starts from a failed or infeasible solve.
#[derive(Debug, Clone, Default)]
pub struct WarmStart {
    /// Horizon of the solution; 0 when empty.
    horizon: usize,
    /// States, inputs and rows per stage of the shape it was solved for: a start whose
    /// sizes differ from the solver's is ignored (one of the same sizes is only
    /// meaningful for the same QP, which is the caller's to ensure; it can cost
    /// iterations, never a wrong status).
    layout: (usize, usize, usize, usize, usize),
    /// Absolute inputs, `N m`.
    inputs: Vec<f64>,
    /// Multipliers in the solver's row order (input rows, state rows, terminal rows).
    lam: Vec<f64>,
}

impl WarmStart {
    /// Whether it holds a solution.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.horizon == 0
    }

    /// Forgets the solution.
    pub fn clear(&mut self) {
        self.horizon = 0;
    }
}

/// What a backward sweep over the stages does ([`RiccatiSolver::sweep`]).
#[derive(Debug, Clone, Copy)]
struct Sweep {
    dual: bool,
    certify: bool,
    factor: bool,
    solve: bool,
}

impl Sweep {
    /// The backward half of a step with the current factorization.
    const SOLVE: Self = Self {
        dual: false,
        certify: false,
        factor: false,
        solve: true,
    };
}

/// What one pass over the rows (update, residual, weights, linear terms) sums up.
#[derive(Debug, Clone, Copy)]
struct RowSums {
    /// `‖r_p‖∞`.
    rp_inf: f64,
    /// `s'λ`.
    gap: f64,
}

/// What a pass over the rows that completes a step (`Δλ`, `Δs`) sums up.
#[derive(Debug, Clone, Copy)]
struct StepSums {
    /// Longest step up to the cap that keeps `s` and `λ` non-negative.
    max_step: f64,
    /// `Σ s Δλ + λ Δs` and `Σ Δs Δλ`, for `μ` after a step of any length (finite unless
    /// the step is not: `s, λ > 0`).
    cross: f64,
    square: f64,
}

/// What the backward pass of the dual residual returns.
#[derive(Debug, Clone, Copy)]
struct DualSums {
    /// `‖r‖∞` and the scale of its terms (for the relative tolerance).
    rv_inf: f64,
    scale: f64,
    /// Whether the multipliers certify infeasibility (computed only when asked).
    certified: bool,
}

impl RiccatiSolver {
    /// A solver for `horizon >= 1` stages of `shape`.
    ///
    /// # Errors
    ///
    /// A message for `horizon == 0` or invalid settings.
    pub fn new(
        shape: &QpShape,
        horizon: usize,
        settings: &RiccatiSettings,
    ) -> Result<Self, String> {
        if horizon == 0 {
            return Err("horizon must be at least 1".to_owned());
        }
        settings.validate()?;
        let (n, m) = (shape.n, shape.m);
        let niu = shape.input_rows.len();
        let nix = shape.state_rows.len();
        let nt = shape.terminal_h.len();
        let nbox = horizon * niu + (horizon - 1) * nix;
        let rows = nbox + nt;
        let mut index = Vec::with_capacity(nbox);
        let mut sign = Vec::with_capacity(nbox);
        for k in 0..horizon {
            for row in &shape.input_rows {
                index.push(k * m + row.index);
                sign.push(if row.upper { 1.0 } else { -1.0 });
            }
        }
        for k in 1..horizon {
            for row in &shape.state_rows {
                index.push(horizon * m + k * n + row.index);
                sign.push(if row.upper { 1.0 } else { -1.0 });
            }
        }
        let mut terminal_hh = Vec::with_capacity(nt * n * (n + 1) / 2);
        for h in shape.terminal_h_e.chunks_exact(n) {
            for i in 0..n {
                for j in i..n {
                    terminal_hh.push(h[i] * h[j]);
                }
            }
        }
        let z = |len: usize| vec![0.0; len];
        let vars = horizon * m + (horizon + 1) * n;
        Ok(Self {
            n,
            m,
            horizon,
            niu,
            nix,
            nt,
            nbox,
            rows,
            settings: settings.clone(),
            z: z(vars),
            dz: z(vars),
            index,
            sign,
            terminal_h_e: shape.terminal_h_e.clone(),
            terminal_hh,
            s: z(rows),
            lam: z(rows),
            g: z(rows),
            gz: z(rows),
            rp: z(rows),
            w: z(rows),
            inv_s: z(rows),
            inv_lam: z(rows),
            t: z(rows),
            gdz: z(rows),
            ds: z(rows),
            dlam: z(rows),
            ds_aff: z(rows),
            dlam_aff: z(rows),
            glam: z(vars),
            lin: z(vars),
            rv: z(horizon * m),
            gain: z(horizon * m * n),
            chol: z(horizon * m * m),
            p_next: z(n * n),
            p_cur: z(n * n),
            pa: z(n * n),
            acl: z(n * n),
            pb: z(n * m),
            bpa: z(m * n),
            vec_n: z(n),
            vec_n2: z(n),
            vec_n3: z(n),
            sol_p: z(n),
            sol_p2: z(n),
            vec_m: z(m),
        })
    }

    /// The horizon `N` of this solver.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    fn off_u(&self, k: usize) -> usize {
        k * self.niu
    }

    fn off_x(&self, k: usize) -> usize {
        self.horizon * self.niu + (k - 1) * self.nix
    }

    fn off_t(&self) -> usize {
        self.nbox
    }

    /// Solves the MPC from the absolute state `x0` towards `target` (both of `shape`, the
    /// one this solver was built for). A state or target that does not fit is a `failed`
    /// outcome, as is a solve that neither converges nor proves infeasibility within
    /// `max_iter` iterations.
    pub fn solve(&mut self, shape: &QpShape, x0: &[f64], target: &Target) -> Outcome {
        self.solve_from(shape, x0, target, None)
    }

    /// As [`Self::solve`], starting from the solution in `warm` when it holds one (of
    /// any horizon of the same shape, from the same `x0` and `target`), and leaving this
    /// solve's solution in it when it is optimal (else emptying it).
    ///
    /// The start takes the other horizon's inputs for the stages both have (the LQR
    /// policy after them, as in a cold start) and its multipliers for the rows both have,
    /// floored at `0.01` (the rows only this horizon has start at `0.01`); the slacks are
    /// those of the plan, floored as in a cold start. On the `mpc-bench` states, horizons
    /// 6..22 each started from the one before take a third fewer iterations than cold
    /// starts. The statuses are certified exactly as after a cold start: a start changes
    /// the path to the solution, not the tests that end the solve.
    pub fn solve_warm(
        &mut self,
        shape: &QpShape,
        x0: &[f64],
        target: &Target,
        warm: &mut WarmStart,
    ) -> Outcome {
        let layout = (self.n, self.m, self.niu, self.nix, self.nt);
        let start = (!warm.is_empty() && warm.layout == layout).then_some(&*warm);
        let outcome = self.solve_from(shape, x0, target, start);
        if outcome.status == Status::Optimal && outcome.inputs.is_some() {
            warm.horizon = self.horizon;
            warm.layout = layout;
            warm.inputs.clear();
            for k in 0..self.horizon {
                for j in 0..self.m {
                    warm.inputs.push(self.z[k * self.m + j] + target.u_r[j]);
                }
            }
            warm.lam.clear();
            warm.lam.extend_from_slice(&self.lam[..self.rows]);
        } else {
            warm.clear();
        }
        outcome
    }

    fn solve_from(
        &mut self,
        shape: &QpShape,
        x0: &[f64],
        target: &Target,
        warm: Option<&WarmStart>,
    ) -> Outcome {
        let (n, m) = (self.n, self.m);
        let fits = shape.n == n
            && shape.m == m
            && x0.len() == n
            && shape.input_rows.len() == self.niu
            && shape.state_rows.len() == self.nix
            && shape.terminal_h.len() == self.nt
            && shape.terminal_h_e == self.terminal_h_e
            && target.x_r.len() == n
            && target.u_r.len() == m
            && target.input_rhs.len() == self.niu
            && target.state_rhs.len() == self.nix
            && target.terminal_rhs.len() == self.nt;
        if !fits {
            return Outcome::without_plan(
                Status::Failed,
                0,
                Some("state, target and solver do not belong to the same QP".to_owned()),
            );
        }
        if let Some(outcome) = precheck(shape, x0, target) {
            return outcome;
        }
        // The common small sizes get kernels with the dimensions known at compile time
        // (unrolled loops); any other size runs the same code with runtime dimensions.
        match (n, m) {
            (1, 1) => self.run(Fixed::<1, 1>, shape, x0, target, warm),
            (2, 1) => self.run(Fixed::<2, 1>, shape, x0, target, warm),
            (3, 1) => self.run(Fixed::<3, 1>, shape, x0, target, warm),
            (4, 1) => self.run(Fixed::<4, 1>, shape, x0, target, warm),
            (2, 2) => self.run(Fixed::<2, 2>, shape, x0, target, warm),
            (4, 2) => self.run(Fixed::<4, 2>, shape, x0, target, warm),
            _ => self.run(Dynamic { n, m }, shape, x0, target, warm),
        }
    }

    fn run<D: Dims>(
        &mut self,
        d: D,
        shape: &QpShape,
        x0: &[f64],
        target: &Target,
        warm: Option<&WarmStart>,
    ) -> Outcome {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        // Data: e_0 and the right-hand sides.
        for k in 0..horizon {
            let o = self.off_u(k);
            self.g[o..o + self.niu].copy_from_slice(&target.input_rhs);
        }
        for k in 1..horizon {
            let o = self.off_x(k);
            self.g[o..o + self.nix].copy_from_slice(&target.state_rhs);
        }
        let o = self.off_t();
        self.g[o..o + self.nt].copy_from_slice(&target.terminal_rhs);
        let g_inf = inf_norm(&self.g);

        // Start (see the module docs).
        self.z.fill(0.0);
        for i in 0..n {
            self.z[horizon * m + i] = x0[i] - target.x_r[i];
        }
        // The warm start's inputs for the stages it has, then the LQR policy
        // v_k = -K e_k (the unconstrained optimum: P solves the DARE), clamped to the
        // input bounds, and its rollout.
        let warm_inputs = warm.map_or(&[][..], |w| &w.inputs[..]);
        for k in 0..horizon {
            let (v, e) = self.z.split_at_mut(horizon * m);
            for j in 0..m {
                let mut u = 0.0;
                for i in 0..n {
                    u -= shape.k[j * n + i] * e[k * n + i];
                }
                if let Some(&w) = warm_inputs.get(k * m + j) {
                    u = w - target.u_r[j];
                }
                let lo = shape.u_min[j] - target.u_r[j];
                let hi = shape.u_max[j] - target.u_r[j];
                v[k * m + j] = u.max(lo).min(hi);
            }
            for i in 0..n {
                let mut acc = 0.0;
                for l in 0..n {
                    acc += shape.a[i * n + l] * e[k * n + l];
                }
                for l in 0..m {
                    acc += shape.b[i * m + l] * v[k * m + l];
                }
                e[(k + 1) * n + i] = acc;
            }
        }
        {
            let Self {
                z, gz, index, sign, ..
            } = &mut *self;
            gather(d, shape, horizon, index, sign, z, gz);
        }
        for i in 0..self.rows {
            self.s[i] = (self.g[i] - self.gz[i]).max(START_SLACK);
        }
        match warm {
            None => self.lam.fill(1.0),
            Some(warm) => self.warm_multipliers(warm),
        }
        self.ds.fill(0.0);
        self.dlam.fill(0.0);
        self.gdz.fill(0.0);

        let settings = self.settings.clone();
        let rows = self.rows as f64;
        let mut alpha = 0.0;
        for iteration in 0..=settings.max_iter {
            // The last step's s, λ and G z, then r_p, W, the predictor's t and G'λ, G't.
            let sums = self.residual_rows(d, shape, alpha);
            let primal_done = sums.rp_inf <= settings.tol * (1.0 + g_inf);
            let certify = self.rows > 0 && !primal_done && alpha < CERTIFY_BELOW_STEP;
            // An iteration whose primal residual is not within tolerance cannot stop
            // converged, so its dual residual, factorization and the predictor's backward
            // solve run as one sweep (their recursions overlap); otherwise the dual
            // residual comes first and the rest only if the solve goes on.
            let fused = !primal_done && iteration < settings.max_iter;
            let sweep = Sweep {
                dual: true,
                certify,
                factor: fused,
                solve: fused,
            };
            let (dual, mut factored) = self.sweep(d, shape, target, sweep);
            if !(sums.gap.is_finite() && dual.scale.is_finite()) {
                return Outcome::without_plan(
                    Status::Failed,
                    iteration,
                    Some("the Riccati solver produced non-finite iterates".to_owned()),
                );
            }
            if primal_done
                && dual.rv_inf <= settings.tol * (1.0 + dual.scale)
                && sums.gap <= settings.tol_gap
            {
                return self.finish(shape, x0, target, iteration);
            }
            if dual.certified {
                return Outcome::without_plan(
                    Status::Infeasible,
                    iteration,
                    Some(
                        "no plan meets the constraints (certified by the Riccati solver)"
                            .to_owned(),
                    ),
                );
            }
            if iteration == settings.max_iter {
                break;
            }
            let mu = if self.rows > 0 { sums.gap / rows } else { 0.0 };
            if !fused {
                let sweep = Sweep {
                    factor: true,
                    ..Sweep::SOLVE
                };
                factored = self.sweep(d, shape, target, sweep).1;
            }
            if !factored {
                return Outcome::without_plan(
                    Status::Failed,
                    iteration + 1,
                    Some("the Riccati recursion lost positive definiteness".to_owned()),
                );
            }
            // Predictor (affine scaling, r_c = s∘λ).
            self.forward(d, shape);
            let affine = self.step_rows(d, shape, true, 1.0);
            let mut step = affine;
            let fraction = STEP_FRACTION.max(1.0 - mu);
            if self.rows > 0 {
                let alpha_aff = affine.max_step;
                let mut sigma = 0.0;
                if mu > 0.0 {
                    let mu_aff = (sums.gap
                        + alpha_aff * affine.cross
                        + alpha_aff * alpha_aff * affine.square)
                        .max(0.0)
                        / rows;
                    sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);
                }
                // Corrector: r_c = s∘λ + Δs_aff∘Δλ_aff - σμ.
                self.corrector_rows(d, shape, sigma * mu);
                self.sweep(d, shape, target, Sweep::SOLVE);
                self.forward(d, shape);
                step = self.step_rows(d, shape, false, 1.0 / fraction);
            }
            alpha = if self.rows == 0 {
                1.0
            } else {
                (fraction * step.max_step).min(1.0)
            };
            let mut magnitude = step.cross;
            for (z, dz) in self.z.iter_mut().zip(&self.dz) {
                *z += alpha * dz;
                magnitude += dz.abs();
            }
            if !magnitude.is_finite() {
                return Outcome::without_plan(
                    Status::Failed,
                    iteration + 1,
                    Some("the Riccati solver produced non-finite iterates".to_owned()),
                );
            }
        }
        Outcome::without_plan(
            Status::Failed,
            settings.max_iter,
            Some(format!(
                "the Riccati solver did not converge within {} iterations",
                settings.max_iter
            )),
        )
    }

    /// The starting multipliers from `warm` (a solution of the same shape, see
    /// [`Self::solve_warm`]): the rows both horizons have keep theirs, floored at
    /// [`WARM_MULTIPLIER`]; the other rows start at it.
    fn warm_multipliers(&mut self, warm: &WarmStart) {
        let (niu, nix, nt) = (self.niu, self.nix, self.nt);
        let (h, hw) = (self.horizon, warm.horizon);
        let floor = |l: f64| l.max(WARM_MULTIPLIER);
        self.lam.fill(WARM_MULTIPLIER);
        let lam = &mut self.lam[..self.rows];
        let from = &warm.lam;
        let common = h.min(hw);
        // Input rows of stages 0..common.
        for i in 0..common * niu {
            lam[i] = floor(from[i]);
        }
        // State rows of stages 1..common.
        for k in 1..common {
            for r in 0..nix {
                lam[h * niu + (k - 1) * nix + r] = floor(from[hw * niu + (k - 1) * nix + r]);
            }
        }
        // Terminal rows.
        let (to_t, from_t) = (h * niu + (h - 1) * nix, hw * niu + (hw - 1) * nix);
        for r in 0..nt {
            lam[to_t + r] = floor(from[from_t + r]);
        }
    }

    /// The optimal outcome of the converged iterate, if its plan meets the constraints.
    fn finish(&self, shape: &QpShape, x0: &[f64], target: &Target, iterations: u32) -> Outcome {
        let (m, horizon) = (self.m, self.horizon);
        let inputs = (0..horizon)
            .flat_map(|k| {
                (0..m).map(move |j| {
                    (target.u_r[j] + self.z[k * m + j]).clamp(shape.u_min[j], shape.u_max[j])
                })
            })
            .collect();
        let inputs = Rows::from_row_major(inputs, m);
        let outcome = plan_outcome(shape, target, x0, inputs, iterations);
        let Some(states) = &outcome.states else {
            return outcome;
        };
        if let Some(violation) = plan_violation(shape, target, states) {
            return Outcome::without_plan(
                Status::Failed,
                iterations,
                Some(format!(
                    "the converged plan violates {violation}; not reported as optimal"
                )),
            );
        }
        outcome
    }

    /// One pass over the rows: the step of length `alpha` in `s`, `λ` and `G z` (from
    /// the last `Δs`, `Δλ`, `G Δz`; `s` and `λ` floored, so that the weights stay finite
    /// when a step lands on the boundary), then `r_p = G z + s - g`, `W = λ/s`, the
    /// predictor's `t = W r_p - λ`; then the scatters `G'λ` into `glam` and `G't` into
    /// `lin`.
    fn residual_rows<D: Dims>(&mut self, d: D, shape: &QpShape, alpha: f64) -> RowSums {
        let n = d.n();
        let (nbox, horizon, m, rows) = (self.nbox, self.horizon, self.m, self.rows);
        let e_n = horizon * m + horizon * n;
        let Self {
            s,
            lam,
            g,
            gz,
            rp,
            w,
            inv_s,
            inv_lam,
            t,
            gdz,
            ds,
            dlam,
            glam,
            lin,
            index,
            sign,
            ..
        } = &mut *self;
        let (s, lam, g, gz, rp, w, inv_s, inv_lam, t) = (
            &mut s[..rows],
            &mut lam[..rows],
            &g[..rows],
            &mut gz[..rows],
            &mut rp[..rows],
            &mut w[..rows],
            &mut inv_s[..rows],
            &mut inv_lam[..rows],
            &mut t[..rows],
        );
        let (gdz, ds, dlam) = (&gdz[..rows], &ds[..rows], &dlam[..rows]);
        // The rows are independent (no sum in this loop, so it can be vectorized); the
        // sums follow in a pass of their own.
        for i in 0..rows {
            let si = (s[i] + alpha * ds[i]).max(POSITIVE_FLOOR);
            let li = (lam[i] + alpha * dlam[i]).max(POSITIVE_FLOOR);
            let gzi = gz[i] + alpha * gdz[i];
            let r = gzi + si - g[i];
            let inv = 1.0 / si;
            let wi = li * inv;
            inv_s[i] = inv;
            inv_lam[i] = 1.0 / li;
            s[i] = si;
            lam[i] = li;
            gz[i] = gzi;
            rp[i] = r;
            w[i] = wi;
            t[i] = wi * r - li;
        }
        let (gap, rp_inf) = dot_and_inf_norm(s, lam, rp);
        glam.fill(0.0);
        lin.fill(0.0);
        for i in 0..nbox.min(index.len()).min(sign.len()) {
            let (j, sg) = (index[i], sign[i]);
            glam[j] += sg * lam[i];
            lin[j] += sg * t[i];
        }
        let (gl_n, lin_n) = (&mut glam[e_n..e_n + n], &mut lin[e_n..e_n + n]);
        for (h, (&li, &ti)) in shape
            .terminal_h_e
            .chunks_exact(n)
            .zip(lam[nbox..].iter().zip(&t[nbox..]))
        {
            for j in 0..n {
                gl_n[j] += h[j] * li;
                lin_n[j] += h[j] * ti;
            }
        }
        RowSums { rp_inf, gap }
    }

    /// The corrector's linear terms: `t = (λ∘r_p - r_c)/s` with
    /// `r_c = s∘λ + Δs_aff∘Δλ_aff - σμ` (`target_mu = σμ`), scattered as `G't` into `lin`
    /// with the dual residual added to its `v` part.
    fn corrector_rows<D: Dims>(&mut self, d: D, shape: &QpShape, target_mu: f64) {
        let n = d.n();
        let (nbox, horizon, m, rows) = (self.nbox, self.horizon, self.m, self.rows);
        let e_n = horizon * m + horizon * n;
        let Self {
            s,
            lam,
            inv_s,
            rp,
            t,
            ds_aff,
            dlam_aff,
            lin,
            rv,
            index,
            sign,
            ..
        } = &mut *self;
        let (s, lam, inv_s, rp, t, ds_aff, dlam_aff) = (
            &s[..rows],
            &lam[..rows],
            &inv_s[..rows],
            &rp[..rows],
            &mut t[..rows],
            &ds_aff[..rows],
            &dlam_aff[..rows],
        );
        for i in 0..rows {
            let (si, li) = (s[i], lam[i]);
            let rc = si * li + ds_aff[i] * dlam_aff[i] - target_mu;
            t[i] = (li * rp[i] - rc) * inv_s[i];
        }
        lin.fill(0.0);
        lin[..horizon * m].copy_from_slice(rv);
        for i in 0..nbox.min(index.len()).min(sign.len()) {
            lin[index[i]] += sign[i] * t[i];
        }
        let lin_n = &mut lin[e_n..e_n + n];
        for (h, &ti) in shape.terminal_h_e.chunks_exact(n).zip(&t[nbox..]) {
            for j in 0..n {
                lin_n[j] += h[j] * ti;
            }
        }
    }

    /// `Δλ = W G Δz + t` and `Δs = -r_p - G Δz` for the step in `dz` (into
    /// `ds_aff`/`dlam_aff` for the predictor, else into `ds`/`dlam`), with `G Δz` in
    /// `gdz` (kept for the update), the longest step up to `cap` and the sums for `μ`.
    ///
    /// The longest step takes no division or branch per row ([`step_sums`]).
    fn step_rows<D: Dims>(&mut self, d: D, shape: &QpShape, predictor: bool, cap: f64) -> StepSums {
        let (horizon, rows) = (self.horizon, self.rows);
        let Self {
            s,
            lam,
            inv_s,
            inv_lam,
            rp,
            w,
            t,
            dz,
            gdz,
            ds,
            dlam,
            ds_aff,
            dlam_aff,
            index,
            sign,
            ..
        } = &mut *self;
        gather(d, shape, horizon, index, sign, dz, gdz);
        let (ds, dlam) = if predictor {
            (ds_aff, dlam_aff)
        } else {
            (ds, dlam)
        };
        let (s, lam, inv_s, inv_lam, rp, w, t, gdz, ds, dlam) = (
            &s[..rows],
            &lam[..rows],
            &inv_s[..rows],
            &inv_lam[..rows],
            &rp[..rows],
            &w[..rows],
            &t[..rows],
            &gdz[..rows],
            &mut ds[..rows],
            &mut dlam[..rows],
        );
        // The rows are independent (vectorizable), then the step and the sums.
        for i in 0..rows {
            let gd = gdz[i];
            dlam[i] = w[i] * gd + t[i];
            ds[i] = -rp[i] - gd;
        }
        step_sums([s, lam, ds, dlam, inv_s, inv_lam], cap)
    }

    /// One backward sweep over the stages doing any of (in this order at each stage, so
    /// that the independent recursions overlap when they run together):
    ///
    /// - `dual`: the costates and the dual residual `r_k` (into `rv`, and added to the
    ///   `v` part of `lin`), and when `certify`, the Farkas test of the module docs on `λ`
    ///   (the same recursion with `Q`, `P`, `R` and `e` left out);
    /// - `factor`: the Riccati factorization with the barrier weights `w` (`K_k` and the
    ///   Cholesky factor of `M_k`);
    /// - `solve`: the backward half of the step for the linear terms in `lin`,
    ///   `κ_k = -M_k⁻¹ (r̂_k + B'p_{k+1})`, `p_k = q̂_k + A'p_{k+1} + K_k'(r̂_k + B'p_{k+1})`
    ///   from `p_N = q̂_N` (`κ_k` into the `v` part of `dz`, completed by
    ///   [`Self::forward`]).
    ///
    /// Returns the dual sums (zero unless `dual`) and `false` if a pivot is not positive
    /// (the factorization and the solve stop there; the dual recursion runs to the end).
    fn sweep<D: Dims>(
        &mut self,
        d: D,
        shape: &QpShape,
        target: &Target,
        sweep: Sweep,
    ) -> (DualSums, bool) {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        let (nbox, niu, nix) = (self.nbox, self.niu, self.nix);
        let first_state_row = horizon * niu;
        let Sweep {
            dual,
            certify,
            mut factor,
            solve,
        } = sweep;
        let certify = dual && certify;
        // Local slices, so that the compiler sees they do not alias.
        let Self {
            vec_n,
            vec_n2,
            vec_n3,
            sol_p,
            sol_p2,
            vec_m,
            z,
            dz,
            glam,
            lin,
            rv,
            lam,
            g,
            p_next,
            p_cur,
            pa,
            pb,
            bpa,
            acl,
            chol,
            gain,
            w,
            terminal_hh,
            ..
        } = &mut *self;
        let (a, b, q, r) = (
            &shape.a[..n * n],
            &shape.b[..n * m],
            &shape.q[..n * n],
            &shape.r[..m * m],
        );
        let (pa, pb, bpa, acl) = (
            &mut pa[..n * n],
            &mut pb[..n * m],
            &mut bpa[..m * n],
            &mut acl[..n * n],
        );
        let (v, e) = z.split_at(horizon * m);
        let (glam_v, glam_e) = glam.split_at(horizon * m);
        let (lin_u, lin_x) = lin.split_at_mut(horizon * m);
        let du = &mut dz[..horizon * m];
        let (nu, nu2, mu) = (&mut vec_n[..n], &mut vec_n2[..n], &mut vec_n3[..n]);
        let (sp, sp2, wm) = (&mut sol_p[..n], &mut sol_p2[..n], &mut vec_m[..m]);
        let mut ok = true;
        let mut scale = 0.0f64;
        let mut rv_inf = 0.0f64;
        let (mut lam_g, mut magnitude, mut lam_max) = (0.0, 0.0, 0.0f64);
        if dual {
            // ν_{N-1} = P e_N + H'λ_N, μ_{N-1} = H'λ_N.
            let p = &shape.p[..n * n];
            let e_n = &e[horizon * n..(horizon + 1) * n];
            let gl_n = &glam_e[horizon * n..(horizon + 1) * n];
            for i in 0..n {
                let mut acc = gl_n[i];
                for j in 0..n {
                    acc += p[i * n + j] * e_n[j];
                }
                nu[i] = acc;
                mu[i] = gl_n[i];
            }
            // λ'g over the state and terminal rows, the magnitude of its terms and the
            // largest of those λ.
            if certify {
                for (&l, &gi) in lam[first_state_row..].iter().zip(&g[first_state_row..]) {
                    lam_g += l * gi;
                    magnitude += (l * gi).abs();
                    lam_max = lam_max.max(l);
                }
            }
        }
        let lam_floor = lam_max.max(f64::MIN_POSITIVE);
        let mut bound = 0.0;
        let mut bounded = true;
        if factor {
            // P_N = P + H'WH: the upper triangle summed from the products h_i h_j of
            // each row (in p_cur, which the first stage overwrites), then added and
            // mirrored.
            let nup = n * (n + 1) / 2;
            let acc = &mut p_cur[..nup];
            acc.fill(0.0);
            for (hh, &wr) in terminal_hh.chunks_exact(nup).zip(&w[nbox..]) {
                for (a, &h) in acc.iter_mut().zip(hh) {
                    *a += wr * h;
                }
            }
            let pn = &mut p_next[..n * n];
            let p = &shape.p[..n * n];
            let mut u = 0;
            for i in 0..n {
                for j in i..n {
                    let v = p[i * n + j] + acc[u];
                    pn[i * n + j] = v;
                    pn[j * n + i] = v;
                    u += 1;
                }
            }
        }
        if solve {
            sp.copy_from_slice(&lin_x[horizon * n..(horizon + 1) * n]);
        }
        for k in (0..horizon).rev() {
            if dual {
                // r_k = R v_k + C_k'λ + B'ν_k.
                let vk = &v[k * m..(k + 1) * m];
                for c in 0..m {
                    let mut rvc = 0.0;
                    for j in 0..m {
                        rvc += r[c * m + j] * vk[j];
                    }
                    let mut btn = 0.0;
                    for i in 0..n {
                        btn += b[i * m + c] * nu[i];
                    }
                    scale = scale.max(rvc.abs()).max(btn.abs());
                    let res = rvc + btn + glam_v[k * m + c];
                    rv_inf = rv_inf.max(res.abs());
                    rv[k * m + c] = res;
                    lin_u[k * m + c] += res;
                }
                if certify {
                    for c in 0..m {
                        let mut rho = 0.0;
                        for i in 0..n {
                            rho += b[i * m + c] * mu[i];
                        }
                        if rho.abs() <= 1e-14 * lam_floor {
                            continue;
                        }
                        let at = if rho > 0.0 {
                            shape.u_min[c] - target.u_r[c]
                        } else {
                            shape.u_max[c] - target.u_r[c]
                        };
                        if !at.is_finite() {
                            bounded = false;
                        }
                        bound += rho * at;
                        magnitude += (rho * at).abs();
                    }
                }
                if k >= 1 {
                    // ν_{k-1} = Q e_k + S_k'λ + A'ν_k, μ_{k-1} = S_k'λ + A'μ_k.
                    let ek = &e[k * n..(k + 1) * n];
                    let glk = &glam_e[k * n..(k + 1) * n];
                    for i in 0..n {
                        let mut acc = glk[i];
                        for j in 0..n {
                            acc += q[i * n + j] * ek[j] + a[j * n + i] * nu[j];
                        }
                        nu2[i] = acc;
                    }
                    nu.copy_from_slice(nu2);
                    if certify {
                        for i in 0..n {
                            let mut acc = glk[i];
                            for j in 0..n {
                                acc += a[j * n + i] * mu[j];
                            }
                            nu2[i] = acc;
                        }
                        mu.copy_from_slice(nu2);
                    }
                }
            }
            if factor {
                let pn = &p_next[..n * n];
                // PB = P B (n x m), PA = P A (n x n).
                for i in 0..n {
                    for j in 0..m {
                        let mut acc = 0.0;
                        for l in 0..n {
                            acc += pn[i * n + l] * b[l * m + j];
                        }
                        pb[i * m + j] = acc;
                    }
                    for j in 0..n {
                        let mut acc = 0.0;
                        for l in 0..n {
                            acc += pn[i * n + l] * a[l * n + j];
                        }
                        pa[i * n + j] = acc;
                    }
                }
                // M = R + C'WC + B'PB into the Cholesky slot, B'PA = (PB)'A.
                let ck = &mut chol[k * m * m..(k + 1) * m * m];
                for i in 0..m {
                    for j in 0..m {
                        let mut acc = r[i * m + j];
                        for l in 0..n {
                            acc += b[l * m + i] * pb[l * m + j];
                        }
                        ck[i * m + j] = acc;
                    }
                    for j in 0..n {
                        let mut acc = 0.0;
                        for l in 0..n {
                            acc += pb[l * m + i] * a[l * n + j];
                        }
                        bpa[i * n + j] = acc;
                    }
                }
                let wu = &w[k * niu..(k + 1) * niu];
                for (row, &wi) in shape.input_rows.iter().zip(wu) {
                    ck[row.index * m + row.index] += wi;
                }
                if cholesky(ck, m) {
                    // K = -M⁻¹ B'PA, all columns at once.
                    let gk = &mut gain[k * m * n..(k + 1) * m * n];
                    for (g, x) in gk.iter_mut().zip(bpa.iter()) {
                        *g = -x;
                    }
                    cholesky_solve_rows(ck, m, n, gk);
                } else {
                    ok = false;
                    factor = false;
                }
            }
            if factor && k >= 1 {
                let gk = &gain[k * m * n..(k + 1) * m * n];
                let wu = &w[k * niu..(k + 1) * niu];
                // P_k = Q + S'WS + (A + BK)'P(A + BK) + K'R̂K (Joseph form: a sum of
                // positive semidefinite terms, so rounding cannot make it indefinite),
                // with P(A + BK) = PA + PB K.
                for i in 0..n {
                    for j in 0..n {
                        let (mut acc, mut pacc) = (a[i * n + j], pa[i * n + j]);
                        for l in 0..m {
                            acc += b[i * m + l] * gk[l * n + j];
                            pacc += pb[i * m + l] * gk[l * n + j];
                        }
                        acl[i * n + j] = acc;
                        pa[i * n + j] = pacc;
                    }
                }
                // bpa := R̂ K.
                for i in 0..m {
                    for j in 0..n {
                        let mut acc = 0.0;
                        for l in 0..m {
                            acc += r[i * m + l] * gk[l * n + j];
                        }
                        bpa[i * n + j] = acc;
                    }
                }
                for (row, &wi) in shape.input_rows.iter().zip(wu) {
                    for j in 0..n {
                        bpa[row.index * n + j] += wi * gk[row.index * n + j];
                    }
                }
                let pc = &mut p_cur[..n * n];
                for i in 0..n {
                    for j in i..n {
                        let mut acc = q[i * n + j];
                        for l in 0..n {
                            acc += acl[l * n + i] * pa[l * n + j];
                        }
                        for l in 0..m {
                            acc += gk[l * n + i] * bpa[l * n + j];
                        }
                        pc[i * n + j] = acc;
                        pc[j * n + i] = acc;
                    }
                }
                let ws = &w[first_state_row + (k - 1) * nix..first_state_row + k * nix];
                for (row, &wi) in shape.state_rows.iter().zip(ws) {
                    pc[row.index * n + row.index] += wi;
                }
                std::mem::swap(p_next, p_cur);
            }
            if solve && ok {
                let lu = &lin_u[k * m..(k + 1) * m];
                for i in 0..m {
                    let mut acc = lu[i];
                    for l in 0..n {
                        acc += b[l * m + i] * sp[l];
                    }
                    wm[i] = acc;
                }
                if k >= 1 {
                    let gk = &gain[k * m * n..(k + 1) * m * n];
                    let lx = &lin_x[k * n..(k + 1) * n];
                    for i in 0..n {
                        let mut acc = lx[i];
                        for l in 0..n {
                            acc += a[l * n + i] * sp[l];
                        }
                        for l in 0..m {
                            acc += gk[l * n + i] * wm[l];
                        }
                        sp2[i] = acc;
                    }
                    sp.copy_from_slice(sp2);
                }
                cholesky_solve(&chol[k * m * m..(k + 1) * m * m], m, wm);
                let duk = &mut du[k * m..(k + 1) * m];
                for i in 0..m {
                    duk[i] = -wm[i];
                }
            }
        }
        let mut certified = false;
        if certify && bounded {
            // + μ_0'A e_0.
            let e0 = &e[..n];
            for i in 0..n {
                let mut ae = 0.0;
                for j in 0..n {
                    ae += a[i * n + j] * e0[j];
                }
                bound += mu[i] * ae;
                magnitude += (mu[i] * ae).abs();
            }
            certified = lam_g < bound - 1e-9 * magnitude - f64::MIN_POSITIVE;
        }
        let sums = DualSums {
            rv_inf,
            scale,
            certified,
        };
        (sums, ok)
    }

    /// The forward half of the step (after a [`Self::sweep`] with `solve`):
    /// `Δv_k = K_k Δe_k + κ_k`, `Δe_{k+1} = A Δe_k + B Δv_k` from `Δe_0 = 0`.
    fn forward<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        let Self { dz, gain, .. } = &mut *self;
        let (a, b) = (&shape.a[..n * n], &shape.b[..n * m]);
        let (du, dx) = dz.split_at_mut(horizon * m);
        dx[..n].fill(0.0);
        for k in 0..horizon {
            let gk = &gain[k * m * n..(k + 1) * m * n];
            let (head, tail) = dx.split_at_mut((k + 1) * n);
            let dxk = &head[k * n..];
            let duk = &mut du[k * m..(k + 1) * m];
            for i in 0..m {
                let mut acc = duk[i];
                for l in 0..n {
                    acc += gk[i * n + l] * dxk[l];
                }
                duk[i] = acc;
            }
            let next = &mut tail[..n];
            for i in 0..n {
                let mut acc = 0.0;
                for l in 0..n {
                    acc += a[i * n + l] * dxk[l];
                }
                for l in 0..m {
                    acc += b[i * m + l] * duk[l];
                }
                next[i] = acc;
            }
        }
    }
}

/// The first state bound (k = 1..N-1) or terminal row that `states` violates by more
/// than [`PLAN_TOL`]` (1 + |rhs|)`, named for the message.
fn plan_violation(shape: &QpShape, target: &Target, states: &Rows) -> Option<String> {
    let n = shape.n;
    let horizon = states.len().checked_sub(1)?;
    let tol = |rhs: f64| allowance(PLAN_TOL, rhs);
    for (k, x) in states.iter().enumerate().take(horizon).skip(1) {
        for i in 0..n {
            let (lo, hi) = (shape.x_min[i], shape.x_max[i]);
            if x[i] > hi + tol(hi) || x[i] < lo - tol(lo) {
                return Some(format!("the bound of state {i} at step {k}"));
            }
        }
    }
    let x_n = &states[horizon];
    for r in 0..shape.terminal_h.len() {
        let mut he = 0.0;
        for i in 0..n {
            he += shape.terminal_h_e[r * n + i] * (x_n[i] - target.x_r[i]);
        }
        let rhs = target.terminal_rhs[r];
        if he > rhs + tol(rhs) {
            return Some(format!("terminal row {r}"));
        }
    }
    None
}

/// The state and input dimensions, as compile-time constants ([`Fixed`]) or runtime
/// values ([`Dynamic`]).
trait Dims: Copy {
    fn n(self) -> usize;
    fn m(self) -> usize;
}

#[derive(Debug, Clone, Copy)]
struct Fixed<const N: usize, const M: usize>;

impl<const N: usize, const M: usize> Dims for Fixed<N, M> {
    #[inline(always)]
    fn n(self) -> usize {
        N
    }
    #[inline(always)]
    fn m(self) -> usize {
        M
    }
}

#[derive(Debug, Clone, Copy)]
struct Dynamic {
    n: usize,
    m: usize,
}

impl Dims for Dynamic {
    fn n(self) -> usize {
        self.n
    }
    fn m(self) -> usize {
        self.m
    }
}

/// `G z` into `out`: the signed entries of `z` that the box rows bound, then `H e_N`.
fn gather<D: Dims>(
    d: D,
    shape: &QpShape,
    horizon: usize,
    index: &[usize],
    sign: &[f64],
    z: &[f64],
    out: &mut [f64],
) {
    let (n, m) = (d.n(), d.m());
    let nbox = index.len();
    let (boxes, terminal) = out.split_at_mut(nbox);
    for ((o, &j), &sg) in boxes.iter_mut().zip(index).zip(sign) {
        *o = sg * z[j];
    }
    let e_n = &z[horizon * m + horizon * n..horizon * m + (horizon + 1) * n];
    for (o, h) in terminal.iter_mut().zip(shape.terminal_h_e.chunks_exact(n)) {
        *o = dot(h, e_n);
    }
}

/// `a'b` and `‖c‖∞` (of equally long slices), in [`LANES`] independent accumulators.
fn dot_and_inf_norm(a: &[f64], b: &[f64], c: &[f64]) -> (f64, f64) {
    let (mut dot, mut inf) = ([0.0; LANES], [0.0f64; LANES]);
    let (ac, bc, cc) = (
        a.chunks_exact(LANES),
        b.chunks_exact(LANES),
        c.chunks_exact(LANES),
    );
    let (ar, br, cr) = (ac.remainder(), bc.remainder(), cc.remainder());
    for ((ac, bc), cc) in ac.zip(bc).zip(cc) {
        for l in 0..LANES {
            dot[l] += ac[l] * bc[l];
            let x = cc[l].abs();
            inf[l] = if x > inf[l] { x } else { inf[l] };
        }
    }
    for ((&a, &b), &c) in ar.iter().zip(br).zip(cr) {
        dot[0] += a * b;
        let x = c.abs();
        inf[0] = if x > inf[0] { x } else { inf[0] };
    }
    let inf = inf.iter().fold(0.0f64, |a, &b| if b > a { b } else { a });
    (dot.iter().sum(), inf)
}

/// The longest step up to `cap` that keeps `s + α Δs` and `λ + α Δλ` non-negative, and
/// `Σ s Δλ + λ Δs`, `Σ Δs Δλ`, from equally long `[s, λ, Δs, Δλ, 1/s, 1/λ]`.
///
/// A row bounds the step by `s / -Δs` where `Δs < 0`, so the longest step is
/// `1 / max(-Δs/s, -Δλ/λ)` over the rows (the reciprocals are those of the iteration, so
/// no division per row). That maximum and the sums have no branch and are taken in
/// [`LANES`] independent accumulators, so the loop vectorizes.
fn step_sums(rows: [&[f64]; 6], cap: f64) -> StepSums {
    let [s, lam, ds, dlam, inv_s, inv_lam] = rows;
    let (mut cross, mut square, mut ratio) = ([0.0; LANES], [0.0; LANES], [0.0f64; LANES]);
    let max = |a: f64, b: f64| if b > a { b } else { a };
    let chunks = s
        .chunks_exact(LANES)
        .zip(lam.chunks_exact(LANES))
        .zip(ds.chunks_exact(LANES))
        .zip(dlam.chunks_exact(LANES))
        .zip(inv_s.chunks_exact(LANES))
        .zip(inv_lam.chunks_exact(LANES));
    for (((((s, l), ds), dl), is), il) in chunks {
        for k in 0..LANES {
            cross[k] += s[k] * dl[k] + l[k] * ds[k];
            square[k] += ds[k] * dl[k];
            ratio[k] = max(max(ratio[k], -ds[k] * is[k]), -dl[k] * il[k]);
        }
    }
    let full = s.len() / LANES * LANES;
    for i in full..s.len() {
        cross[0] += s[i] * dlam[i] + lam[i] * ds[i];
        square[0] += ds[i] * dlam[i];
        ratio[0] = max(max(ratio[0], -ds[i] * inv_s[i]), -dlam[i] * inv_lam[i]);
    }
    let ratio = ratio.iter().fold(0.0f64, |a, &b| max(a, b));
    // (A NaN row is skipped by `max`; it makes `cross` NaN, which ends the solve.)
    let max_step = if ratio * cap > 1.0 { 1.0 / ratio } else { cap };
    StepSums {
        max_step,
        cross: cross.iter().sum(),
        square: square.iter().sum(),
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()))
}

/// In-place Cholesky `M = L L'` of a row-major `dim x dim` matrix: the strictly lower
/// triangle of `L` written below the diagonal and `1 / L_jj` on it (so that solves
/// multiply instead of divide), upper triangle left as is; for `dim = 1`, `1 / M` itself
/// (no square root). `false` if a pivot is not positive.
#[inline]
fn cholesky(a: &mut [f64], dim: usize) -> bool {
    if dim == 1 {
        let d = a[0];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        a[0] = 1.0 / d;
        return true;
    }
    for j in 0..dim {
        let mut d = a[j * dim + j];
        for k in 0..j {
            d -= a[j * dim + k] * a[j * dim + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d.sqrt();
        a[j * dim + j] = inv;
        for i in j + 1..dim {
            let mut acc = a[i * dim + j];
            for k in 0..j {
                acc -= a[i * dim + k] * a[j * dim + k];
            }
            a[i * dim + j] = acc * inv;
        }
    }
    true
}

/// Solves `L L' x = b` in place with the factor of [`cholesky`].
#[inline]
fn cholesky_solve(l: &[f64], dim: usize, b: &mut [f64]) {
    if dim == 1 {
        b[0] *= l[0];
        return;
    }
    for i in 0..dim {
        let mut acc = b[i];
        for k in 0..i {
            acc -= l[i * dim + k] * b[k];
        }
        b[i] = acc * l[i * dim + i];
    }
    for i in (0..dim).rev() {
        let mut acc = b[i];
        for k in i + 1..dim {
            acc -= l[k * dim + i] * b[k];
        }
        b[i] = acc * l[i * dim + i];
    }
}

/// Solves `L L' X = B` in place for a row-major `dim x cols` right-hand side `B`.
#[inline]
fn cholesky_solve_rows(l: &[f64], dim: usize, cols: usize, b: &mut [f64]) {
    if dim == 1 {
        let f = l[0];
        for x in &mut b[..cols] {
            *x *= f;
        }
        return;
    }
    for i in 0..dim {
        for k in 0..i {
            let f = l[i * dim + k];
            for c in 0..cols {
                b[i * cols + c] -= f * b[k * cols + c];
            }
        }
        let f = l[i * dim + i];
        for c in 0..cols {
            b[i * cols + c] *= f;
        }
    }
    for i in (0..dim).rev() {
        for k in i + 1..dim {
            let f = l[k * dim + i];
            for c in 0..cols {
                b[i * cols + c] -= f * b[k * cols + c];
            }
        }
        let f = l[i * dim + i];
        for c in 0..cols {
            b[i * cols + c] *= f;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::{HorizonSolver, SolverSettings};
    use plant_model::{Design, catalog};

    fn design(name: &str) -> Design {
        Design::new(catalog::get(name).unwrap()).unwrap()
    }

    fn solve(shape: &QpShape, horizon: usize, x0: &[f64], target: &Target) -> Outcome {
        RiccatiSolver::new(shape, horizon, &RiccatiSettings::default())
            .unwrap()
            .solve(shape, x0, target)
    }

    /// Both plans have the same inputs, each within 1e-6.
    fn assert_same_inputs(a: &Outcome, b: &Outcome) {
        let (a, b) = (a.inputs.as_ref().unwrap(), b.inputs.as_ref().unwrap());
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
            assert!((x - y).abs() < 1e-6, "{x} vs {y}");
        }
    }

    #[test]
    fn a_warm_start_holds_only_optimal_solutions_of_the_same_shape() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        let settings = RiccatiSettings::default();
        let x0 = [3.0, 0.15];
        let mut warm = WarmStart::default();
        let mut n8 = RiccatiSolver::new(&shape, 8, &settings).unwrap();
        let mut n9 = RiccatiSolver::new(&shape, 9, &settings).unwrap();
        // An infeasible horizon leaves it empty; a start from empty is a cold start.
        assert_eq!(
            n8.solve_warm(&shape, &x0, &target, &mut warm).status,
            Status::Infeasible
        );
        assert!(warm.is_empty());
        let cold = n9.solve(&shape, &x0, &target);
        assert_eq!(n9.solve_warm(&shape, &x0, &target, &mut warm), cold);
        assert!(!warm.is_empty());
        // A start of another shape (ball-and-beam, 3 states) is ignored.
        let b = design("ball-and-beam");
        let b_shape = QpShape::new(&b);
        let b_target = b_shape.target(&b.origin());
        let b_x0 = [0.3, 0.0, 0.0];
        let mut b10 = RiccatiSolver::new(&b_shape, 10, &settings).unwrap();
        let b_cold = b10.solve(&b_shape, &b_x0, &b_target);
        assert_eq!(
            b10.solve_warm(&b_shape, &b_x0, &b_target, &mut warm),
            b_cold
        );
        // From its own neighbour it takes fewer iterations to the same plan.
        let mut b11 = RiccatiSolver::new(&b_shape, 11, &settings).unwrap();
        let b11_cold = b11.solve(&b_shape, &b_x0, &b_target);
        let b11_warm = b11.solve_warm(&b_shape, &b_x0, &b_target, &mut warm);
        assert!(b11_warm.iterations < b11_cold.iterations, "{b11_warm:?}");
        assert_same_inputs(&b11_warm, &b11_cold);
    }

    #[test]
    fn paper_example_infeasible_below_9_and_saturated_from_9() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        for horizon in 1..=30 {
            let out = solve(&shape, horizon, &[3.0, 0.15], &target);
            if horizon < 9 {
                assert_eq!(out.status, Status::Infeasible, "N = {horizon}");
                assert!(out.iterations > 0, "N = {horizon}: decided by a solve");
            } else {
                assert_eq!(out.status, Status::Optimal, "N = {horizon}");
                let u0 = out.inputs.unwrap()[0][0];
                assert!((u0 + 1.75).abs() < 1e-5, "N = {horizon}: u0 = {u0}");
            }
        }
    }

    #[test]
    fn inside_the_terminal_set_the_plan_is_the_lqr() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        let alpha = [-1.0, 0.16];
        let lqr = -(d.k[(0, 0)] * alpha[0] + d.k[(0, 1)] * alpha[1]);
        for horizon in [1, 2, 5, 12, 40] {
            let out = solve(&shape, horizon, &alpha, &target);
            assert_eq!(out.status, Status::Optimal, "N = {horizon}");
            let u0 = out.inputs.as_ref().unwrap()[0][0];
            assert!((u0 - lqr).abs() < 1e-5, "N = {horizon}: {u0} vs {lqr}");
            assert!(out.terminal_inactive, "N = {horizon}");
        }
    }

    /// Cut short at every iteration limit, the solver is `failed` (or, once it has
    /// converged, right): never an `optimal` that differs from Clarabel's.
    #[test]
    fn an_iteration_limit_gives_failed_never_a_wrong_optimal() {
        let d = design("ball-and-beam");
        let shape = QpShape::new(&d);
        let eq = d.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
        let target = shape.target(&eq);
        let x0 = [-0.52, 0.0, 0.0];
        let reference = HorizonSolver::new(&shape, 22, &SolverSettings::tight())
            .unwrap()
            .solve(&shape, &x0, &target);
        assert_eq!(reference.status, Status::Optimal);
        let full = solve(&shape, 22, &x0, &target);
        assert_eq!(full.status, Status::Optimal);
        assert!(full.iterations > 3);
        for max_iter in 1..full.iterations + 2 {
            let settings = RiccatiSettings {
                max_iter,
                ..RiccatiSettings::default()
            };
            let out = RiccatiSolver::new(&shape, 22, &settings)
                .unwrap()
                .solve(&shape, &x0, &target);
            if max_iter < full.iterations {
                assert_eq!(out.status, Status::Failed, "max_iter = {max_iter}");
                assert!(out.inputs.is_none());
                assert!(out.message.unwrap().contains("did not converge"));
            } else {
                assert_eq!(out.status, Status::Optimal, "max_iter = {max_iter}");
                assert_same_inputs(&out, &reference);
            }
        }
    }

    #[test]
    fn one_solver_serves_every_reference_and_needs_no_history() {
        let d = design("ball-and-beam");
        let shape = QpShape::new(&d);
        let mut solver = RiccatiSolver::new(&shape, 14, &RiccatiSettings::default()).unwrap();
        let at = |r: f64| shape.target(&d.equilibrium_for_first_state(r).unwrap());
        let first = solver.solve(&shape, &[0.1, 0.0, 0.0], &at(0.52));
        for r in [-0.5, 0.3, 0.0, 0.51] {
            let out = solver.solve(&shape, &[-0.3, 0.2, 0.05], &at(r));
            assert_eq!(out.status, Status::Optimal, "r = {r}");
        }
        assert_eq!(solver.solve(&shape, &[0.1, 0.0, 0.0], &at(0.52)), first);
    }

    #[test]
    fn mismatched_inputs_fail_and_zero_horizon_is_rejected() {
        let d = design("paper-example");
        let shape = QpShape::new(&d);
        let target = shape.target(&d.origin());
        let mut solver = RiccatiSolver::new(&shape, 5, &RiccatiSettings::default()).unwrap();
        assert_eq!(solver.solve(&shape, &[0.0], &target).status, Status::Failed);
        let other = design("ball-and-beam");
        let other_shape = QpShape::new(&other);
        let out = solver.solve(
            &other_shape,
            &[0.0; 3],
            &other_shape.target(&other.origin()),
        );
        assert_eq!(out.status, Status::Failed);
        assert!(RiccatiSolver::new(&shape, 0, &RiccatiSettings::default()).is_err());
        let bad = RiccatiSettings {
            tol: 0.0,
            ..RiccatiSettings::default()
        };
        assert!(bad.validate().unwrap_err().contains("tol"));
    }

    #[test]
    fn cholesky_solves_and_rejects_indefinite_matrices() {
        let mut a = [4.0, 2.0, 2.0, 3.0];
        assert!(cholesky(&mut a, 2));
        let mut b = [2.0, 1.0];
        cholesky_solve(&a, 2, &mut b);
        // [4 2; 2 3] x = [2 1] -> x = [0.5, 0].
        assert!((b[0] - 0.5).abs() < 1e-15 && b[1].abs() < 1e-15);
        let mut indefinite = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut indefinite, 2));
    }
}
