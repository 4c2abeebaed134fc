//! Nonlinear dynamics `x' = f(x, u)`: parsed expressions, the spec's fixed-step
//! integrator, and exact Jacobians of one sample.
//!
//! # Coordinates
//!
//! The expressions are written in the physical variables (`h1` the level of tank 1 in
//! cm). Everything else in a spec, and everything the controller, the MPC and the
//! harness exchange, is in **deviations from the operating point**: `x = x_phys - x_op`,
//! `u = u_phys - u_op`. So the bounds, `Q`, `R`, `C`, set-points and the FMU's signals
//! of a nonlinear spec are deviations, as they are in a linear model identified around
//! an operating point. For the ball and beam the operating point is the origin and
//! the two coincide.
//!
//! # One sample
//!
//! [`Dynamics::step`] advances `x` by `dt` with the input held (zero-order hold, as the
//! FMU's output is): `substeps` steps of the classical Runge-Kutta method (or explicit
//! Euler) of length `h = dt / substeps`,
//!
//! ```text
//! k1 = f(x, u)            k2 = f(x + h/2 k1, u)
//! k3 = f(x + h/2 k2, u)   k4 = f(x + h k3, u)      x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)
//! ```
//!
//! The step is generic over the number type ([`Real`]): with `f64` it simulates, with
//! dual numbers ([`num_dual::Dual64`], one seeded direction per pass) it gives the exact
//! derivative of the discrete map `x+ = F(x, u)` itself, `A = dF/dx`, `B = dF/du`
//! ([`Dynamics::step_jacobian`]): the Jacobian of the integrator's arithmetic, not of the
//! continuous flow, and no finite difference. The spec's `A`, `B` are this Jacobian at
//! the operating point, so the linear design (DARE, LQR, terminal set) is the design of
//! the very map the controller rolls plans out on. For a linear `f` with a nilpotent
//! matrix of index at most 4 (the ball and beam's triple integrator) RK4 is exact and
//! the linearization equals the zero-order-hold discretization.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::DMatrix;
use nalgebra::{Const, U1};
use num_dual::{Dual2SVec64, Dual64};
use serde::{Deserialize, Serialize};

use crate::compiled::Compiled;
use crate::error::SpecError;
use crate::expr::{Expr, Real, Symbols};

/// Largest `|f_i|` (per second) at an operating point that counts as an equilibrium,
/// relative to `1 + max(|x_op|, |u_op|)`: rounding of typed-in decimals, not a
/// modelling error.
pub const EQUILIBRIUM_TOL: f64 = 1e-9;

/// Largest number of integrator sub-steps per sample a spec may ask for.
pub const MAX_SUBSTEPS: u32 = 1000;

/// The `dynamics` section as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDynamics {
    /// Names of the states, as used in `f` (identifiers).
    pub states: Vec<String>,
    /// Names of the inputs, as used in `f`.
    pub inputs: Vec<String>,
    /// Named constants used in `f`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
    /// One expression per state: its time derivative.
    pub f: Vec<String>,
    /// The operating point's state (physical); default the origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_op: Option<Vec<f64>>,
    /// The operating point's input (physical); default zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_op: Option<Vec<f64>>,
    /// The fixed-step integrator of one sample.
    pub integrator: RawIntegrator,
}

/// The `integrator` of a `dynamics` section as written.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIntegrator {
    /// `"rk4"` or `"euler"`.
    pub method: String,
    /// Steps per sample (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<u32>,
}

/// A fixed-step integration method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The classical fourth-order Runge-Kutta method.
    Rk4,
    /// Explicit (forward) Euler, first order.
    Euler,
}

impl Method {
    /// The spelling used in specs.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Rk4 => "rk4",
            Method::Euler => "euler",
        }
    }
}

/// The integrator of one sample: `substeps` steps of `method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Integrator {
    /// The method.
    pub method: Method,
    /// Steps per sample, at least 1.
    pub substeps: u32,
}

/// Validated nonlinear dynamics in deviation coordinates ([module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    states: Vec<String>,
    inputs: Vec<String>,
    parameters: Vec<(String, f64)>,
    f: Vec<Expr>,
    f_text: Vec<String>,
    x_op: Vec<f64>,
    u_op: Vec<f64>,
    integrator: Integrator,
    dt: f64,
    compiled: Compiled,
}

fn field(name: impl Into<String>, message: impl Into<String>) -> SpecError {
    SpecError::Field {
        field: name.into(),
        message: message.into(),
    }
}

fn check_symbols(field_name: &str, names: &[String], taken: &[&String]) -> Result<(), SpecError> {
    for (i, name) in names.iter().enumerate() {
        let mut chars = name.chars();
        let ok = chars
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ok {
            return Err(field(
                format!("{field_name}[{i}]"),
                format!("{name:?} is not a name (a letter or `_`, then letters, digits, `_`)"),
            ));
        }
        if name == "pi" || crate::expr::is_function(name) {
            return Err(field(
                format!("{field_name}[{i}]"),
                format!("`{name}` is reserved (a constant or a function)"),
            ));
        }
        if names[..i].contains(name) || taken.contains(&name) {
            return Err(field(
                format!("{field_name}[{i}]"),
                format!("`{name}` is used twice"),
            ));
        }
    }
    Ok(())
}

impl Dynamics {
    /// Validates a `dynamics` section; `prefix` names it in errors (`dynamics`,
    /// `plant.dynamics`).
    pub fn from_raw(raw: &RawDynamics, dt: f64, prefix: &str) -> Result<Arc<Dynamics>, SpecError> {
        let at = |name: &str| format!("{prefix}.{name}");
        if raw.states.is_empty() {
            return Err(field(at("states"), "must name at least one state"));
        }
        if raw.inputs.is_empty() {
            return Err(field(at("inputs"), "must name at least one input"));
        }
        check_symbols(&at("states"), &raw.states, &[])?;
        check_symbols(
            &at("inputs"),
            &raw.inputs,
            &raw.states.iter().collect::<Vec<_>>(),
        )?;
        let parameters: Vec<(String, f64)> = raw
            .parameters
            .iter()
            .map(|(k, v)| (k.clone(), *v))
            .collect();
        let taken: Vec<&String> = raw.states.iter().chain(&raw.inputs).collect();
        for (name, value) in &parameters {
            check_symbols(&at("parameters"), std::slice::from_ref(name), &taken)
                .map_err(|_| field(at(&format!("parameters.{name}")), "is not a free name (a letter or `_`, then letters, digits, `_`; not a state, an input, `pi` or a function)"))?;
            if !value.is_finite() {
                return Err(field(
                    at(&format!("parameters.{name}")),
                    format!("must be a finite number, got {value}"),
                ));
            }
        }
        let n = raw.states.len();
        let m = raw.inputs.len();
        if raw.f.len() != n {
            return Err(field(
                at("f"),
                format!(
                    "has {} expressions, there are {n} states (one derivative each)",
                    raw.f.len()
                ),
            ));
        }
        let symbols = Symbols {
            states: &raw.states,
            inputs: &raw.inputs,
            parameters: &parameters,
        };
        let f = raw
            .f
            .iter()
            .enumerate()
            .map(|(i, text)| {
                Expr::parse(text, symbols)
                    .map_err(|e| field(format!("{}[{i}]", at("f")), e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let point = |name: &str, v: &Option<Vec<f64>>, len: usize| -> Result<Vec<f64>, SpecError> {
            let Some(v) = v else {
                return Ok(vec![0.0; len]);
            };
            if v.len() != len {
                return Err(field(
                    at(name),
                    format!("must have {len} entries, got {}", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(field(
                    format!("{}[{i}]", at(name)),
                    format!("must be a finite number, got {}", v[i]),
                ));
            }
            Ok(v.clone())
        };
        let x_op = point("x_op", &raw.x_op, n)?;
        let u_op = point("u_op", &raw.u_op, m)?;
        let method = match raw.integrator.method.as_str() {
            "rk4" => Method::Rk4,
            "euler" => Method::Euler,
            other => {
                return Err(field(
                    at("integrator.method"),
                    format!("must be \"rk4\" or \"euler\", got {other:?}"),
                ));
            }
        };
        let substeps = raw.integrator.substeps.unwrap_or(1);
        if substeps == 0 || substeps > MAX_SUBSTEPS {
            return Err(field(
                at("integrator.substeps"),
                format!("must be 1 to {MAX_SUBSTEPS}, got {substeps}"),
            ));
        }
        let dynamics = Dynamics {
            states: raw.states.clone(),
            inputs: raw.inputs.clone(),
            parameters,
            f: f.clone(),
            f_text: raw.f.clone(),
            x_op,
            u_op,
            integrator: Integrator { method, substeps },
            dt,
            compiled: Compiled::new(&f, n + m, n + m <= Self::MAX_HESSIAN_VARIABLES),
        };
        // The operating point: finite, an equilibrium, with finite derivatives.
        let vars: Vec<f64> = dynamics
            .x_op
            .iter()
            .chain(&dynamics.u_op)
            .copied()
            .collect();
        let scale = 1.0 + vars.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (i, e) in dynamics.f.iter().enumerate() {
            if let Some(column) = e.first_non_finite(&vars) {
                return Err(field(
                    format!("{}[{i}]", at("f")),
                    format!("at column {column}: not finite at the operating point"),
                ));
            }
            let value = e.eval::<f64>(&vars);
            if value.abs() > EQUILIBRIUM_TOL * scale {
                return Err(field(
                    at("x_op"),
                    format!(
                        "the operating point is not an equilibrium: f[{i}] = {value:.6e} there \
                         (at most {:.1e} allowed); choose x_op, u_op with f(x_op, u_op) = 0",
                        EQUILIBRIUM_TOL * scale
                    ),
                ));
            }
        }
        let (_, jx, ju) = dynamics.rhs_jacobian(&dynamics.x_op, &dynamics.u_op);
        for i in 0..n {
            let bad = (0..n)
                .find(|&j| !jx[(i, j)].is_finite())
                .map(|j| raw.states[j].clone())
                .or_else(|| {
                    (0..m)
                        .find(|&j| !ju[(i, j)].is_finite())
                        .map(|j| raw.inputs[j].clone())
                });
            if let Some(var) = bad {
                return Err(field(
                    format!("{}[{i}]", at("f")),
                    format!("its derivative by `{var}` is not finite at the operating point"),
                ));
            }
        }
        Ok(Arc::new(dynamics))
    }

    /// The section as a document (reading it back gives equal dynamics).
    pub fn to_raw(&self) -> RawDynamics {
        let nonzero = |v: &[f64]| v.iter().any(|x| *x != 0.0).then(|| v.to_vec());
        RawDynamics {
            states: self.states.clone(),
            inputs: self.inputs.clone(),
            parameters: self.parameters.iter().cloned().collect(),
            f: self.f_text.clone(),
            x_op: nonzero(&self.x_op),
            u_op: nonzero(&self.u_op),
            integrator: RawIntegrator {
                method: self.integrator.method.as_str().to_string(),
                substeps: Some(self.integrator.substeps),
            },
        }
    }

    /// Number of states n.
    pub fn states(&self) -> usize {
        self.states.len()
    }

    /// Number of inputs m.
    pub fn inputs(&self) -> usize {
        self.inputs.len()
    }

    /// The state symbols.
    pub fn state_symbols(&self) -> &[String] {
        &self.states
    }

    /// The input symbols.
    pub fn input_symbols(&self) -> &[String] {
        &self.inputs
    }

    /// The parameters, sorted by name.
    pub fn parameters(&self) -> &[(String, f64)] {
        &self.parameters
    }

    /// The expressions as written.
    pub fn f_text(&self) -> &[String] {
        &self.f_text
    }

    /// The operating point `(x_op, u_op)`, physical.
    pub fn operating_point(&self) -> (&[f64], &[f64]) {
        (&self.x_op, &self.u_op)
    }

    /// The integrator of one sample.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The sample period the step integrates over.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The canonical form of the expressions (`x0`, `u0` for states and inputs, `p0`
    /// for the first parameter in name order), one per state.
    pub fn canonical_f(&self) -> Vec<String> {
        let slots: Vec<(String, f64)> = self
            .parameters
            .iter()
            .enumerate()
            .map(|(k, (_, v))| (format!("p{k}"), *v))
            .collect();
        self.f
            .iter()
            .map(|e| e.canonical(self.states(), &slots))
            .collect()
    }

    /// The tapes of `f` and its derivatives ([`crate::linearize`]).
    pub(crate) fn compiled(&self) -> &Compiled {
        &self.compiled
    }

    /// `f` at physical `vars = [x..., u...]`, into `out`.
    pub fn rhs<T: Real>(&self, vars: &[T], out: &mut [T]) {
        for (o, e) in out.iter_mut().zip(&self.f) {
            *o = e.eval(vars);
        }
    }

    /// `f(x, u)` and its Jacobians `df/dx`, `df/du` at physical `(x, u)`, exact (dual
    /// numbers, one direction per pass).
    pub fn rhs_jacobian(&self, x: &[f64], u: &[f64]) -> (Vec<f64>, DMatrix<f64>, DMatrix<f64>) {
        let mut vars = Vec::with_capacity(x.len() + u.len());
        jacobian(x, u, self.states(), |xs, us, out| {
            vars.clear();
            vars.extend_from_slice(xs);
            vars.extend_from_slice(us);
            self.rhs(&vars, out);
        })
    }

    /// Integrates `x` (deviation) over `duration` seconds with `u` (deviation) held, in
    /// `steps` steps of the spec's method. Generic over the number type.
    pub fn integrate<T: Real>(&self, x: &[T], u: &[T], duration: f64, steps: u32) -> Vec<T> {
        let n = self.states();
        let h = duration / f64::from(steps.max(1));
        let mut vars: Vec<T> = Vec::with_capacity(n + self.inputs());
        vars.extend(x.iter().zip(&self.x_op).map(|(&xi, &op)| xi + T::cst(op)));
        vars.extend(u.iter().zip(&self.u_op).map(|(&ui, &op)| ui + T::cst(op)));
        let zero = T::cst(0.0);
        let mut k = [vec![zero; n], vec![zero; n], vec![zero; n], vec![zero; n]];
        let mut probe = vars.clone();
        for _ in 0..steps.max(1) {
            match self.integrator.method {
                Method::Euler => {
                    self.rhs(&vars, &mut k[0]);
                    for i in 0..n {
                        vars[i] = vars[i] + T::cst(h) * k[0][i];
                    }
                }
                Method::Rk4 => {
                    let [k1, k2, k3, k4] = &mut k;
                    self.rhs(&vars, k1);
                    for i in 0..n {
                        probe[i] = vars[i] + T::cst(h / 2.0) * k1[i];
                    }
                    self.rhs(&probe, k2);
                    for i in 0..n {
                        probe[i] = vars[i] + T::cst(h / 2.0) * k2[i];
                    }
                    self.rhs(&probe, k3);
                    for i in 0..n {
                        probe[i] = vars[i] + T::cst(h) * k3[i];
                    }
                    self.rhs(&probe, k4);
                    for i in 0..n {
                        vars[i] = vars[i]
                            + T::cst(h / 6.0)
                                * (k1[i] + T::cst(2.0) * k2[i] + T::cst(2.0) * k3[i] + k4[i]);
                    }
                }
            }
        }
        vars.truncate(n);
        for (v, &op) in vars.iter_mut().zip(&self.x_op) {
            *v = *v - T::cst(op);
        }
        vars
    }

    /// One sample `x+ = F(x, u)` in deviations, by the spec's integrator.
    pub fn step<T: Real>(&self, x: &[T], u: &[T]) -> Vec<T> {
        self.integrate(x, u, self.dt, self.integrator.substeps)
    }

    /// `F(x, u)` and its exact Jacobians `A = dF/dx`, `B = dF/du` (deviations).
    pub fn step_jacobian(&self, x: &[f64], u: &[f64]) -> (Vec<f64>, DMatrix<f64>, DMatrix<f64>) {
        jacobian(x, u, self.states(), |xs, us, out| {
            out.copy_from_slice(&self.step(xs, us));
        })
    }
}

/// One sample with its first and second derivatives ([`Dynamics::step_hessian`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SecondOrder {
    /// `F(x, u)`.
    pub f: Vec<f64>,
    /// `A = dF/dx` (n x n) and `B = dF/du` (n x m).
    pub a: DMatrix<f64>,
    /// `B = dF/du` (n x m).
    pub b: DMatrix<f64>,
    /// `Σ_i w_i ∇²F_i` over `(x, u)` ((n + m) x (n + m), states first).
    pub weighted_hessian: DMatrix<f64>,
}

impl Dynamics {
    /// The most variables (`n + m`) [`Self::step_hessian`] supports.
    pub const MAX_HESSIAN_VARIABLES: usize = 8;

    /// `F(x, u)`, `A`, `B` and `Σ_i w_i ∇²F_i` (the curvature of `w'F`, e.g. a Lagrangian's
    /// dynamics term with the multipliers `w`), exact, from the tapes of `f` and its
    /// derivatives ([`crate::linearize`]; [`Self::linearize_in`] without allocating).
    /// `None` when `n + m` exceeds [`Self::MAX_HESSIAN_VARIABLES`] or `w` does not have
    /// `n` entries.
    #[must_use]
    pub fn step_hessian(&self, x: &[f64], u: &[f64], w: &[f64]) -> Option<SecondOrder> {
        let (n, m) = (self.states(), self.inputs());
        if w.len() != n || x.len() != n || u.len() != m {
            return None;
        }
        let mut ws = self.workspace();
        let lin = self.linearize_in(&mut ws, x, u, Some(w));
        let p = n + m;
        Some(SecondOrder {
            f: lin.f.to_vec(),
            a: DMatrix::from_fn(n, n, |i, j| lin.ab[i * p + j]),
            b: DMatrix::from_fn(n, m, |i, j| lin.ab[i * p + n + j]),
            weighted_hessian: DMatrix::from_row_slice(p, p, lin.weighted_hessian?),
        })
    }

    /// [`Self::step_hessian`] by one pass of second-order dual numbers through the
    /// integrator's arithmetic ([`Self::step`] over [`num_dual::Dual2SVec64`]): the
    /// reference the tapes are tested against, about ten times slower.
    #[must_use]
    pub fn step_hessian_dual(&self, x: &[f64], u: &[f64], w: &[f64]) -> Option<SecondOrder> {
        if w.len() != self.states() {
            return None;
        }
        match x.len() + u.len() {
            1 => Some(self.second_order::<1>(x, u, w)),
            2 => Some(self.second_order::<2>(x, u, w)),
            3 => Some(self.second_order::<3>(x, u, w)),
            4 => Some(self.second_order::<4>(x, u, w)),
            5 => Some(self.second_order::<5>(x, u, w)),
            6 => Some(self.second_order::<6>(x, u, w)),
            7 => Some(self.second_order::<7>(x, u, w)),
            8 => Some(self.second_order::<8>(x, u, w)),
            _ => None,
        }
    }

    fn second_order<const N: usize>(&self, x: &[f64], u: &[f64], w: &[f64]) -> SecondOrder {
        let (n, m) = (x.len(), u.len());
        let seed = |v: f64, i: usize| Dual2SVec64::<N>::from_re(v).derivative(i);
        let xs: Vec<Dual2SVec64<N>> = x.iter().enumerate().map(|(i, &v)| seed(v, i)).collect();
        let us: Vec<Dual2SVec64<N>> = u.iter().enumerate().map(|(j, &v)| seed(v, n + j)).collect();
        let out = self.step(&xs, &us);
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, m);
        let mut h = DMatrix::zeros(n + m, n + m);
        for (i, (o, &wi)) in out.iter().zip(w).enumerate() {
            let grad = o.v1.unwrap_generic(U1, Const::<N>);
            for j in 0..n {
                a[(i, j)] = grad[j];
            }
            for j in 0..m {
                b[(i, j)] = grad[n + j];
            }
            if wi != 0.0 {
                let hess = o.v2.unwrap_generic(Const::<N>, Const::<N>);
                for r in 0..N {
                    for c in 0..N {
                        h[(r, c)] += wi * hess[(r, c)];
                    }
                }
            }
        }
        SecondOrder {
            f: out.iter().map(|o| o.re).collect(),
            a,
            b,
            weighted_hessian: h,
        }
    }
}

/// `g(x, u)` (`outputs` values) and its Jacobians `dg/dx`, `dg/du` for a map `g`
/// evaluated over dual numbers into its last argument: one pass per variable, with that
/// variable's derivative seeded to 1.
fn jacobian(
    x: &[f64],
    u: &[f64],
    outputs: usize,
    mut g: impl FnMut(&[Dual64], &[Dual64], &mut [Dual64]),
) -> (Vec<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (n, m) = (x.len(), u.len());
    let mut xs: Vec<Dual64> = x.iter().map(|&v| Dual64::from_re(v)).collect();
    let mut us: Vec<Dual64> = u.iter().map(|&v| Dual64::from_re(v)).collect();
    let mut out = vec![Dual64::from_re(0.0); outputs];
    let mut jx = DMatrix::zeros(outputs, n);
    let mut ju = DMatrix::zeros(outputs, m);
    for k in 0..n + m {
        let seed = if k < n { &mut xs[k] } else { &mut us[k - n] };
        seed.eps = 1.0;
        g(&xs, &us, &mut out);
        let seed = if k < n { &mut xs[k] } else { &mut us[k - n] };
        seed.eps = 0.0;
        for (i, d) in out.iter().enumerate() {
            if k < n {
                jx[(i, k)] = d.eps;
            } else {
                ju[(i, k - n)] = d.eps;
            }
        }
    }
    (out.iter().map(|d| d.re).collect(), jx, ju)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball_and_beam(substeps: u32, method: &str) -> Arc<Dynamics> {
        let mut raw = crate::catalog::raw("ball-and-beam-nonlinear")
            .and_then(|r| r.dynamics)
            .unwrap();
        raw.integrator = RawIntegrator {
            method: method.into(),
            substeps: Some(substeps),
        };
        Dynamics::from_raw(&raw, 0.05, "dynamics").unwrap()
    }

    /// `(g(z + ε e_j) - g(z - ε e_j)) / 2ε` at `z = (x, u)`, ε = 1e-6.
    fn central_difference(
        x: &[f64],
        u: &[f64],
        j: usize,
        g: impl Fn(&[f64], &[f64]) -> Vec<f64>,
    ) -> Vec<f64> {
        let eps = 1e-6;
        let at = |sign: f64| {
            let (mut x, mut u) = (x.to_vec(), u.to_vec());
            if j < x.len() {
                x[j] += sign * eps;
            } else {
                u[j - x.len()] += sign * eps;
            }
            g(&x, &u)
        };
        let (plus, minus) = (at(1.0), at(-1.0));
        plus.iter()
            .zip(&minus)
            .map(|(p, m)| (p - m) / (2.0 * eps))
            .collect()
    }

    #[test]
    fn the_step_jacobian_is_the_derivative_of_the_step() {
        // Against central differences of the f64 step (a check of the dual-number
        // derivative, not how it is computed).
        let d = ball_and_beam(4, "rk4");
        let x = [0.3, -0.4, 0.2];
        let u = [3.0];
        let (value, a, b) = d.step_jacobian(&x, &u);
        assert_eq!(value, d.step::<f64>(&x, &u));
        for j in 0..4 {
            let fds = central_difference(&x, &u, j, |x, u| d.step::<f64>(x, u));
            for (i, &fd) in fds.iter().enumerate() {
                let exact = if j < 3 { a[(i, j)] } else { b[(i, 0)] };
                assert!(
                    (fd - exact).abs() < 1e-8,
                    "d x+[{i}] / d z[{j}]: {fd} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn the_step_hessian_is_the_derivative_of_the_step_jacobian() {
        // Against central differences of the exact Jacobian (a check, not how it is
        // computed), weighted by w.
        let d = ball_and_beam(4, "rk4");
        let (x, u, w) = ([0.3, -0.4, 0.2], [3.0], [0.7, -1.3, 2.0]);
        let so = d.step_hessian(&x, &u, &w).unwrap();
        let (f, a, b) = d.step_jacobian(&x, &u);
        assert_eq!(so.f, f);
        assert!((&so.a - &a).amax() < 1e-14 && (&so.b - &b).amax() < 1e-14);
        let grad = |x: &[f64], u: &[f64]| {
            let (_, a, b) = d.step_jacobian(x, u);
            // w'[A B], the gradient of w'F.
            (0..4)
                .map(|j| {
                    (0..3)
                        .map(|i| w[i] * if j < 3 { a[(i, j)] } else { b[(i, 0)] })
                        .sum::<f64>()
                })
                .collect::<Vec<f64>>()
        };
        for j in 0..4 {
            let fds = central_difference(&x, &u, j, grad);
            for (i, &fd) in fds.iter().enumerate() {
                let exact = so.weighted_hessian[(i, j)];
                assert!((fd - exact).abs() < 1e-7, "H[{i}][{j}]: {fd} vs {exact}");
            }
        }
        assert!(d.step_hessian(&x, &u, &[1.0]).is_none());
    }

    #[test]
    fn euler_is_first_order_and_rk4_fourth_order() {
        // x' = -x + u has the solution x(t) = u + (x0 - u) e^-t.
        let raw = RawDynamics {
            states: vec!["x".into()],
            inputs: vec!["u".into()],
            parameters: BTreeMap::new(),
            f: vec!["-x + u + 0.1*sin(x)^2".into()],
            x_op: None,
            u_op: None,
            integrator: RawIntegrator {
                method: "rk4".into(),
                substeps: Some(1),
            },
        };
        let rk4 = Dynamics::from_raw(&raw, 1.0, "dynamics").unwrap();
        let mut euler_raw = raw.clone();
        euler_raw.integrator.method = "euler".into();
        let euler = Dynamics::from_raw(&euler_raw, 1.0, "dynamics").unwrap();
        let reference = rk4.integrate(&[1.0], &[0.5], 1.0, 4096)[0];
        let order = |d: &Dynamics, coarse: u32| {
            let e1 = (d.integrate(&[1.0], &[0.5], 1.0, coarse)[0] - reference).abs();
            let e2 = (d.integrate(&[1.0], &[0.5], 1.0, 2 * coarse)[0] - reference).abs();
            (e1 / e2).log2()
        };
        let p_rk4 = order(&rk4, 8);
        let p_euler = order(&euler, 64);
        assert!((p_rk4 - 4.0).abs() < 0.1, "RK4 order {p_rk4}");
        assert!((p_euler - 1.0).abs() < 0.05, "Euler order {p_euler}");
    }
}
