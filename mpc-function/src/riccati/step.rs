//! The iteration of the Riccati solver: the start (cold or warm), the Mehrotra
//! predictor-corrector loop with its stopping tests, the passes over the rows (update,
//! residual, weights, linear terms; the step in `s` and `λ`) and the step to the boundary.

// Index loops mirror the formulas of the module docs.
#![allow(clippy::needless_range_loop)]

use mpc_protocol::Status;

use crate::qp::{Outcome, QpShape, Target};

use super::data::{RiccatiSolver, WarmStart, gather};
use super::dense::{Dims, LANES, dot_and_inf_norm, inf_norm};
use super::sweep::Sweep;

/// The infeasibility certificate is tested after a step shorter than this (and at the
/// start): a long step makes progress towards feasibility, and on an infeasible QP the
/// steps stay short.
const CERTIFY_BELOW_STEP: f64 = 0.5;

/// Smallest slack of the starting point.
const START_SLACK: f64 = 0.03;

/// Smallest multiplier of a warm start (and the multiplier of a row the other horizon
/// does not have).
const WARM_MULTIPLIER: f64 = 0.01;

/// Smallest value of a slack or multiplier after a step.
const POSITIVE_FLOOR: f64 = 1e-14;

/// Smallest fraction of the step to the boundary of `s >= 0, λ >= 0` that is taken
/// (`1 - μ` once that is larger, so that the last iterations converge quadratically).
const STEP_FRACTION: f64 = 0.99;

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

impl RiccatiSolver {
    /// The iteration of the module docs from the start (cold, or from `warm`) to a
    /// status.
    pub(super) fn run<D: Dims>(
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
            let stage = shape.stages.at(k);
            for i in 0..n {
                let mut acc = 0.0;
                for l in 0..n {
                    acc += stage.a[i * n + l] * e[k * n + l];
                }
                for l in 0..m {
                    acc += stage.b[i * m + l] * v[k * m + l];
                }
                if let Some(c) = stage.c.get(i) {
                    acc += c;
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
        // `s'λ` of the iteration before: a gap that stopped falling may be the floor's.
        let mut last_gap = f64::INFINITY;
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
                && (sums.gap <= settings.tol_gap
                    || (sums.gap > 0.5 * last_gap && self.gap_off_floor() <= settings.tol_gap))
            {
                return self.finish(shape, x0, target, iteration);
            }
            last_gap = sums.gap;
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

    /// `s'λ` over the rows whose slack and multiplier are both above
    /// [`POSITIVE_FLOOR`]: a row with either at the floor is complementary to the floor,
    /// the solver's zero (an active row of a QP with a large multiplier keeps
    /// `s λ = 10⁻¹⁴ λ` above `tol_gap` once `λ` passes `10⁵`, and would never stop).
    /// Summed only once the gap stopped falling (to more than half the iteration
    /// before's) with both residuals converged: on every iteration that has them, the
    /// pass cost the linear request 3 % more instructions.
    fn gap_off_floor(&self) -> f64 {
        self.s[..self.rows]
            .iter()
            .zip(&self.lam[..self.rows])
            .filter(|&(&s, &l)| s > POSITIVE_FLOOR && l > POSITIVE_FLOOR)
            .map(|(&s, &l)| s * l)
            .sum()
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
        let rows = [s, lam, ds, dlam, inv_s, inv_lam];
        // `Σ Δs Δλ` is the predictor's only (for `μ_aff`).
        if predictor {
            step_sums::<true>(rows, cap)
        } else {
            step_sums::<false>(rows, cap)
        }
    }
}

/// The longest step up to `cap` that keeps `s + α Δs` and `λ + α Δλ` non-negative, and
/// `Σ s Δλ + λ Δs` and (with `SQUARE`, else 0) `Σ Δs Δλ`, from equally long
/// `[s, λ, Δs, Δλ, 1/s, 1/λ]`.
///
/// A row bounds the step by `s / -Δs` where `Δs < 0`, so the longest step is
/// `1 / max(-Δs/s, -Δλ/λ)` over the rows (the reciprocals are those of the iteration, so
/// no division per row). That maximum and the sums have no branch and are taken in
/// [`LANES`] independent accumulators, so the loop vectorizes.
fn step_sums<const SQUARE: bool>(rows: [&[f64]; 6], cap: f64) -> StepSums {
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
            if SQUARE {
                square[k] += ds[k] * dl[k];
            }
            ratio[k] = max(max(ratio[k], -ds[k] * is[k]), -dl[k] * il[k]);
        }
    }
    let full = s.len() / LANES * LANES;
    for i in full..s.len() {
        cross[0] += s[i] * dlam[i] + lam[i] * ds[i];
        if SQUARE {
            square[0] += ds[i] * dlam[i];
        }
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
