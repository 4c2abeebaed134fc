//! The Farkas test of infeasibility (module docs, "Statuses"): for the multipliers `λ`
//! of the state and terminal rows, the costates `μ_{N-1} = H'λ_N`,
//! `μ_{k-1} = S_k'λ_k + A_k'μ_k` eliminate the states, and no plan is feasible when
//! `λ'g < Σ_k [min_{v_k in the input box} (B_k'μ_k)'v_k + μ_k'c_k] + μ_0'A_0 e_0` by
//! more than rounding (`c_k` the constant term of stage k's dynamics, 0 for a design's
//! QP: the states are `e_{k+1} = A_k e_k + B_k v_k + c_k`, so `λ'G_e e` is the sum of
//! these terms for every plan). It runs stage by stage inside the backward sweep of the dual residual.

// Index loops mirror the formulas above.
#![allow(clippy::needless_range_loop)]

use crate::qp::{QpShape, Target};

use super::dense::Dims;

/// The certificate's sums so far and its costate `μ_k`.
pub(super) struct Certificate<'a> {
    /// `μ_k` and scratch for the next one (n each).
    mu: &'a mut [f64],
    next: &'a mut [f64],
    /// `λ'g` over the state and terminal rows.
    lam_g: f64,
    /// The bound on `λ'g` so far, and whether every input bound it used is finite.
    bound: f64,
    bounded: bool,
    /// The magnitude of the terms of both sides (for the rounding allowance).
    magnitude: f64,
    /// The largest `λ` (a `B'μ` below `1e-14` of it counts as 0).
    lam_floor: f64,
}

impl<'a> Certificate<'a> {
    /// The start at the last stage: `μ_{N-1} = H'λ_N` (`gl_n`, the `e_N` part of `G'λ`),
    /// and `λ'g` over the state and terminal rows (`lam`, `g`).
    #[inline(always)]
    pub(super) fn start(
        mu: &'a mut [f64],
        next: &'a mut [f64],
        gl_n: &[f64],
        lam: &[f64],
        g: &[f64],
    ) -> Self {
        mu.copy_from_slice(gl_n);
        let (mut lam_g, mut magnitude, mut lam_max) = (0.0, 0.0, 0.0f64);
        for (&l, &gi) in lam.iter().zip(g) {
            lam_g += l * gi;
            magnitude += (l * gi).abs();
            lam_max = lam_max.max(l);
        }
        Self {
            mu,
            next,
            lam_g,
            bound: 0.0,
            bounded: true,
            magnitude,
            lam_floor: lam_max.max(f64::MIN_POSITIVE),
        }
    }

    /// Stage `k`'s term of the bound: the minimum of `(B_k'μ_k)'v_k` over the input box.
    #[inline(always)]
    pub(super) fn inputs<D: Dims>(&mut self, d: D, b: &[f64], shape: &QpShape, target: &Target) {
        let (n, m) = (d.n(), d.m());
        for c in 0..m {
            let mut rho = 0.0;
            for i in 0..n {
                rho += b[i * m + c] * self.mu[i];
            }
            if rho.abs() <= 1e-14 * self.lam_floor {
                continue;
            }
            let at = if rho > 0.0 {
                shape.u_min[c] - target.u_r[c]
            } else {
                shape.u_max[c] - target.u_r[c]
            };
            if !at.is_finite() {
                self.bounded = false;
            }
            self.bound += rho * at;
            self.magnitude += (rho * at).abs();
        }
    }

    /// Stage `k`'s constant term `μ_k'c_k` (`c` empty for `c_k = 0`).
    #[inline(always)]
    pub(super) fn offset(&mut self, c: &[f64]) {
        for (&mu, &ci) in self.mu.iter().zip(c) {
            self.bound += mu * ci;
            self.magnitude += (mu * ci).abs();
        }
    }

    /// `μ_{k-1} = S_k'λ_k + A_k'μ_k`, with `S_k'λ_k` the `e_k` part of `G'λ` (`glk`).
    #[inline(always)]
    pub(super) fn costate<D: Dims>(&mut self, d: D, a: &[f64], glk: &[f64]) {
        let n = d.n();
        for i in 0..n {
            let mut acc = glk[i];
            for j in 0..n {
                acc += a[j * n + i] * self.mu[j];
            }
            self.next[i] = acc;
        }
        self.mu.copy_from_slice(self.next);
    }

    /// After stage 0: adds `μ_0'A_0 e_0` and tells whether `λ` certifies infeasibility.
    #[inline(always)]
    pub(super) fn holds<D: Dims>(mut self, d: D, a: &[f64], e0: &[f64]) -> bool {
        if !self.bounded {
            return false;
        }
        let n = d.n();
        for i in 0..n {
            let mut ae = 0.0;
            for j in 0..n {
                ae += a[i * n + j] * e0[j];
            }
            self.bound += self.mu[i] * ae;
            self.magnitude += (self.mu[i] * ae).abs();
        }
        self.lam_g < self.bound - 1e-9 * self.magnitude - f64::MIN_POSITIVE
    }
}
