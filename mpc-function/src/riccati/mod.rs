//! The structure-exploiting QP solver of one horizon: a primal-dual interior-point
//! method (Mehrotra predictor-corrector) whose Newton steps are Riccati recursions over
//! the stages, `O(N (n + m)^3)` per iteration and no allocation per solve.
//!
//! # The QP
//!
//! The QP of [`crate::qp`] (the same [`QpShape`] and [`Target`]), with the objective
//! halved (the minimizer is the same). Below, `C_k v_k <= d_k` are the finite input
//! bounds of stage k, `S_k e_k <= f_k` the finite state bounds (each row `±` a unit
//! vector), `H e_N <= h - G θ` every terminal row that involves `e` (all of them, for
//! every reference), and `A`, `B` the dynamics of the stage at hand, `A_k`, `B_k`
//! ([`crate::qp::Stages`]); the checks before a solve are [`crate::qp::precheck`].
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
//!   `s'λ <= tol_gap`, and the returned plan passes the plan check every solver's plan
//!   passes ([`crate::qp::plan_outcome`]); a converged solve whose plan fails it is
//!   `failed`, never `optimal`. A step keeps every slack and multiplier at least
//!   `1e-14`, the solver's zero, so an active row with a multiplier above `1e5` keeps
//!   `s λ` above the default `tol_gap` however long the solve goes on: the gap test then
//!   sums only the rows where neither is at that floor (a row at the floor is
//!   complementary to it). Without this, the SQP's QPs whose multipliers grow large
//!   (near infeasibility) stalled at `s'λ = 1.4e-9` with both residuals at `1e-14` until
//!   the iteration limit, then again convexified: on `mpc-bench --states near`, the
//!   all-infeasible state's N = 22 took 143 QP iterations instead of 63 at 0.35 m.
//! - **infeasible** only with a certificate: for `λ ≥ 0` on the state and terminal rows
//!   (the current multipliers, which grow along a Farkas direction when the QP is
//!   infeasible), eliminate the states with the costates `μ_{N-1} = H'λ_N`,
//!   `μ_{k-1} = S_k'λ_k + A'μ_k`; every feasible plan then has
//!   `λ'g >= Σ_k [min_{v_k in the input box} (B'μ_k)'v_k + μ_k'c_k] + μ_0'A e_0`
//!   (`c_k` the constant term of stage k's dynamics, [`crate::qp::Stage`]). When `λ'g` is below
//!   that bound (by more than rounding), no plan is feasible. The input box enters exactly,
//!   so the certificate is rigorous, not a tolerance. The test runs in the backward pass
//!   of the dual residual (the same recursion with `Q`, `P`, `R` and `e` left out) at
//!   the start and after every step shorter than 0.5 while the primal residual is not yet
//!   within tolerance (a long step makes progress towards feasibility; on an infeasible
//!   QP the steps stay short).
//! - **failed** when neither happens within `max_iter` iterations, or a Cholesky pivot is
//!   not positive. The engine hands such horizons to Clarabel
//!   ([`crate::solvers`]); standing alone, this solver never turns them into `optimal`.

//!
//! # Files
//!
//! This file holds the public API and the choice of kernels; [`settings`] the settings;
//! `data` the solver's buffers and the layout of its iterate and rows; `step` the
//! iteration (start, the passes over the rows, the step to the boundary); `sweep` the
//! backward sweeps over the stages (dual residual, factorization, backward solve) and the
//! forward solve; `certificate` the Farkas test of infeasibility; `dense` the small dense
//! kernels (Cholesky, dot products) and the compile-time dimensions.

mod certificate;
mod data;
mod dense;
pub mod settings;
mod step;
mod sweep;
#[cfg(test)]
mod tests;

use mpc_protocol::{Rows, Status};

use crate::qp::{Outcome, QpShape, Target, before_solve, plan_outcome};
pub use data::{RiccatiSolver, WarmStart};
use dense::{Dynamic, Fixed};
pub use settings::RiccatiSettings;

impl RiccatiSolver {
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
        let layout = self.layout();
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
            && shape.stages.covers(self.horizon)
            && shape.m == m
            && shape.input_rows.len() == self.niu
            && shape.state_rows.len() == self.nix
            && shape.terminal_h.len() == self.nt
            && shape.terminal_h_e == self.terminal_h_e;
        if !fits {
            return Outcome::mismatch();
        }
        if let Some(outcome) = before_solve(shape, x0, target) {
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

    /// The outcome of the converged iterate: its plan, `optimal` if it passes the plan
    /// check of [`plan_outcome`].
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
        plan_outcome(shape, target, x0, inputs, iterations)
    }
}
