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
//! corrector. Then `Δλ = W G Δz + t`, `Δs = -r_p - G Δz`, and the step is
//! `max(0.99, 1 - μ)` of the longest that keeps `s` and `λ` positive (capped at 1).
//!
//! The start is `v = 0` (states rolled out), `s = max(g - G z, 1)`, `λ = 1`.
//!
//! # Statuses
//!
//! - **optimal** when `‖r_p‖∞ <= tol (1 + ‖g‖∞)`, `‖r‖∞ <= tol (1 + scale)` and
//!   `s'λ <= tol_gap`, and the returned plan (inputs clamped to their bounds, states rolled
//!   out by the model from `x_0`) meets every state bound and terminal row to within
//!   [`PLAN_TOL`]` (1 + |rhs|)`. A converged solve whose plan fails that check is
//!   `failed`, never `optimal`.
//! - **infeasible** only with a certificate: for `λ ≥ 0` on the state and terminal rows
//!   (the current multipliers, which grow along a Farkas direction when the QP is
//!   infeasible), eliminate the states with the costates `μ_{N-1} = H'λ_N`,
//!   `μ_{k-1} = S_k'λ_k + A'μ_k`; every feasible plan then has
//!   `λ'g >= Σ_k min_{v_k in the input box} (B'μ_k)'v_k + μ_0'A e_0`. When `λ'g` is below
//!   that bound (by more than rounding), no plan is feasible. The input box enters exactly,
//!   so the certificate is rigorous, not a tolerance.
//! - **failed** when neither happens within `max_iter` iterations, or a Cholesky pivot is
//!   not positive. The engine hands such horizons to Clarabel
//!   ([`crate::solvers`]); standing alone, this solver never turns them into `optimal`.

use mpc_protocol::Status;

use crate::mpc::{Outcome, QpShape, Target, plan_outcome, precheck};

/// How far (relative to `1 + |rhs|`) the returned plan may exceed a state bound or a
/// terminal row and still be `optimal`.
pub const PLAN_TOL: f64 = 1e-7;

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
    rows: usize,
    settings: RiccatiSettings,
    // Primal (v: N m, e: (N + 1) n with e_0 first), slacks and multipliers (rows).
    v: Vec<f64>,
    e: Vec<f64>,
    s: Vec<f64>,
    lam: Vec<f64>,
    // Right-hand sides, G z, residuals and scratch per row.
    g: Vec<f64>,
    gz: Vec<f64>,
    rp: Vec<f64>,
    t: Vec<f64>,
    w: Vec<f64>,
    gdz: Vec<f64>,
    ds: Vec<f64>,
    dlam: Vec<f64>,
    ds_aff: Vec<f64>,
    dlam_aff: Vec<f64>,
    // Dual residual (N m), linear terms of the LQ step (N m and (N + 1) n), the step.
    rv: Vec<f64>,
    lin_u: Vec<f64>,
    lin_x: Vec<f64>,
    du: Vec<f64>,
    dx: Vec<f64>,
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
    vec_m: Vec<f64>,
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
        let rows = horizon * niu + (horizon - 1) * nix + nt;
        let z = |len: usize| vec![0.0; len];
        Ok(Self {
            n,
            m,
            horizon,
            niu,
            nix,
            nt,
            rows,
            settings: settings.clone(),
            v: z(horizon * m),
            e: z((horizon + 1) * n),
            s: z(rows),
            lam: z(rows),
            g: z(rows),
            gz: z(rows),
            rp: z(rows),
            t: z(rows),
            w: z(rows),
            gdz: z(rows),
            ds: z(rows),
            dlam: z(rows),
            ds_aff: z(rows),
            dlam_aff: z(rows),
            rv: z(horizon * m),
            lin_u: z(horizon * m),
            lin_x: z((horizon + 1) * n),
            du: z(horizon * m),
            dx: z((horizon + 1) * n),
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
        self.horizon * self.niu + (self.horizon - 1) * self.nix
    }

    /// Solves the MPC from the absolute state `x0` towards `target` (both of `shape`, the
    /// one this solver was built for). A state or target that does not fit is a `failed`
    /// outcome, as is a solve that neither converges nor proves infeasibility within
    /// `max_iter` iterations.
    pub fn solve(&mut self, shape: &QpShape, x0: &[f64], target: &Target) -> Outcome {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        let fits = shape.n == n
            && shape.m == m
            && x0.len() == n
            && shape.input_rows.len() == self.niu
            && shape.state_rows.len() == self.nix
            && shape.terminal_h.len() == self.nt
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

        // Data: e_0 and the right-hand sides.
        for i in 0..n {
            self.e[i] = x0[i] - target.x_r[i];
        }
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

        // Start: zero input deviations, their rollout, slacks at least 1, λ = 1.
        self.v.fill(0.0);
        self.rollout(shape);
        self.compute_gz(shape);
        for i in 0..self.rows {
            self.s[i] = (self.g[i] - self.gz[i]).max(1.0);
            self.lam[i] = 1.0;
        }

        let settings = self.settings.clone();
        let rows = self.rows as f64;
        for iteration in 0..=settings.max_iter {
            self.compute_gz(shape);
            for i in 0..self.rows {
                self.rp[i] = self.gz[i] + self.s[i] - self.g[i];
            }
            let dual_scale = self.dual_residual(shape);
            let gap: f64 = dot(&self.s, &self.lam);
            let rp_inf = inf_norm(&self.rp);
            let rv_inf = inf_norm(&self.rv);
            if rp_inf <= settings.tol * (1.0 + g_inf)
                && rv_inf <= settings.tol * (1.0 + dual_scale)
                && gap <= settings.tol_gap
            {
                return self.finish(shape, x0, target, iteration);
            }
            if self.rows > 0
                && rp_inf > settings.tol * (1.0 + g_inf)
                && self.certify_infeasible(shape, target)
            {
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
            let mu = if self.rows > 0 { gap / rows } else { 0.0 };

            for i in 0..self.rows {
                self.w[i] = self.lam[i] / self.s[i];
            }
            if !self.factor(shape) {
                return Outcome::without_plan(
                    Status::Failed,
                    iteration + 1,
                    Some("the Riccati recursion lost positive definiteness".to_owned()),
                );
            }

            // Predictor (affine scaling): r_c = s∘λ, so t = λ∘r_p/s - λ.
            for i in 0..self.rows {
                self.t[i] = self.lam[i] * self.rp[i] / self.s[i] - self.lam[i];
            }
            self.step(shape);
            let alpha_aff = self.max_step().min(1.0);
            let mut sigma = 0.0;
            if self.rows > 0 && mu > 0.0 {
                let mut mu_aff = 0.0;
                for i in 0..self.rows {
                    mu_aff += (self.s[i] + alpha_aff * self.ds[i])
                        * (self.lam[i] + alpha_aff * self.dlam[i]);
                }
                mu_aff /= rows;
                sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);
            }

            // Corrector: r_c = s∘λ + Δs_aff∘Δλ_aff - σμ.
            if self.rows > 0 {
                std::mem::swap(&mut self.ds, &mut self.ds_aff);
                std::mem::swap(&mut self.dlam, &mut self.dlam_aff);
                for i in 0..self.rows {
                    let rc =
                        self.s[i] * self.lam[i] + self.ds_aff[i] * self.dlam_aff[i] - sigma * mu;
                    self.t[i] = (self.lam[i] * self.rp[i] - rc) / self.s[i];
                }
                self.step(shape);
            }
            let fraction = STEP_FRACTION.max(1.0 - mu);
            let alpha = (fraction * self.max_step()).min(1.0);
            let alpha = if self.rows == 0 { 1.0 } else { alpha };

            for (v, dv) in self.v.iter_mut().zip(&self.du) {
                *v += alpha * dv;
            }
            self.rollout(shape);
            // Floored, so that the weights λ/s stay finite when a step lands (almost)
            // on the boundary.
            for i in 0..self.rows {
                self.s[i] = (self.s[i] + alpha * self.ds[i]).max(POSITIVE_FLOOR);
                self.lam[i] = (self.lam[i] + alpha * self.dlam[i]).max(POSITIVE_FLOOR);
            }
            if !(self.v.iter().all(|x| x.is_finite()) && self.lam.iter().all(|x| x.is_finite())) {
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

    /// The optimal outcome of the converged iterate, if its plan meets the constraints.
    fn finish(&self, shape: &QpShape, x0: &[f64], target: &Target, iterations: u32) -> Outcome {
        let (m, horizon) = (self.m, self.horizon);
        let inputs: Vec<Vec<f64>> = (0..horizon)
            .map(|k| {
                (0..m)
                    .map(|j| {
                        (target.u_r[j] + self.v[k * m + j]).clamp(shape.u_min[j], shape.u_max[j])
                    })
                    .collect()
            })
            .collect();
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

    /// `e_{k+1} = A e_k + B v_k` from `e_0`.
    fn rollout(&mut self, shape: &QpShape) {
        let (n, m) = (self.n, self.m);
        for k in 0..self.horizon {
            let (head, tail) = self.e.split_at_mut((k + 1) * n);
            let ek = &head[k * n..];
            let next = &mut tail[..n];
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += shape.a[i * n + j] * ek[j];
                }
                for j in 0..m {
                    acc += shape.b[i * m + j] * self.v[k * m + j];
                }
                next[i] = acc;
            }
        }
    }

    /// `G z` into `gz`.
    fn compute_gz(&mut self, shape: &QpShape) {
        let (n, m) = (self.n, self.m);
        for k in 0..self.horizon {
            let o = self.off_u(k);
            for (i, row) in shape.input_rows.iter().enumerate() {
                let x = self.v[k * m + row.index];
                self.gz[o + i] = if row.upper { x } else { -x };
            }
        }
        for k in 1..self.horizon {
            let o = self.off_x(k);
            for (i, row) in shape.state_rows.iter().enumerate() {
                let x = self.e[k * n + row.index];
                self.gz[o + i] = if row.upper { x } else { -x };
            }
        }
        let o = self.off_t();
        let e_n = &self.e[self.horizon * n..];
        for r in 0..self.nt {
            self.gz[o + r] = dot(&shape.terminal_h_e[r * n..(r + 1) * n], e_n);
        }
    }

    /// `G Δz` into `gdz`, for the step in `du`, `dx`.
    fn compute_gdz(&mut self, shape: &QpShape) {
        let (n, m) = (self.n, self.m);
        for k in 0..self.horizon {
            let o = self.off_u(k);
            for (i, row) in shape.input_rows.iter().enumerate() {
                let x = self.du[k * m + row.index];
                self.gdz[o + i] = if row.upper { x } else { -x };
            }
        }
        for k in 1..self.horizon {
            let o = self.off_x(k);
            for (i, row) in shape.state_rows.iter().enumerate() {
                let x = self.dx[k * n + row.index];
                self.gdz[o + i] = if row.upper { x } else { -x };
            }
        }
        let o = self.off_t();
        let dx_n = &self.dx[self.horizon * n..];
        for r in 0..self.nt {
            self.gdz[o + r] = dot(&shape.terminal_h_e[r * n..(r + 1) * n], dx_n);
        }
    }

    /// The costates and the dual residual `r_k` into `rv`; returns the scale of the
    /// terms that make it up (for the relative tolerance).
    fn dual_residual(&mut self, shape: &QpShape) -> f64 {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        let mut scale = 0.0f64;
        // ν_{N-1} = P e_N + H'λ_N.
        let e_n = &self.e[horizon * n..];
        for i in 0..n {
            self.vec_n[i] = dot(&shape.p[i * n..(i + 1) * n], e_n);
        }
        let o = self.off_t();
        for r in 0..self.nt {
            let l = self.lam[o + r];
            for i in 0..n {
                self.vec_n[i] += shape.terminal_h_e[r * n + i] * l;
            }
        }
        for k in (0..horizon).rev() {
            // r_k = R v_k + C_k'λ + B'ν_k.
            for a in 0..m {
                let rv_a = dot(&shape.r[a * m..(a + 1) * m], &self.v[k * m..(k + 1) * m]);
                let mut btn = 0.0;
                for i in 0..n {
                    btn += shape.b[i * m + a] * self.vec_n[i];
                }
                scale = scale.max(rv_a.abs()).max(btn.abs());
                self.rv[k * m + a] = rv_a + btn;
            }
            let ou = self.off_u(k);
            for (i, row) in shape.input_rows.iter().enumerate() {
                let l = self.lam[ou + i];
                self.rv[k * m + row.index] += if row.upper { l } else { -l };
            }
            if k >= 1 {
                // ν_{k-1} = Q e_k + S_k'λ + A'ν_k.
                let ek = &self.e[k * n..(k + 1) * n];
                for i in 0..n {
                    let mut acc = dot(&shape.q[i * n..(i + 1) * n], ek);
                    for l in 0..n {
                        acc += shape.a[l * n + i] * self.vec_n[l];
                    }
                    self.vec_n2[i] = acc;
                }
                let ox = self.off_x(k);
                for (i, row) in shape.state_rows.iter().enumerate() {
                    let l = self.lam[ox + i];
                    self.vec_n2[row.index] += if row.upper { l } else { -l };
                }
                std::mem::swap(&mut self.vec_n, &mut self.vec_n2);
            }
        }
        scale
    }

    /// The Farkas test of the module docs on the current multipliers.
    fn certify_infeasible(&mut self, shape: &QpShape, target: &Target) -> bool {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        let mut magnitude = 0.0;
        // λ'g over the state and terminal rows.
        let mut lam_g = 0.0;
        let first_state_row = self.horizon * self.niu;
        for i in first_state_row..self.rows {
            lam_g += self.lam[i] * self.g[i];
            magnitude += (self.lam[i] * self.g[i]).abs();
        }
        // μ_{N-1} = H'λ_N.
        self.vec_n.fill(0.0);
        let o = self.off_t();
        for r in 0..self.nt {
            let l = self.lam[o + r];
            for i in 0..n {
                self.vec_n[i] += shape.terminal_h_e[r * n + i] * l;
            }
        }
        let mut bound = 0.0;
        let mut lam_max = inf_norm(&self.lam[first_state_row..]);
        lam_max = lam_max.max(f64::MIN_POSITIVE);
        for k in (0..horizon).rev() {
            for j in 0..m {
                let mut rho = 0.0;
                for i in 0..n {
                    rho += shape.b[i * m + j] * self.vec_n[i];
                }
                let lo = shape.u_min[j] - target.u_r[j];
                let hi = shape.u_max[j] - target.u_r[j];
                let at = if rho > 0.0 { lo } else { hi };
                if rho.abs() <= 1e-14 * lam_max {
                    continue;
                }
                if !at.is_finite() {
                    return false;
                }
                bound += rho * at;
                magnitude += (rho * at).abs();
            }
            if k >= 1 {
                for i in 0..n {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += shape.a[l * n + i] * self.vec_n[l];
                    }
                    self.vec_n2[i] = acc;
                }
                let ox = self.off_x(k);
                for (i, row) in shape.state_rows.iter().enumerate() {
                    let l = self.lam[ox + i];
                    self.vec_n2[row.index] += if row.upper { l } else { -l };
                }
                std::mem::swap(&mut self.vec_n, &mut self.vec_n2);
            }
        }
        // + μ_0'A e_0.
        let e0 = &self.e[..n];
        for l in 0..n {
            let ae = dot(&shape.a[l * n..(l + 1) * n], e0);
            bound += self.vec_n[l] * ae;
            magnitude += (self.vec_n[l] * ae).abs();
        }
        lam_g < bound - 1e-9 * magnitude - f64::MIN_POSITIVE
    }

    /// Backward Riccati factorization with the barrier weights `w`; `false` if a pivot
    /// is not positive.
    fn factor(&mut self, shape: &QpShape) -> bool {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        // P_N = P + H'WH.
        self.p_next.copy_from_slice(&shape.p);
        let o = self.off_t();
        for r in 0..self.nt {
            let wr = self.w[o + r];
            let h = &shape.terminal_h_e[r * n..(r + 1) * n];
            for i in 0..n {
                let whi = wr * h[i];
                for j in 0..n {
                    self.p_next[i * n + j] += whi * h[j];
                }
            }
        }
        for k in (0..horizon).rev() {
            // PB = P B (n x m), PA = P A (n x n).
            for i in 0..n {
                for j in 0..m {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += self.p_next[i * n + l] * shape.b[l * m + j];
                    }
                    self.pb[i * m + j] = acc;
                }
                for j in 0..n {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += self.p_next[i * n + l] * shape.a[l * n + j];
                    }
                    self.pa[i * n + j] = acc;
                }
            }
            // M = R + C'WC + B'PB into the Cholesky slot, B'PA.
            let chol = &mut self.chol[k * m * m..(k + 1) * m * m];
            for a in 0..m {
                for b in 0..m {
                    let mut acc = shape.r[a * m + b];
                    for i in 0..n {
                        acc += shape.b[i * m + a] * self.pb[i * m + b];
                    }
                    chol[a * m + b] = acc;
                }
                for j in 0..n {
                    let mut acc = 0.0;
                    for i in 0..n {
                        acc += shape.b[i * m + a] * self.pa[i * n + j];
                    }
                    self.bpa[a * n + j] = acc;
                }
            }
            let ou = k * self.niu;
            for (i, row) in shape.input_rows.iter().enumerate() {
                chol[row.index * m + row.index] += self.w[ou + i];
            }
            if !cholesky(chol, m) {
                return false;
            }
            // K = -M⁻¹ B'PA, column by column.
            let gain = &mut self.gain[k * m * n..(k + 1) * m * n];
            for j in 0..n {
                for a in 0..m {
                    self.vec_m[a] = -self.bpa[a * n + j];
                }
                cholesky_solve(chol, m, &mut self.vec_m);
                for a in 0..m {
                    gain[a * n + j] = self.vec_m[a];
                }
            }
            if k == 0 {
                break;
            }
            // P_k = Q + S'WS + (A + BK)'P(A + BK) + K'R̂K (Joseph form: a sum of
            // positive semidefinite terms, so rounding cannot make it indefinite).
            for i in 0..n {
                for j in 0..n {
                    let mut acc = shape.a[i * n + j];
                    for a in 0..m {
                        acc += shape.b[i * m + a] * gain[a * n + j];
                    }
                    self.acl[i * n + j] = acc;
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += self.p_next[i * n + l] * self.acl[l * n + j];
                    }
                    self.pa[i * n + j] = acc;
                }
            }
            for a in 0..m {
                for j in 0..n {
                    let mut acc = 0.0;
                    for b in 0..m {
                        acc += shape.r[a * m + b] * gain[b * n + j];
                    }
                    self.bpa[a * n + j] = acc;
                }
            }
            for (i, row) in shape.input_rows.iter().enumerate() {
                let w = self.w[ou + i];
                for j in 0..n {
                    self.bpa[row.index * n + j] += w * gain[row.index * n + j];
                }
            }
            for i in 0..n {
                for j in i..n {
                    let mut acc = shape.q[i * n + j];
                    for l in 0..n {
                        acc += self.acl[l * n + i] * self.pa[l * n + j];
                    }
                    for a in 0..m {
                        acc += gain[a * n + i] * self.bpa[a * n + j];
                    }
                    self.p_cur[i * n + j] = acc;
                    self.p_cur[j * n + i] = acc;
                }
            }
            let ox = self.off_x(k);
            for (i, row) in shape.state_rows.iter().enumerate() {
                self.p_cur[row.index * n + row.index] += self.w[ox + i];
            }
            std::mem::swap(&mut self.p_next, &mut self.p_cur);
        }
        true
    }

    /// One Newton step for the linear terms `rv + G't` with the current factorization:
    /// `du`, `dx`, then `dlam = W G Δz + t` and `ds = -r_p - G Δz`.
    fn step(&mut self, shape: &QpShape) {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        // Linear terms.
        self.lin_u.copy_from_slice(&self.rv);
        self.lin_x.fill(0.0);
        for k in 0..horizon {
            let o = self.off_u(k);
            for (i, row) in shape.input_rows.iter().enumerate() {
                let t = self.t[o + i];
                self.lin_u[k * m + row.index] += if row.upper { t } else { -t };
            }
        }
        for k in 1..horizon {
            let o = self.off_x(k);
            for (i, row) in shape.state_rows.iter().enumerate() {
                let t = self.t[o + i];
                self.lin_x[k * n + row.index] += if row.upper { t } else { -t };
            }
        }
        let o = self.off_t();
        for r in 0..self.nt {
            let t = self.t[o + r];
            for i in 0..n {
                self.lin_x[horizon * n + i] += shape.terminal_h_e[r * n + i] * t;
            }
        }
        // Backward: p = p̂_N; κ_k = -M⁻¹ (r̂_k + B'p); p_k = q̂_k + A'p + K'(r̂_k + B'p).
        // κ_k is kept in du (overwritten by the forward pass).
        self.vec_n
            .copy_from_slice(&self.lin_x[horizon * n..(horizon + 1) * n]);
        for k in (0..horizon).rev() {
            for a in 0..m {
                let mut acc = self.lin_u[k * m + a];
                for i in 0..n {
                    acc += shape.b[i * m + a] * self.vec_n[i];
                }
                self.vec_m[a] = acc;
            }
            if k >= 1 {
                let gain = &self.gain[k * m * n..(k + 1) * m * n];
                for i in 0..n {
                    let mut acc = self.lin_x[k * n + i];
                    for l in 0..n {
                        acc += shape.a[l * n + i] * self.vec_n[l];
                    }
                    for a in 0..m {
                        acc += gain[a * n + i] * self.vec_m[a];
                    }
                    self.vec_n2[i] = acc;
                }
                std::mem::swap(&mut self.vec_n, &mut self.vec_n2);
            }
            let chol = &self.chol[k * m * m..(k + 1) * m * m];
            cholesky_solve(chol, m, &mut self.vec_m);
            for a in 0..m {
                self.du[k * m + a] = -self.vec_m[a];
            }
        }
        // Forward: Δe_0 = 0, Δv_k = K_k Δe_k + κ_k, Δe_{k+1} = A Δe_k + B Δv_k.
        self.dx[..n].fill(0.0);
        for k in 0..horizon {
            let gain = &self.gain[k * m * n..(k + 1) * m * n];
            for a in 0..m {
                self.du[k * m + a] += dot(&gain[a * n..(a + 1) * n], &self.dx[k * n..(k + 1) * n]);
            }
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += shape.a[i * n + j] * self.dx[k * n + j];
                }
                for j in 0..m {
                    acc += shape.b[i * m + j] * self.du[k * m + j];
                }
                self.dx[(k + 1) * n + i] = acc;
            }
        }
        self.compute_gdz(shape);
        for i in 0..self.rows {
            self.dlam[i] = self.w[i] * self.gdz[i] + self.t[i];
            self.ds[i] = -self.rp[i] - self.gdz[i];
        }
    }

    /// Longest step (possibly above 1) that keeps `s + α Δs` and `λ + α Δλ`
    /// non-negative.
    fn max_step(&self) -> f64 {
        let mut alpha = f64::INFINITY;
        for i in 0..self.rows {
            if self.ds[i] < 0.0 {
                alpha = alpha.min(-self.s[i] / self.ds[i]);
            }
            if self.dlam[i] < 0.0 {
                alpha = alpha.min(-self.lam[i] / self.dlam[i]);
            }
        }
        alpha
    }
}

/// The first state bound (k = 1..N-1) or terminal row that `states` violates by more
/// than [`PLAN_TOL`]` (1 + |rhs|)`, named for the message.
fn plan_violation(shape: &QpShape, target: &Target, states: &[Vec<f64>]) -> Option<String> {
    let n = shape.n;
    let horizon = states.len().checked_sub(1)?;
    let tol = |rhs: f64| PLAN_TOL * (1.0 + rhs.abs());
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

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()))
}

/// In-place Cholesky `M = L L'` of a row-major `dim x dim` matrix (lower triangle
/// written, upper left as is); `false` if a pivot is not positive.
fn cholesky(a: &mut [f64], dim: usize) -> bool {
    for j in 0..dim {
        let mut d = a[j * dim + j];
        for k in 0..j {
            d -= a[j * dim + k] * a[j * dim + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j * dim + j] = d;
        for i in j + 1..dim {
            let mut acc = a[i * dim + j];
            for k in 0..j {
                acc -= a[i * dim + k] * a[j * dim + k];
            }
            a[i * dim + j] = acc / d;
        }
    }
    true
}

/// Solves `L L' x = b` in place with the factor of [`cholesky`].
fn cholesky_solve(l: &[f64], dim: usize, b: &mut [f64]) {
    for i in 0..dim {
        let mut acc = b[i];
        for k in 0..i {
            acc -= l[i * dim + k] * b[k];
        }
        b[i] = acc / l[i * dim + i];
    }
    for i in (0..dim).rev() {
        let mut acc = b[i];
        for k in i + 1..dim {
            acc -= l[k * dim + i] * b[k];
        }
        b[i] = acc / l[i * dim + i];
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
                for (a, b) in out
                    .inputs
                    .unwrap()
                    .iter()
                    .zip(reference.inputs.as_ref().unwrap())
                {
                    assert!((a[0] - b[0]).abs() < 1e-6);
                }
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
