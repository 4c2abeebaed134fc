//! The fast path of one sample `x+ = F(x, u)`: its value, its Jacobians and the
//! weighted Hessian of its rows, from [`crate::tape`]s of `f` and of its derivatives,
//! with the integrator's chain rule applied to numbers. The nonlinear MPC linearizes
//! every stage of every iteration with it; [`Dynamics::step`] and
//! [`Dynamics::step_hessian_dual`] (dual numbers through the same arithmetic) are the
//! reference it is tested against.
//!
//! # The derivatives of one sample
//!
//! Write `z = (x, u)` (`p = n + m` variables) and let the integrator evaluate `f` at the
//! points `P_e = (Y_e, u)`, `e = 1..E` (`E = 4 substeps` for RK4, `substeps` for Euler),
//! each `Y_e` the sub-step's start `X` plus a multiple of the previous evaluation's
//! `k`. Everything the integrator does between evaluations is linear, so:
//!
//! - **Forward (Jacobians).** With `S_X = dX/dz` (starting at `[I 0]`) and
//!   `S_Y = dY_e/dz` formed by the same linear combinations as `Y_e`, each evaluation
//!   gives `S_k = J_x(P_e) S_Y + [0 J_u(P_e)]`; the sub-step's end combines the `S_k`
//!   as it combines the `k`. `[A B] = S_X` at the end.
//! - **Backward (adjoints).** For weights `w` (the Lagrangian's multipliers of the
//!   sample's rows), `μ_e = ∂(w'F)/∂k_e` by the reverse of the same combinations: from
//!   `a = w` at the end, per RK4 sub-step `μ_4 = h/6 a`, `μ_3 = h/3 a + h J_x,4' μ_4`,
//!   `μ_2 = h/3 a + h/2 J_x,3' μ_3`, `μ_1 = h/6 a + h/2 J_x,2' μ_2`, and the start's
//!   `a ← a + Σ_e J_x,e' μ_e` (Euler: `μ_1 = h a`, `a ← a + J_x,1' μ_1`).
//! - **Curvature.** The only curvature is `f`'s, so
//!   `∇²(w'F) = Σ_e T_e' (Σ_i μ_{e,i} ∇²f_i(P_e)) T_e` with `T_e = dP_e/dz = [S_Y; 0 I]`:
//!   a second-order perturbation of `z` enters every later value through first-order
//!   maps only, which the adjoints already are.
//!
//! The tapes hold `f`, the entries of `J = ∂f/∂z` and the entries `j <= k` of each
//! `∇²f_i` that are not zero by their structure; on the ball and beam three of the
//! thirty are not.

// Index loops, as the chain rule is written.
#![allow(clippy::needless_range_loop)]

use crate::dynamics::{Dynamics, Method};

/// Reusable buffers for [`Dynamics::step_in`] and [`Dynamics::linearize_in`]: made once
/// by [`Dynamics::workspace`], so that a sample allocates nothing.
#[derive(Debug, Clone)]
pub struct Workspace {
    value_slots: Vec<f64>,
    derivative_slots: Vec<f64>,
    vars: Vec<f64>,
    probe: Vec<f64>,
    k: [Vec<f64>; 4],
    /// Per evaluation: the entries of `J(P_e)` that are not zero by structure, `S_Y`
    /// (n x p), the Hessian entries.
    jac: Vec<f64>,
    sens: Vec<f64>,
    hess: Vec<f64>,
    /// `S_X` and the four `S_k` (n x p each).
    sx: Vec<f64>,
    sk: [Vec<f64>; 4],
    adjoint: Vec<f64>,
    adjoint_out: Vec<f64>,
    y: Vec<f64>,
    mu: Vec<f64>,
    out_f: Vec<f64>,
    out_ab: Vec<f64>,
    out_hessian: Vec<f64>,
}

/// One sample with its derivatives, in a [`Workspace`] ([`Dynamics::linearize_in`]).
#[derive(Debug, Clone, Copy)]
pub struct Linearization<'w> {
    /// `F(x, u)` (deviations), n entries.
    pub f: &'w [f64],
    /// `[A B] = [dF/dx dF/du]`, row-major n x (n + m).
    pub ab: &'w [f64],
    /// `Σ_i w_i ∇²F_i` over `(x, u)`, row-major (n + m) x (n + m), states first; `None`
    /// when no weights were given or the spec has more than
    /// [`Dynamics::MAX_HESSIAN_VARIABLES`] variables.
    pub weighted_hessian: Option<&'w [f64]>,
}

impl Dynamics {
    /// Buffers for [`Self::step_in`] and [`Self::linearize_in`].
    #[must_use]
    pub fn workspace(&self) -> Workspace {
        let c = self.compiled();
        let (n, p) = (c.n, c.p);
        let evals = self.evaluations();
        Workspace {
            value_slots: c.value.new_slots(),
            derivative_slots: c.derivatives.new_slots(),
            vars: vec![0.0; p],
            probe: vec![0.0; p],
            k: std::array::from_fn(|_| vec![0.0; n]),
            jac: vec![0.0; evals * c.jacobian.len()],
            sens: vec![0.0; evals * n * p],
            hess: vec![0.0; evals * c.hessian.len()],
            sx: vec![0.0; n * p],
            sk: std::array::from_fn(|_| vec![0.0; n * p]),
            adjoint: vec![0.0; n],
            adjoint_out: vec![0.0; n],
            y: vec![0.0; n],
            mu: vec![0.0; evals * n],
            out_f: vec![0.0; n],
            out_ab: vec![0.0; n * p],
            out_hessian: vec![0.0; p * p],
        }
    }

    /// How many times one sample evaluates `f`.
    fn evaluations(&self) -> usize {
        let s = self.integrator().substeps as usize;
        match self.integrator().method {
            Method::Rk4 => 4 * s,
            Method::Euler => s,
        }
    }

    /// `F(x, u)` (deviations) from the tape of `f`: the same bits as
    /// [`Self::step`]`::<f64>` (module docs of [`crate::tape`]), without allocating.
    pub fn step_in<'w>(&self, ws: &'w mut Workspace, x: &[f64], u: &[f64]) -> &'w [f64] {
        let c = self.compiled();
        let n = c.n;
        let (x_op, u_op) = self.operating_point();
        let steps = self.integrator().substeps.max(1);
        let h = self.dt() / f64::from(steps);
        for i in 0..n {
            ws.vars[i] = x[i] + x_op[i];
        }
        for j in 0..c.p - n {
            ws.vars[n + j] = u[j] + u_op[j];
        }
        ws.probe.copy_from_slice(&ws.vars);
        let rhs = |ws_slots: &mut Vec<f64>, point: &[f64], out: &mut [f64]| {
            c.value.eval(point, ws_slots);
            for (o, &s) in out.iter_mut().zip(&c.value_out) {
                *o = ws_slots[s as usize];
            }
        };
        for _ in 0..steps {
            let [k1, k2, k3, k4] = &mut ws.k;
            match self.integrator().method {
                Method::Euler => {
                    rhs(&mut ws.value_slots, &ws.vars, k1);
                    for i in 0..n {
                        ws.vars[i] += h * k1[i];
                    }
                }
                Method::Rk4 => {
                    rhs(&mut ws.value_slots, &ws.vars, k1);
                    for i in 0..n {
                        ws.probe[i] = ws.vars[i] + (h / 2.0) * k1[i];
                    }
                    rhs(&mut ws.value_slots, &ws.probe, k2);
                    for i in 0..n {
                        ws.probe[i] = ws.vars[i] + (h / 2.0) * k2[i];
                    }
                    rhs(&mut ws.value_slots, &ws.probe, k3);
                    for i in 0..n {
                        ws.probe[i] = ws.vars[i] + h * k3[i];
                    }
                    rhs(&mut ws.value_slots, &ws.probe, k4);
                    for i in 0..n {
                        ws.vars[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                    }
                }
            }
        }
        for i in 0..n {
            ws.out_f[i] = ws.vars[i] - x_op[i];
        }
        &ws.out_f
    }

    /// `F(x, u)`, `[A B]` and, with weights `w` (n entries), `Σ_i w_i ∇²F_i`, exact, by
    /// the chain rule of the module docs; the value is the same bits as
    /// [`Self::step_in`]'s.
    ///
    /// # Panics
    ///
    /// When `x`, `u` or `w` do not have `n`, `m`, `n` entries.
    pub fn linearize_in<'w>(
        &self,
        ws: &'w mut Workspace,
        x: &[f64],
        u: &[f64],
        w: Option<&[f64]>,
    ) -> Linearization<'w> {
        let c = self.compiled();
        // The common small sizes as constants, so that the loops over rows of length
        // `p` are unrolled and their bounds checks hoisted: on the ball and beam one
        // sample with its Hessian took 36 500 instructions (callgrind) with the sizes
        // read at run time, 27 700 with them constant.
        match (c.n, c.p) {
            (2, 3) => self.linearize_sized::<2, 3>(ws, x, u, w),
            (3, 4) => self.linearize_sized::<3, 4>(ws, x, u, w),
            (4, 5) => self.linearize_sized::<4, 5>(ws, x, u, w),
            (4, 6) => self.linearize_sized::<4, 6>(ws, x, u, w),
            _ => self.linearize_sized::<0, 0>(ws, x, u, w),
        }
    }

    /// [`Self::linearize_in`] for `N` states and `P` variables, `0` for the spec's sizes
    /// at run time.
    fn linearize_sized<'w, const N: usize, const P: usize>(
        &self,
        ws: &'w mut Workspace,
        x: &[f64],
        u: &[f64],
        w: Option<&[f64]>,
    ) -> Linearization<'w> {
        let c = self.compiled();
        let (n, p) = c.sizes::<N, P>();
        assert!(
            x.len() == n && u.len() == p - n,
            "x and u of the spec's sizes"
        );
        let (x_op, u_op) = self.operating_point();
        let steps = self.integrator().substeps.max(1);
        let h = self.dt() / f64::from(steps);
        let rk4 = self.integrator().method == Method::Rk4;
        for i in 0..n {
            ws.vars[i] = x[i] + x_op[i];
        }
        for j in 0..p - n {
            ws.vars[n + j] = u[j] + u_op[j];
        }
        ws.probe.copy_from_slice(&ws.vars);
        ws.sx.fill(0.0);
        for i in 0..n {
            ws.sx[i * p + i] = 1.0;
        }
        let per = n * p;
        let nh = c.hessian.len();
        let mut e = 0;
        for _ in 0..steps {
            // (the probe's coefficient on the previous k, that k's index) per evaluation
            let plan: &[(f64, usize)] = if rk4 {
                &[(0.0, 0), (h / 2.0, 0), (h / 2.0, 1), (h, 2)]
            } else {
                &[(0.0, 0)]
            };
            for (stage, &(coef, prev)) in plan.iter().enumerate() {
                // Y_e and S_Y
                let sens = &mut ws.sens[e * per..(e + 1) * per];
                if stage == 0 {
                    sens.copy_from_slice(&ws.sx[..per]);
                } else {
                    for i in 0..n {
                        ws.probe[i] = ws.vars[i] + coef * ws.k[prev][i];
                    }
                    let from = ws.sx[..per].iter().zip(&ws.sk[prev][..per]);
                    for (s, (&a, &b)) in sens.iter_mut().zip(from) {
                        *s = a + coef * b;
                    }
                }
                let point = if stage == 0 { &ws.vars } else { &ws.probe };
                c.derivatives.eval(point, &mut ws.derivative_slots);
                let slots = &ws.derivative_slots;
                let nj = c.jacobian.len();
                let jac = &mut ws.jac[e * nj..(e + 1) * nj];
                for (j, &(_, _, s)) in jac.iter_mut().zip(&c.jacobian) {
                    *j = slots[s as usize];
                }
                for (hv, &(_, _, _, s)) in ws.hess[e * nh..(e + 1) * nh].iter_mut().zip(&c.hessian)
                {
                    *hv = slots[s as usize];
                }
                for i in 0..n {
                    ws.k[stage][i] = slots[c.f_out[i] as usize];
                }
                // S_k = J_x S_Y + [0 J_u], over J's entries that are not zero
                let sk = &mut ws.sk[stage][..per];
                sk.fill(0.0);
                for (&v, &(i, j, _)) in jac.iter().zip(&c.jacobian) {
                    let row = &mut sk[i * p..][..p];
                    if j < n {
                        for (d, &s) in row.iter_mut().zip(&sens[j * p..][..p]) {
                            *d += v * s;
                        }
                    } else {
                        row[j] += v;
                    }
                }
                e += 1;
            }
            let [k1, k2, k3, k4] = &ws.k;
            if rk4 {
                for i in 0..n {
                    ws.vars[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                let [s1, s2, s3, s4] = &ws.sk;
                let sums = s1[..per]
                    .iter()
                    .zip(&s2[..per])
                    .zip(&s3[..per])
                    .zip(&s4[..per]);
                for (x, (((&a, &b), &c), &d)) in ws.sx[..per].iter_mut().zip(sums) {
                    *x += (h / 6.0) * (a + 2.0 * b + 2.0 * c + d);
                }
            } else {
                for i in 0..n {
                    ws.vars[i] += h * k1[i];
                }
                for (x, &a) in ws.sx[..per].iter_mut().zip(&ws.sk[0][..per]) {
                    *x += h * a;
                }
            }
        }
        for i in 0..n {
            ws.out_f[i] = ws.vars[i] - x_op[i];
        }
        ws.out_ab.copy_from_slice(&ws.sx);
        let weighted_hessian = match w {
            Some(w) if c.has_hessian => {
                assert_eq!(w.len(), n, "one weight per state");
                self.curvature::<N, P>(ws, w, h, rk4);
                Some(&ws.out_hessian[..])
            }
            _ => None,
        };
        Linearization {
            f: &ws.out_f,
            ab: &ws.out_ab,
            weighted_hessian,
        }
    }

    /// The backward pass and the curvature sum of the module docs, into `out_hessian`.
    fn curvature<const N: usize, const P: usize>(
        &self,
        ws: &mut Workspace,
        w: &[f64],
        h: f64,
        rk4: bool,
    ) {
        let c = self.compiled();
        let (n, p) = c.sizes::<N, P>();
        let per = n * p;
        let evals = ws.mu.len() / n;
        let stride = if rk4 { 4 } else { 1 };
        // into += J_x,e' v
        let nj = c.jacobian.len();
        let jt = |jac: &[f64], e: usize, v: &[f64], into: &mut [f64]| {
            for (&value, &(i, j, _)) in jac[e * nj..(e + 1) * nj].iter().zip(&c.jacobian) {
                if j < n {
                    into[j] += value * v[i];
                }
            }
        };
        ws.adjoint.copy_from_slice(w);
        let mut base = evals;
        while base > 0 {
            base -= stride;
            ws.adjoint_out.copy_from_slice(&ws.adjoint);
            let a_out = &ws.adjoint_out;
            let mu = &mut ws.mu[base * n..(base + stride) * n];
            let y = &mut ws.y;
            if rk4 {
                let (m1, tail) = mu.split_at_mut(n);
                let (m2, tail) = tail.split_at_mut(n);
                let (m3, m4) = tail.split_at_mut(n);
                for i in 0..n {
                    m4[i] = h / 6.0 * a_out[i];
                    m3[i] = h / 3.0 * a_out[i];
                    m2[i] = h / 3.0 * a_out[i];
                    m1[i] = h / 6.0 * a_out[i];
                }
                // Y_4 = X + h k3, Y_3 = X + h/2 k2, Y_2 = X + h/2 k1, Y_1 = X.
                // a += J_x,e' μ_e and μ_prev += coef J_x,e' μ_e, for Y_e = X + coef k_prev
                let mut back = |e: usize, m_e: &[f64], prev: &mut [f64], coef: f64| {
                    y.fill(0.0);
                    jt(&ws.jac, e, m_e, y);
                    for i in 0..n {
                        ws.adjoint[i] += y[i];
                        prev[i] += coef * y[i];
                    }
                };
                back(base + 3, m4, m3, h);
                back(base + 2, m3, m2, h / 2.0);
                back(base + 1, m2, m1, h / 2.0);
                jt(&ws.jac, base, m1, &mut ws.adjoint);
            } else {
                for i in 0..n {
                    mu[i] = h * a_out[i];
                }
                jt(&ws.jac, base, mu, &mut ws.adjoint);
            }
        }
        // Σ_e T_e' M_e T_e, T_e's rows the rows of S_Y (states) and unit rows (inputs)
        let nh = c.hessian.len();
        let hs = &mut ws.out_hessian[..p * p];
        hs.fill(0.0);
        for e in 0..evals {
            let sens = &ws.sens[e * per..(e + 1) * per];
            for (&(i, j, k, _), &v) in c.hessian.iter().zip(&ws.hess[e * nh..(e + 1) * nh]) {
                let coef = ws.mu[e * n + i] * v;
                if coef == 0.0 {
                    continue;
                }
                let tj = &sens[j.min(n - 1) * p..][..p];
                let tk = &sens[k.min(n - 1) * p..][..p];
                // The upper triangle only (`r <= c`), mirrored below: each of its
                // entries gets the same sums in the same order as the full matrix would.
                match (j < n, k < n) {
                    (true, true) if j == k => {
                        for (r, &tr) in tj.iter().enumerate() {
                            let row = &mut hs[r * p..][r..p];
                            for (h, &tc) in row.iter_mut().zip(&tj[r..]) {
                                *h += coef * (tr * tc);
                            }
                        }
                    }
                    (true, true) => {
                        for (r, (&jr, &kr)) in tj.iter().zip(tk).enumerate() {
                            let row = &mut hs[r * p..][r..p];
                            for (h, (&jc, &kc)) in row.iter_mut().zip(tj[r..].iter().zip(&tk[r..]))
                            {
                                *h += coef * (jr * kc + kr * jc);
                            }
                        }
                    }
                    // t_k = e_k: coef (t_j e_k' + e_k t_j'), twice on the diagonal
                    (true, false) => {
                        for (r, &t) in tj.iter().enumerate() {
                            if r == k {
                                hs[k * p + k] += coef * t;
                            }
                            hs[r.min(k) * p + r.max(k)] += coef * t;
                        }
                    }
                    _ => hs[j * p + k] += coef,
                }
            }
        }
        for r in 1..p {
            for c in 0..r {
                hs[r * p + c] = hs[c * p + r];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::sync::Arc;

    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::dynamics::{Dynamics, RawDynamics, RawIntegrator};

    fn dynamics(
        f: &[&str],
        parameters: &[(&str, f64)],
        op: (Vec<f64>, Vec<f64>),
    ) -> Vec<Arc<Dynamics>> {
        let n = f.len();
        let m = op.1.len();
        let mut out = Vec::new();
        for (method, substeps) in [("rk4", 4), ("rk4", 1), ("euler", 3)] {
            let raw = RawDynamics {
                states: (0..n).map(|i| format!("x{i}")).collect(),
                inputs: (0..m).map(|j| format!("u{j}")).collect(),
                parameters: parameters
                    .iter()
                    .map(|(k, v)| ((*k).to_string(), *v))
                    .collect::<BTreeMap<_, _>>(),
                f: f.iter().map(|s| (*s).to_string()).collect(),
                x_op: Some(op.0.clone()),
                u_op: Some(op.1.clone()),
                integrator: RawIntegrator {
                    method: method.into(),
                    substeps: Some(substeps),
                },
            };
            out.push(Dynamics::from_raw(&raw, 0.05, "dynamics").unwrap());
        }
        out
    }

    /// The ball and beam, the quadruple tank (square roots, an operating point away from
    /// the origin), a spec that uses every function and power of the grammar, a pendulum
    /// (2 states, 1 input) and a spec of 1 state and 2 inputs.
    fn cases() -> Vec<(Arc<Dynamics>, f64)> {
        let mut all = Vec::new();
        for d in dynamics(
            &["x1", "5/7*(x0*(0.44*u0)^2 - g*sin(x2))", "0.44*u0"],
            &[("g", 9.80665)],
            (vec![0.0; 3], vec![0.0]),
        ) {
            all.push((d, 0.5));
        }
        for d in dynamics(
            &[
                "-k1*sqrt(x0) + k13*sqrt(x2) + 0.7*u0",
                "-k2*sqrt(x1) + k24*sqrt(x3) + 0.6*u1",
                "-k3*sqrt(x2) + 0.4*u1",
                "-k4*sqrt(x3) + 0.3*u0",
            ],
            &[
                ("k1", 5.966573556070519),
                ("k13", 3.577708763999664),
                ("k2", 4.874423042781576),
                ("k24", 2.424871130596428),
                ("k3", 2.6832815729997477),
                ("k4", 2.424871130596428),
            ],
            (vec![8.9, 7.333333333333333, 5.0, 3.0], vec![14.0, 15.0]),
        ) {
            all.push((d, 2.0));
        }
        for d in dynamics(
            &[
                "sin(x0)*cos(x1) + asin(x2/2)*exp(u0) + tanh(x0*u0)",
                "tan(x1) - atan(x0) + sinh(x2)*cosh(x0) + ln(1 + x1^2) - log10(1 + abs(x2))*sqrt(4 + x0)",
                "acos(x0/3) - acos(0) + (2 + x1)^(x2) - 1 + (1.5 + x0)^2.5 - 1.5^2.5 + x0/(2 + u0) + x0*(1 + x1)^-2 - x0",
            ],
            &[],
            (vec![0.0; 3], vec![0.0]),
        ) {
            all.push((d, 0.5));
        }
        for d in dynamics(
            &["x1", "-g*sin(x0) - 0.1*x1 + u0"],
            &[("g", 9.80665)],
            (vec![0.0; 2], vec![0.0]),
        ) {
            all.push((d, 0.5));
        }
        for d in dynamics(
            &["-x0^3 + sin(u0)*u1 + x0*u1^2"],
            &[],
            (vec![0.0], vec![0.0; 2]),
        ) {
            all.push((d, 0.5));
        }
        all
    }

    fn draw(rng: &mut ChaCha8Rng, len: usize, scale: f64) -> Vec<f64> {
        (0..len).map(|_| rng.random_range(-scale..scale)).collect()
    }

    #[test]
    fn the_tape_steps_the_same_bits_as_the_expression_tree() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (d, scale) in cases() {
            let mut ws = d.workspace();
            for _ in 0..500 {
                let x = draw(&mut rng, d.states(), scale);
                let u = draw(&mut rng, d.inputs(), scale);
                let tree = d.step::<f64>(&x, &u);
                assert_eq!(
                    d.step_in(&mut ws, &x, &u),
                    &tree[..],
                    "{:?} at {x:?} {u:?}",
                    d.f_text()
                );
                let lin = d.linearize_in(&mut ws, &x, &u, None);
                assert_eq!(lin.f, &tree[..]);
                let w = draw(&mut rng, d.states(), 3.0);
                let lin = d.linearize_in(&mut ws, &x, &u, Some(&w));
                assert_eq!(lin.f, &tree[..], "with the weighted Hessian");
            }
        }
    }

    #[test]
    fn the_tapes_give_the_derivatives_of_dual_numbers() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for (d, scale) in cases() {
            let (n, m) = (d.states(), d.inputs());
            for _ in 0..200 {
                let x = draw(&mut rng, n, scale);
                let u = draw(&mut rng, m, scale);
                let w = draw(&mut rng, n, 3.0);
                let fast = d.step_hessian(&x, &u, &w).unwrap();
                let dual = d.step_hessian_dual(&x, &u, &w).unwrap();
                assert_eq!(fast.f, d.step::<f64>(&x, &u), "the value: the tree's bits");
                let close = |a: &nalgebra::DMatrix<f64>, b: &nalgebra::DMatrix<f64>, what: &str| {
                    let scale = 1.0 + b.amax();
                    assert!(
                        (a - b).amax() <= 1e-12 * scale,
                        "{what} of {:?} at {x:?} {u:?}:\n{a}\nvs dual numbers\n{b}",
                        d.f_text()
                    );
                };
                close(&fast.a, &dual.a, "A");
                close(&fast.b, &dual.b, "B");
                close(
                    &fast.weighted_hessian,
                    &dual.weighted_hessian,
                    "the weighted Hessian",
                );
                let h = &fast.weighted_hessian;
                assert_eq!(h, &h.transpose(), "symmetric");
            }
        }
    }

    #[test]
    fn structural_zeros_are_skipped() {
        // The ball and beam: of the 3 x 10 entries j <= k of the rows' Hessians over
        // (r, v, a, V), only the second row's (r, V), (a, a) and (V, V) are not zero.
        let d = &cases()[0].0;
        let c = d.compiled();
        let entries: Vec<(usize, usize, usize)> =
            c.hessian.iter().map(|&(i, j, k, _)| (i, j, k)).collect();
        assert_eq!(entries, vec![(1, 0, 3), (1, 2, 2), (1, 3, 3)]);
        let jacobian: Vec<(usize, usize)> = c.jacobian.iter().map(|&(i, j, _)| (i, j)).collect();
        assert_eq!(
            jacobian,
            vec![(0, 1), (1, 0), (1, 2), (1, 3), (2, 3)],
            "v; r, a, V; V"
        );
    }
}
