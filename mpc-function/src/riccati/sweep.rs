//! The backward sweeps over the stages and the forward solve of the Riccati solver: the
//! costates with the dual residual (and the certificate of [`super::certificate`]), the
//! Riccati factorization with the barrier weights, and the backward and forward halves of
//! a Newton step. One sweep does any of them stage by stage, so that their independent
//! recursions overlap (module docs, "Cost per iteration"); each stage's part is a function
//! of its own, inlined into the sweep.

// The dense kernels index small row-major matrices by row and column; index loops mirror
// the formulas of the module docs.
#![allow(clippy::needless_range_loop)]

use crate::qp::{BoundRow, QpShape, Target};

use super::certificate::Certificate;
use super::data::RiccatiSolver;
use super::dense::{Dims, cholesky, cholesky_solve, cholesky_solve_rows};

/// What a backward sweep over the stages does ([`RiccatiSolver::sweep`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Sweep {
    pub(super) dual: bool,
    pub(super) certify: bool,
    pub(super) factor: bool,
    pub(super) solve: bool,
}

impl Sweep {
    /// The backward half of a step with the current factorization.
    pub(super) const SOLVE: Self = Self {
        dual: false,
        certify: false,
        factor: false,
        solve: true,
    };
}

/// What the backward pass of the dual residual returns.
#[derive(Debug, Clone, Copy)]
pub(super) struct DualSums {
    /// `‖r‖∞` and the scale of its terms (for the relative tolerance).
    pub(super) rv_inf: f64,
    pub(super) scale: f64,
    /// Whether the multipliers certify infeasibility (computed only when asked).
    pub(super) certified: bool,
}

/// The data of one stage: its dynamics `A_k`, `B_k`, `c_k` and its cost: the design's
/// `Q`, `R`, or its own `Q_k`, `R_k` with the cross term `S_k` and the linear terms `q_k`,
/// `r_k` ([`crate::qp::StageCost`]).
#[derive(Clone, Copy)]
struct Model<'a> {
    a: &'a [f64],
    b: &'a [f64],
    /// `c_k`, or empty for 0.
    c: &'a [f64],
    q: &'a [f64],
    r: &'a [f64],
    /// `S_k` (m x n), `q_k` (n), `r_k` (m); all empty for the design's cost.
    s: &'a [f64],
    ql: &'a [f64],
    rl: &'a [f64],
}

/// The dual recursion: the costate `ν_k` (and scratch), and the sums of `r`.
struct Dual<'a> {
    nu: &'a mut [f64],
    next: &'a mut [f64],
    rv_inf: f64,
    scale: f64,
}

impl Dual<'_> {
    /// `ν_{N-1} = P e_N + H'λ_N` (`gl_n`, the `e_N` part of `G'λ`).
    #[inline(always)]
    fn start<D: Dims>(&mut self, d: D, p: &[f64], e_n: &[f64], gl_n: &[f64]) {
        let n = d.n();
        for i in 0..n {
            let mut acc = gl_n[i];
            for j in 0..n {
                acc += p[i * n + j] * e_n[j];
            }
            self.nu[i] = acc;
        }
    }

    /// `r_k = R v_k + C_k'λ_k + B_k'ν_k` (`glv`, the `v_k` part of `G'λ`; with a stage
    /// cost of its own, `R_k v_k + S_k e_k + r_k` in place of `R v_k`) into `rv` and added
    /// to `lin` (the `v_k` parts of the dual residual and the step's linear terms).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn residual<D: Dims>(
        &mut self,
        d: D,
        model: Model<'_>,
        (vk, ek): (&[f64], &[f64]),
        glv: &[f64],
        rv: &mut [f64],
        lin: &mut [f64],
    ) {
        let (n, m) = (d.n(), d.m());
        for c in 0..m {
            let mut rvc = 0.0;
            for j in 0..m {
                rvc += model.r[c * m + j] * vk[j];
            }
            if !model.s.is_empty() {
                for j in 0..n {
                    rvc += model.s[c * n + j] * ek[j];
                }
                rvc += model.rl[c];
            }
            let mut btn = 0.0;
            for i in 0..n {
                btn += model.b[i * m + c] * self.nu[i];
            }
            self.scale = self.scale.max(rvc.abs()).max(btn.abs());
            let res = rvc + btn + glv[c];
            self.rv_inf = self.rv_inf.max(res.abs());
            rv[c] = res;
            lin[c] += res;
        }
    }

    /// `ν_{k-1} = Q e_k + S_k'λ_k + A_k'ν_k` (`glk`, the `e_k` part of `G'λ`; with a
    /// stage cost of its own, `Q_k e_k + S_k'v_k + q_k` in place of `Q e_k`), `k >= 1`.
    #[inline(always)]
    fn costate<D: Dims>(
        &mut self,
        d: D,
        model: Model<'_>,
        (vk, ek): (&[f64], &[f64]),
        glk: &[f64],
    ) {
        let (n, m) = (d.n(), d.m());
        for i in 0..n {
            let mut acc = glk[i];
            for j in 0..n {
                acc += model.q[i * n + j] * ek[j] + model.a[j * n + i] * self.nu[j];
            }
            if !model.s.is_empty() {
                for l in 0..m {
                    acc += model.s[l * n + i] * vk[l];
                }
                acc += model.ql[i];
            }
            self.next[i] = acc;
        }
        self.nu.copy_from_slice(self.next);
    }
}

/// The Riccati factorization's cost-to-go `P_{k+1}` (and the buffer of `P_k`) and its
/// scratch products.
struct Factor<'a> {
    p_next: &'a mut Vec<f64>,
    p_cur: &'a mut Vec<f64>,
    pa: &'a mut [f64],
    pb: &'a mut [f64],
    bpa: &'a mut [f64],
    acl: &'a mut [f64],
}

impl Factor<'_> {
    /// `P_N = P + H'WH`: the upper triangle summed from the products `h_i h_j` of each
    /// terminal row (`hh`) with its weight (`w`), in `p_cur` (which the first stage
    /// overwrites), then added to `P` and mirrored.
    #[inline(always)]
    fn terminal(&mut self, n: usize, p: &[f64], hh: &[f64], w: &[f64]) {
        let nup = n * (n + 1) / 2;
        let acc = &mut self.p_cur[..nup];
        acc.fill(0.0);
        for (hh, &wr) in hh.chunks_exact(nup).zip(w) {
            for (a, &h) in acc.iter_mut().zip(hh) {
                *a += wr * h;
            }
        }
        let pn = &mut self.p_next[..n * n];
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

    /// Stage `k`'s factor: `M_k = R + C_k'WC_k + B_k'P_{k+1}B_k` (its Cholesky factor into
    /// `ck`) and `K_k = -M_k⁻¹ B_k'P_{k+1}A_k` (into `gk`), with `P_{k+1}A_k` and
    /// `P_{k+1}B_k` kept for [`Self::cost_to_go`]. `false` if a pivot is not positive.
    #[inline(always)]
    fn stage<D: Dims>(
        &mut self,
        d: D,
        model: Model<'_>,
        input_rows: &[BoundRow],
        wu: &[f64],
        ck: &mut [f64],
        gk: &mut [f64],
    ) -> bool {
        let (n, m) = (d.n(), d.m());
        let Model { a, b, r, .. } = model;
        let (pa, pb, bpa) = (&mut *self.pa, &mut *self.pb, &mut *self.bpa);
        debug_assert!(model.s.is_empty() || model.s.len() == m * n);
        let pn = &self.p_next[..n * n];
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
        for (row, &wi) in input_rows.iter().zip(wu) {
            ck[row.index * m + row.index] += wi;
        }
        // With a cross term, L = S + B'PA in place of B'PA.
        for (x, &sv) in bpa.iter_mut().zip(model.s) {
            *x += sv;
        }
        if !cholesky(ck, m) {
            return false;
        }
        // K = -M⁻¹ B'PA, all columns at once.
        for (g, x) in gk.iter_mut().zip(bpa.iter()) {
            *g = -x;
        }
        cholesky_solve_rows(ck, m, n, gk);
        true
    }

    /// `P_k = Q + S_k'WS_k + (A_k + B_kK_k)'P_{k+1}(A_k + B_kK_k) + K_k'R̂_kK_k` (Joseph
    /// form: a sum of positive semidefinite terms, so rounding cannot make it indefinite;
    /// with a cross term `S_k`, plus `S_k'K_k + K_k'S_k`, and the sum is
    /// `[I; K]'[Q̂ S'; S R̂][I; K]`),
    /// with `P_{k+1}(A_k + B_kK_k) = PA + PB K_k`; then `P_k` becomes `P_{k+1}` of the stage
    /// before. `wu`, `ws` are the weights of stage k's input and state rows.
    #[inline(always)]
    fn cost_to_go<D: Dims>(
        &mut self,
        d: D,
        model: Model<'_>,
        shape: &QpShape,
        (wu, ws): (&[f64], &[f64]),
        gk: &[f64],
    ) {
        let (n, m) = (d.n(), d.m());
        let Model { a, b, q, r, .. } = model;
        let (pa, pb, bpa, acl) = (&mut *self.pa, &*self.pb, &mut *self.bpa, &mut *self.acl);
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
        // With a cross term: bpa := R̂K + S (for K'S), and S'K below.
        let s = model.s;
        for (x, &sv) in bpa.iter_mut().zip(s) {
            *x += sv;
        }
        let pc = &mut self.p_cur[..n * n];
        for i in 0..n {
            for j in i..n {
                let mut acc = q[i * n + j];
                for l in 0..n {
                    acc += acl[l * n + i] * pa[l * n + j];
                }
                for l in 0..m {
                    acc += gk[l * n + i] * bpa[l * n + j];
                }
                if !s.is_empty() {
                    for l in 0..m {
                        acc += s[l * n + i] * gk[l * n + j];
                    }
                }
                pc[i * n + j] = acc;
                pc[j * n + i] = acc;
            }
        }
        for (row, &wi) in shape.state_rows.iter().zip(ws) {
            pc[row.index * n + row.index] += wi;
        }
        std::mem::swap(self.p_next, self.p_cur);
    }
}

/// The backward solve: `p_{k+1}` (and scratch) and the `m`-vector `r̂_k + B_k'p_{k+1}`.
struct BackSolve<'a> {
    p: &'a mut [f64],
    next: &'a mut [f64],
    wm: &'a mut [f64],
}

impl BackSolve<'_> {
    /// Stage `k`: `κ_k = -M_k⁻¹ (r̂_k + B_k'p_{k+1})` into `duk`, and for `k >= 1` (`lx`
    /// given) `p_k = q̂_k + A_k'p_{k+1} + K_k'(r̂_k + B_k'p_{k+1})`; `lu`, `lx` are the
    /// linear terms `r̂_k`, `q̂_k`, and `(gk, ck)` the stage's factor.
    #[inline(always)]
    fn stage<D: Dims>(
        &mut self,
        d: D,
        model: Model<'_>,
        lu: &[f64],
        lx: Option<&[f64]>,
        (gk, ck): (&[f64], &[f64]),
        duk: &mut [f64],
    ) {
        let (n, m) = (d.n(), d.m());
        let Model { a, b, .. } = model;
        let (sp, wm) = (&mut *self.p, &mut *self.wm);
        for i in 0..m {
            let mut acc = lu[i];
            for l in 0..n {
                acc += b[l * m + i] * sp[l];
            }
            wm[i] = acc;
        }
        if let Some(lx) = lx {
            for i in 0..n {
                let mut acc = lx[i];
                for l in 0..n {
                    acc += a[l * n + i] * sp[l];
                }
                for l in 0..m {
                    acc += gk[l * n + i] * wm[l];
                }
                self.next[i] = acc;
            }
            sp.copy_from_slice(self.next);
        }
        cholesky_solve(ck, m, wm);
        for i in 0..m {
            duk[i] = -wm[i];
        }
    }
}

impl RiccatiSolver {
    /// One backward sweep over the stages doing any of (in this order at each stage, so
    /// that the independent recursions overlap when they run together):
    ///
    /// - `dual`: the costates and the dual residual `r_k` (into `rv`, and added to the
    ///   `v` part of `lin`), and when `certify`, the Farkas test of the module docs on `λ`
    ///   ([`Certificate`]);
    /// - `factor`: the Riccati factorization with the barrier weights `w` (`K_k` and the
    ///   Cholesky factor of `M_k`);
    /// - `solve`: the backward half of the step for the linear terms in `lin`
    ///   (`κ_k` into the `v` part of `dz`, completed by [`Self::forward`]).
    ///
    /// Returns the dual sums (zero unless `dual`) and `false` if a pivot is not positive
    /// (the factorization and the solve stop there; the dual recursion runs to the end).
    pub(super) fn sweep<D: Dims>(
        &mut self,
        d: D,
        shape: &QpShape,
        target: &Target,
        sweep: Sweep,
    ) -> (DualSums, bool) {
        // Stage costs of their own (a sequential QP's) are a separate instance of the
        // sweep, so that a design's QP runs the loops without their terms.
        if shape.stages.has_costs() {
            self.sweep_with::<D, true>(d, shape, target, sweep)
        } else {
            self.sweep_with::<D, false>(d, shape, target, sweep)
        }
    }

    /// [`Self::sweep`], with stage costs of their own read only when `COSTS`.
    fn sweep_with<D: Dims, const COSTS: bool>(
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
        // Local slices, so that the compiler sees they do not alias.
        let Self {
            vec_n,
            vec_n2,
            cert_mu,
            cert_next,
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
            costates: costates_out,
            keep_costates,
            ..
        } = &mut *self;
        let keep_costates = *keep_costates;
        let (q, r) = (&shape.q[..n * n], &shape.r[..m * m]);
        let model = |k: usize| {
            let stage = shape.stages.at(k);
            let (q, r, s, ql, rl) = match &stage.cost {
                Some(c) if COSTS => (&c.q[..], &c.r[..], &c.s[..], &c.ql[..], &c.rl[..]),
                _ => (q, r, &[][..], &[][..], &[][..]),
            };
            Model {
                a: &stage.a[..n * n],
                b: &stage.b[..n * m],
                c: &stage.c,
                q,
                r,
                s,
                ql,
                rl,
            }
        };
        let (v, e) = z.split_at(horizon * m);
        let (glam_v, glam_e) = glam.split_at(horizon * m);
        let (lin_u, lin_x) = lin.split_at_mut(horizon * m);
        let du = &mut dz[..horizon * m];
        let gl_n = &glam_e[horizon * n..(horizon + 1) * n];
        let mut costates = Dual {
            nu: &mut vec_n[..n],
            next: &mut vec_n2[..n],
            rv_inf: 0.0,
            scale: 0.0,
        };
        if dual {
            let e_n = &e[horizon * n..(horizon + 1) * n];
            costates.start(d, &shape.p[..n * n], e_n, gl_n);
        }
        let mut certificate = (dual && certify).then(|| {
            let (lam, g) = (&lam[first_state_row..], &g[first_state_row..]);
            Certificate::start(&mut cert_mu[..n], &mut cert_next[..n], gl_n, lam, g)
        });
        let mut factors = Factor {
            p_next,
            p_cur,
            pa: &mut pa[..n * n],
            pb: &mut pb[..n * m],
            bpa: &mut bpa[..m * n],
            acl: &mut acl[..n * n],
        };
        if factor {
            factors.terminal(n, &shape.p[..n * n], terminal_hh, &w[nbox..]);
        }
        let mut back = BackSolve {
            p: &mut sol_p[..n],
            next: &mut sol_p2[..n],
            wm: &mut vec_m[..m],
        };
        if solve {
            back.p
                .copy_from_slice(&lin_x[horizon * n..(horizon + 1) * n]);
        }
        let mut ok = true;
        for k in (0..horizon).rev() {
            let model = model(k);
            let (um, un) = (k * m..(k + 1) * m, k * n..(k + 1) * n);
            if dual {
                let (rv_k, lin_k) = (&mut rv[um.clone()], &mut lin_u[um.clone()]);
                if keep_costates {
                    costates_out[un.clone()].copy_from_slice(costates.nu);
                }
                let vk_ek = (&v[um.clone()], &e[un.clone()]);
                costates.residual(d, model, vk_ek, &glam_v[um.clone()], rv_k, lin_k);
                if let Some(c) = certificate.as_mut() {
                    c.inputs(d, model.b, shape, target);
                    c.offset(model.c);
                }
                if k >= 1 {
                    let vk_ek = (&v[um.clone()], &e[un.clone()]);
                    costates.costate(d, model, vk_ek, &glam_e[un.clone()]);
                    if let Some(c) = certificate.as_mut() {
                        c.costate(d, model.a, &glam_e[un.clone()]);
                    }
                }
            }
            let (gk, ck) = (k * m * n..(k + 1) * m * n, k * m * m..(k + 1) * m * m);
            if factor {
                let wu = &w[k * niu..(k + 1) * niu];
                let (c, gn) = (&mut chol[ck.clone()], &mut gain[gk.clone()]);
                if !factors.stage(d, model, &shape.input_rows, wu, c, gn) {
                    ok = false;
                    factor = false;
                }
            }
            if factor && k >= 1 {
                let wu = &w[k * niu..(k + 1) * niu];
                let ws = &w[first_state_row + (k - 1) * nix..first_state_row + k * nix];
                factors.cost_to_go(d, model, shape, (wu, ws), &gain[gk.clone()]);
            }
            if solve && ok {
                let lx = (k >= 1).then(|| &lin_x[un.clone()]);
                let factor_k = (&gain[gk], &chol[ck]);
                back.stage(d, model, &lin_u[um.clone()], lx, factor_k, &mut du[um]);
            }
        }
        let certified = certificate.is_some_and(|c| c.holds(d, model(0).a, &e[..n]));
        let sums = DualSums {
            rv_inf: costates.rv_inf,
            scale: costates.scale,
            certified,
        };
        (sums, ok)
    }

    /// The forward half of the step (after a [`Self::sweep`] with `solve`):
    /// `Δv_k = K_k Δe_k + κ_k`, `Δe_{k+1} = A_k Δe_k + B_k Δv_k` from `Δe_0 = 0`.
    pub(super) fn forward<D: Dims>(&mut self, d: D, shape: &QpShape) {
        let (n, m, horizon) = (d.n(), d.m(), self.horizon);
        let Self { dz, gain, .. } = &mut *self;
        let (du, dx) = dz.split_at_mut(horizon * m);
        dx[..n].fill(0.0);
        for k in 0..horizon {
            let stage = shape.stages.at(k);
            let (a, b) = (&stage.a[..n * n], &stage.b[..n * m]);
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
