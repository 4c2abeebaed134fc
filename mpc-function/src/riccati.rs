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

// The dense kernels index small row-major matrices by row and column; index loops mirror
// the formulas above.
#![allow(clippy::needless_range_loop)]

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
        let (n, m) = (self.n, self.m);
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
        // The common small sizes get kernels with the dimensions known at compile time
        // (unrolled loops); any other size runs the same code with runtime dimensions.
        match (n, m) {
            (1, 1) => self.run(Fixed::<1, 1>, shape, x0, target),
            (2, 1) => self.run(Fixed::<2, 1>, shape, x0, target),
            (3, 1) => self.run(Fixed::<3, 1>, shape, x0, target),
            (4, 1) => self.run(Fixed::<4, 1>, shape, x0, target),
            (2, 2) => self.run(Fixed::<2, 2>, shape, x0, target),
            (4, 2) => self.run(Fixed::<4, 2>, shape, x0, target),
            _ => self.run(Dynamic { n, m }, shape, x0, target),
        }
    }

    fn run<D: Dims>(&mut self, d: D, shape: &QpShape, x0: &[f64], target: &Target) -> Outcome {
        let (n, horizon) = (d.n(), self.horizon);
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
        self.rollout(d, shape);
        self.compute_gz(d, shape);
        for i in 0..self.rows {
            self.s[i] = (self.g[i] - self.gz[i]).max(1.0);
            self.lam[i] = 1.0;
        }

        let settings = self.settings.clone();
        let rows = self.rows as f64;
        for iteration in 0..=settings.max_iter {
            self.compute_gz(d, shape);
            for ((rp, gz), (s, g)) in self
                .rp
                .iter_mut()
                .zip(&self.gz)
                .zip(self.s.iter().zip(&self.g))
            {
                *rp = gz + s - g;
            }
            let dual_scale = self.dual_residual(d, shape);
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
                && self.certify_infeasible(d, shape, target)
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

            // W = λ/s and the predictor's (affine scaling, r_c = s∘λ) t = λ∘r_p/s - λ.
            for ((w, t), ((l, s), rp)) in self
                .w
                .iter_mut()
                .zip(self.t.iter_mut())
                .zip(self.lam.iter().zip(&self.s).zip(&self.rp))
            {
                *w = l / s;
                *t = *w * rp - l;
            }
            if !self.factor(d, shape) {
                return Outcome::without_plan(
                    Status::Failed,
                    iteration + 1,
                    Some("the Riccati recursion lost positive definiteness".to_owned()),
                );
            }

            self.step(d, shape);
            let alpha_aff = self.max_step().min(1.0);
            let mut sigma = 0.0;
            if self.rows > 0 && mu > 0.0 {
                let mut mu_aff = 0.0;
                for ((s, ds), (l, dl)) in self
                    .s
                    .iter()
                    .zip(&self.ds)
                    .zip(self.lam.iter().zip(&self.dlam))
                {
                    mu_aff += (s + alpha_aff * ds) * (l + alpha_aff * dl);
                }
                mu_aff /= rows;
                sigma = (mu_aff / mu).clamp(0.0, 1.0).powi(3);
            }

            // Corrector: r_c = s∘λ + Δs_aff∘Δλ_aff - σμ.
            if self.rows > 0 {
                std::mem::swap(&mut self.ds, &mut self.ds_aff);
                std::mem::swap(&mut self.dlam, &mut self.dlam_aff);
                let target_mu = sigma * mu;
                for ((t, (s, l)), ((ds, dl), rp)) in self
                    .t
                    .iter_mut()
                    .zip(self.s.iter().zip(&self.lam))
                    .zip(self.ds_aff.iter().zip(&self.dlam_aff).zip(&self.rp))
                {
                    let rc = s * l + ds * dl - target_mu;
                    *t = (l * rp - rc) / s;
                }
                self.step(d, shape);
            }
            let fraction = STEP_FRACTION.max(1.0 - mu);
            let alpha = (fraction * self.max_step()).min(1.0);
            let alpha = if self.rows == 0 { 1.0 } else { alpha };

            for (v, dv) in self.v.iter_mut().zip(&self.du) {
                *v += alpha * dv;
            }
            self.rollout(d, shape);
            // Floored, so that the weights λ/s stay finite when a step lands (almost)
            // on the boundary.
            for ((s, ds), (l, dl)) in self
                .s
                .iter_mut()
                .zip(&self.ds)
                .zip(self.lam.iter_mut().zip(&self.dlam))
            {
                *s = (*s + alpha * ds).max(POSITIVE_FLOOR);
                *l = (*l + alpha * dl).max(POSITIVE_FLOOR);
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
    fn rollout<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let horizon = self.horizon;
        let Self { e, v, .. } = &mut *self;

        let (n, m) = (d.n(), d.m());
        for k in 0..horizon {
            let (head, tail) = e.split_at_mut((k + 1) * n);
            let ek = &head[k * n..];
            let next = &mut tail[..n];
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += shape.a[i * n + j] * ek[j];
                }
                for j in 0..m {
                    acc += shape.b[i * m + j] * v[k * m + j];
                }
                next[i] = acc;
            }
        }
    }

    /// `G z` into `gz`.
    fn compute_gz<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let layout = self.row_layout();
        let Self { gz, v, e, .. } = &mut *self;
        apply_g(d, shape, layout, v, e, gz);
    }

    /// `G Δz` into `gdz`, for the step in `du`, `dx`.
    fn compute_gdz<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let layout = self.row_layout();
        let Self { gdz, du, dx, .. } = &mut *self;
        apply_g(d, shape, layout, du, dx, gdz);
    }

    fn row_layout(&self) -> RowLayout {
        RowLayout {
            horizon: self.horizon,
            niu: self.niu,
            nix: self.nix,
            nt: self.nt,
            off_t: self.off_t(),
        }
    }

    /// The costates and the dual residual `r_k` into `rv`; returns the scale of the
    /// terms that make it up (for the relative tolerance).
    fn dual_residual<D: Dims>(&mut self, d: D, shape: &QpShape) -> f64 {
        let horizon = self.horizon;
        let (off_t, niu, nix, nt, first_state_row) = (
            self.off_t(),
            self.niu,
            self.nix,
            self.nt,
            self.horizon * self.niu,
        );
        let Self {
            vec_n,
            vec_n2,
            e,
            lam,
            rv,
            v,
            ..
        } = &mut *self;

        let (n, m, horizon) = (d.n(), d.m(), horizon);
        let mut scale = 0.0f64;
        // ν_{N-1} = P e_N + H'λ_N.
        let e_n = &e[horizon * n..];
        for i in 0..n {
            vec_n[i] = dot(&shape.p[i * n..(i + 1) * n], e_n);
        }
        let o = off_t;
        for r in 0..nt {
            let l = lam[o + r];
            for i in 0..n {
                vec_n[i] += shape.terminal_h_e[r * n + i] * l;
            }
        }
        for k in (0..horizon).rev() {
            // r_k = R v_k + C_k'λ + B'ν_k.
            for a in 0..m {
                let rv_a = dot(&shape.r[a * m..(a + 1) * m], &v[k * m..(k + 1) * m]);
                let mut btn = 0.0;
                for i in 0..n {
                    btn += shape.b[i * m + a] * vec_n[i];
                }
                scale = scale.max(rv_a.abs()).max(btn.abs());
                rv[k * m + a] = rv_a + btn;
            }
            let ou = k * niu;
            for (i, row) in shape.input_rows.iter().enumerate() {
                let l = lam[ou + i];
                rv[k * m + row.index] += if row.upper { l } else { -l };
            }
            if k >= 1 {
                // ν_{k-1} = Q e_k + S_k'λ + A'ν_k.
                let ek = &e[k * n..(k + 1) * n];
                for i in 0..n {
                    let mut acc = dot(&shape.q[i * n..(i + 1) * n], ek);
                    for l in 0..n {
                        acc += shape.a[l * n + i] * vec_n[l];
                    }
                    vec_n2[i] = acc;
                }
                let ox = first_state_row + (k - 1) * nix;
                for (i, row) in shape.state_rows.iter().enumerate() {
                    let l = lam[ox + i];
                    vec_n2[row.index] += if row.upper { l } else { -l };
                }
                std::mem::swap(vec_n, vec_n2);
            }
        }
        scale
    }

    /// The Farkas test of the module docs on the current multipliers.
    fn certify_infeasible<D: Dims>(&mut self, d: D, shape: &QpShape, target: &Target) -> bool {
        let (horizon, rows) = (self.horizon, self.rows);
        let (off_t, niu, nix, nt) = (self.off_t(), self.niu, self.nix, self.nt);
        let Self {
            vec_n,
            vec_n2,
            e,
            lam,
            g,
            ..
        } = &mut *self;

        let (n, m, horizon) = (d.n(), d.m(), horizon);
        let mut magnitude = 0.0;
        // λ'g over the state and terminal rows.
        let mut lam_g = 0.0;
        let first_state_row = horizon * niu;
        for i in first_state_row..rows {
            lam_g += lam[i] * g[i];
            magnitude += (lam[i] * g[i]).abs();
        }
        // μ_{N-1} = H'λ_N.
        vec_n.fill(0.0);
        let o = off_t;
        for r in 0..nt {
            let l = lam[o + r];
            for i in 0..n {
                vec_n[i] += shape.terminal_h_e[r * n + i] * l;
            }
        }
        let mut bound = 0.0;
        let mut lam_max = inf_norm(&lam[first_state_row..]);
        lam_max = lam_max.max(f64::MIN_POSITIVE);
        for k in (0..horizon).rev() {
            for j in 0..m {
                let mut rho = 0.0;
                for i in 0..n {
                    rho += shape.b[i * m + j] * vec_n[i];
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
                        acc += shape.a[l * n + i] * vec_n[l];
                    }
                    vec_n2[i] = acc;
                }
                let ox = first_state_row + (k - 1) * nix;
                for (i, row) in shape.state_rows.iter().enumerate() {
                    let l = lam[ox + i];
                    vec_n2[row.index] += if row.upper { l } else { -l };
                }
                std::mem::swap(vec_n, vec_n2);
            }
        }
        // + μ_0'A e_0.
        let e0 = &e[..n];
        for l in 0..n {
            let ae = dot(&shape.a[l * n..(l + 1) * n], e0);
            bound += vec_n[l] * ae;
            magnitude += (vec_n[l] * ae).abs();
        }
        lam_g < bound - 1e-9 * magnitude - f64::MIN_POSITIVE
    }

    /// Backward Riccati factorization with the barrier weights `w`; `false` if a pivot
    /// is not positive.
    fn factor<D: Dims>(&mut self, d: D, shape: &QpShape) -> bool {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        let (off_t, niu, nix) = (self.off_t(), self.niu, self.nix);
        let first_state_row = horizon * niu;
        // Local slices, so that the compiler sees they do not alias.
        let Self {
            p_next,
            p_cur,
            pa,
            pb,
            bpa,
            acl,
            chol,
            gain,
            vec_m,
            w,
            ..
        } = self;
        let (a, b, q, r) = (
            &shape.a[..n * n],
            &shape.b[..n * m],
            &shape.q[..n * n],
            &shape.r[..m * m],
        );
        let (pa, pb, bpa, acl, vec_m) = (
            &mut pa[..n * n],
            &mut pb[..n * m],
            &mut bpa[..m * n],
            &mut acl[..n * n],
            &mut vec_m[..m],
        );
        // P_N = P + H'WH.
        p_next.copy_from_slice(&shape.p);
        for (h, &wr) in shape
            .terminal_h_e
            .chunks_exact(n)
            .zip(&w[off_t..off_t + self.nt])
        {
            let pn = &mut p_next[..n * n];
            for i in 0..n {
                let whi = wr * h[i];
                for j in 0..n {
                    pn[i * n + j] += whi * h[j];
                }
            }
        }
        for k in (0..horizon).rev() {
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
            // M = R + C'WC + B'PB into the Cholesky slot, B'PA.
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
                        acc += b[l * m + i] * pa[l * n + j];
                    }
                    bpa[i * n + j] = acc;
                }
            }
            let wu = &w[k * niu..(k + 1) * niu];
            for (row, &wi) in shape.input_rows.iter().zip(wu) {
                ck[row.index * m + row.index] += wi;
            }
            if !cholesky(ck, m) {
                return false;
            }
            // K = -M⁻¹ B'PA, column by column.
            let gk = &mut gain[k * m * n..(k + 1) * m * n];
            for j in 0..n {
                for i in 0..m {
                    vec_m[i] = -bpa[i * n + j];
                }
                cholesky_solve(ck, m, vec_m);
                for i in 0..m {
                    gk[i * n + j] = vec_m[i];
                }
            }
            if k == 0 {
                break;
            }
            // P_k = Q + S'WS + (A + BK)'P(A + BK) + K'R̂K (Joseph form: a sum of
            // positive semidefinite terms, so rounding cannot make it indefinite).
            for i in 0..n {
                for j in 0..n {
                    let mut acc = a[i * n + j];
                    for l in 0..m {
                        acc += b[i * m + l] * gk[l * n + j];
                    }
                    acl[i * n + j] = acc;
                }
            }
            for i in 0..n {
                for j in 0..n {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += pn[i * n + l] * acl[l * n + j];
                    }
                    pa[i * n + j] = acc;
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
        true
    }

    /// One Newton step for the linear terms `rv + G't` with the current factorization:
    /// `du`, `dx`, then `dlam = W G Δz + t` and `ds = -r_p - G Δz`.
    fn step<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        let (off_t, niu, nix, nt) = (self.off_t(), self.niu, self.nix, self.nt);
        let first_state_row = horizon * niu;
        {
            let Self {
                lin_u,
                lin_x,
                rv,
                t,
                du,
                dx,
                gain,
                chol,
                vec_n,
                vec_n2,
                vec_m,
                ..
            } = &mut *self;
            let (a, b) = (&shape.a[..n * n], &shape.b[..n * m]);
            // Linear terms.
            lin_u.copy_from_slice(rv);
            lin_x.fill(0.0);
            for k in 0..horizon {
                let tk = &t[k * niu..(k + 1) * niu];
                let lu = &mut lin_u[k * m..(k + 1) * m];
                for (row, &ti) in shape.input_rows.iter().zip(tk) {
                    lu[row.index] += if row.upper { ti } else { -ti };
                }
            }
            for k in 1..horizon {
                let o = first_state_row + (k - 1) * nix;
                let tk = &t[o..o + nix];
                let lx = &mut lin_x[k * n..(k + 1) * n];
                for (row, &ti) in shape.state_rows.iter().zip(tk) {
                    lx[row.index] += if row.upper { ti } else { -ti };
                }
            }
            {
                let lx = &mut lin_x[horizon * n..(horizon + 1) * n];
                for (h, &ti) in shape
                    .terminal_h_e
                    .chunks_exact(n)
                    .zip(&t[off_t..off_t + nt])
                {
                    for i in 0..n {
                        lx[i] += h[i] * ti;
                    }
                }
            }
            // Backward: p = p̂_N; κ_k = -M⁻¹ (r̂_k + B'p); p_k = q̂_k + A'p + K'(r̂_k + B'p).
            // κ_k is kept in du (completed by the forward pass).
            let (p, p2, wm) = (&mut vec_n[..n], &mut vec_n2[..n], &mut vec_m[..m]);
            p.copy_from_slice(&lin_x[horizon * n..(horizon + 1) * n]);
            for k in (0..horizon).rev() {
                let lu = &lin_u[k * m..(k + 1) * m];
                for i in 0..m {
                    let mut acc = lu[i];
                    for l in 0..n {
                        acc += b[l * m + i] * p[l];
                    }
                    wm[i] = acc;
                }
                if k >= 1 {
                    let gk = &gain[k * m * n..(k + 1) * m * n];
                    let lx = &lin_x[k * n..(k + 1) * n];
                    for i in 0..n {
                        let mut acc = lx[i];
                        for l in 0..n {
                            acc += a[l * n + i] * p[l];
                        }
                        for l in 0..m {
                            acc += gk[l * n + i] * wm[l];
                        }
                        p2[i] = acc;
                    }
                    p.copy_from_slice(p2);
                }
                cholesky_solve(&chol[k * m * m..(k + 1) * m * m], m, wm);
                let duk = &mut du[k * m..(k + 1) * m];
                for i in 0..m {
                    duk[i] = -wm[i];
                }
            }
            // Forward: Δe_0 = 0, Δv_k = K_k Δe_k + κ_k, Δe_{k+1} = A Δe_k + B Δv_k.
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
        self.compute_gdz(d, shape);
        for ((dl, ds), ((w, gdz), (t, rp))) in self.dlam.iter_mut().zip(self.ds.iter_mut()).zip(
            self.w
                .iter()
                .zip(&self.gdz)
                .zip(self.t.iter().zip(&self.rp)),
        ) {
            *dl = w * gdz + t;
            *ds = -rp - gdz;
        }
    }

    /// Longest step (possibly above 1) that keeps `s + α Δs` and `λ + α Δλ`
    /// non-negative.
    fn max_step(&self) -> f64 {
        let ratio = |x: &[f64], dx: &[f64]| {
            x.iter()
                .zip(dx)
                .filter(|&(_, &d)| d < 0.0)
                .fold(f64::INFINITY, |acc, (&x, &d)| acc.min(-x / d))
        };
        ratio(&self.s, &self.ds).min(ratio(&self.lam, &self.dlam))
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

/// Where the inequality rows sit: `niu` input rows per stage `0..N`, then `nix` state
/// rows per stage `1..N-1`, then `nt` terminal rows from `off_t`.
#[derive(Debug, Clone, Copy)]
struct RowLayout {
    horizon: usize,
    niu: usize,
    nix: usize,
    nt: usize,
    off_t: usize,
}

/// `G (u, x)` into `out`: the signed bounded entries of the inputs `u` (horizon x m)
/// and states `x` ((horizon + 1) x n), then `H x_N`.
fn apply_g<D: Dims>(
    d: D,
    shape: &QpShape,
    layout: RowLayout,
    u: &[f64],
    x: &[f64],
    out: &mut [f64],
) {
    let RowLayout {
        horizon,
        niu,
        nix,
        nt,
        off_t,
    } = layout;
    let (n, m) = (d.n(), d.m());
    let first_state_row = horizon * niu;
    for k in 0..horizon {
        let o = k * niu;
        for (i, row) in shape.input_rows.iter().enumerate() {
            let value = u[k * m + row.index];
            out[o + i] = if row.upper { value } else { -value };
        }
    }
    for k in 1..horizon {
        let o = first_state_row + (k - 1) * nix;
        for (i, row) in shape.state_rows.iter().enumerate() {
            let value = x[k * n + row.index];
            out[o + i] = if row.upper { value } else { -value };
        }
    }
    let x_n = &x[horizon * n..];
    for r in 0..nt {
        out[off_t + r] = dot(&shape.terminal_h_e[r * n..(r + 1) * n], x_n);
    }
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
