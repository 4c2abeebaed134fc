//! Steady states with given values of some states: the target a tracking controller
//! drives the process to.
//!
//! A set-point gives values `r` (`q` of them) to the *tracked* states, `E x = r` with
//! `E` the `q x n` rows of the identity at their indices. The target is a steady state
//! `(x_s, u_s)` of the model with `E x_s = r`. There are as many of them as the model
//! has inputs to spare: one is chosen, by the rules below, so that the same set-point
//! always gives the same target.
//!
//! # Linear: the closest steady state
//!
//! The steady states of the linear model `x+ = A x + B u` are the null space of
//! `[A - I  B]`, whose orthonormal basis `M = [M_x; M_u]` the design holds
//! ([`Design::reference_dim`] columns): `(x, u) = M θ`. The tracked states are
//! `E M_x θ = r`. Of its solutions the target is the one of least `‖θ‖`, which is the
//! least `‖(x, u)‖` (the columns of `M` are orthonormal): the steady state closest to
//! the operating point, with the least input effort where the states do not decide,
//!
//! ```text
//! θ = (E M_x)⁺ r,   x_s = M_x θ,   u_s = M_u θ.
//! ```
//!
//! It exists for every `r` when `E M_x` has full row rank `q` (the tracked states can
//! be set independently at a steady state; at most as many as the basis has columns,
//! which are the inputs when `A - I` is invertible); otherwise the error names the
//! tracked states that are tied together.
//!
//! # Nonlinear: the model's own fixed point
//!
//! For a spec with `dynamics`, the target is a fixed point of the spec's own discrete
//! step `F` (the integrator the controller rolls out): `F(x, u) = x` and `E x = r`. The
//! free directions are pinned where the linear target put them: with `N` an orthonormal
//! basis of the null space of `E M_x` (`p - q` columns),
//!
//! ```text
//! R(z) = [ F(x, u) - x ;  E x - r ;  N' M' (z - z_lin) ] = 0,   z = (x, u),
//! ```
//!
//! `n + p` equations in `n + m` unknowns (square when `A - I` at the operating point
//! has full rank `n`, as in every catalog spec). Newton's method solves it from the
//! linear target `z_lin = M θ_lin`, with the exact Jacobian
//! `[[A(z) - I, B(z)]; [E, 0]; N' M']` of [`crate::Dynamics::step_jacobian`], each step the
//! least-squares solution of the linear system (an SVD, so a non-square system takes
//! its minimum-norm step), halved while it does not decrease `‖R‖∞`. It stops when
//! `‖R‖∞ <= 1e-12 (1 + ‖z‖∞)`; after [`MAX_NEWTON_STEPS`] steps, or at a step that
//! cannot decrease the residual, the set-point has no steady state near the linear
//! target and the error says how far the best point was. The target's `θ` is then the
//! projection `M' z` of the fixed point on the linear basis; `x_s` and `u_s` are the
//! fixed point itself, so that the exact model settles exactly at `r`.
//!
//! Each step costs one sample's Jacobian and an SVD of an `(n + p) x (n + m)` matrix:
//! on the four tanks (4 states, 2 inputs) a target takes 3 to 5 steps.

use nalgebra::{DMatrix, DVector};

use crate::design::{Design, Equilibrium, ReferenceError, check_reference};
use crate::linalg;

/// The most Newton steps of a nonlinear target (module docs).
pub const MAX_NEWTON_STEPS: usize = 50;

/// Checks `tracked` (0-based, distinct, below `n`) and `r` (one finite value each).
fn check(tracked: &[usize], r: &[f64], n: usize) -> Result<(), ReferenceError> {
    check_reference(r, tracked.len())?;
    for (k, &i) in tracked.iter().enumerate() {
        if i >= n || tracked[..k].contains(&i) {
            return Err(ReferenceError::Tracked {
                tracked: tracked.to_vec(),
                states: n,
            });
        }
    }
    Ok(())
}

/// `E M_x`: the rows of `M_x` at the tracked states.
fn tracked_rows(m_x: &DMatrix<f64>, tracked: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(tracked.len(), m_x.ncols(), |k, j| m_x[(tracked[k], j)])
}

/// `‖v‖∞`, or `None` when an entry is not finite (not `amax` alone: it passes over NaN
/// entries).
fn finite_size(v: &DVector<f64>) -> Option<f64> {
    v.iter().all(|x| x.is_finite()).then(|| v.amax())
}

/// The relative tolerance below which a singular value of `E M_x` counts as zero.
const RANK_TOLERANCE: f64 = 1e-10;

impl Design {
    /// The steady state closest to the operating point whose states at the indices
    /// `tracked` (0-based) are `r`, by the linear model ([`crate::steady`], "Linear").
    ///
    /// # Errors
    ///
    /// [`ReferenceError::Dimension`] and [`ReferenceError::NonFinite`] for `r`,
    /// [`ReferenceError::Tracked`] for indices out of range or repeated,
    /// [`ReferenceError::TrackedTied`] when the tracked states cannot be set
    /// independently at a steady state.
    pub fn linear_steady_state(
        &self,
        tracked: &[usize],
        r: &[f64],
    ) -> Result<Equilibrium, ReferenceError> {
        let (m_x, m_u) = self.equilibrium_basis();
        check(tracked, r, m_x.nrows())?;
        let e_m = tracked_rows(m_x, tracked);
        let svd = e_m.clone().svd(true, true);
        let largest = svd.singular_values.max();
        let rank = svd
            .singular_values
            .iter()
            .filter(|&&s| s > RANK_TOLERANCE * largest.max(1e-300))
            .count();
        if rank < tracked.len() || largest == 0.0 {
            return Err(ReferenceError::TrackedTied {
                tracked: tracked.to_vec(),
            });
        }
        let theta = svd
            .solve(&DVector::from_column_slice(r), RANK_TOLERANCE * largest)
            .map_err(|_| ReferenceError::TrackedTied {
                tracked: tracked.to_vec(),
            })?;
        Ok(Equilibrium {
            x: m_x * &theta,
            u: m_u * &theta,
            theta,
        })
    }

    /// The steady state whose states at the indices `tracked` (0-based) are `r`: the
    /// linear target for a linear spec, the fixed point of the spec's own discrete step
    /// near it for a nonlinear one ([`crate::steady`]).
    ///
    /// # Errors
    ///
    /// Those of [`Design::linear_steady_state`]; [`ReferenceError::NoSteadyState`] when
    /// Newton's method finds no fixed point.
    pub fn steady_state(
        &self,
        tracked: &[usize],
        r: &[f64],
    ) -> Result<Equilibrium, ReferenceError> {
        let linear = self.linear_steady_state(tracked, r)?;
        self.refine(linear, tracked, r)
    }

    /// Whether this design's set-points are the model's own fixed points: a nonlinear
    /// spec without a robust terminal set (`terminal = "none"`). A robust set is
    /// designed for the linear model's equilibria ([`crate::robust`]), so a nonlinear
    /// spec with one keeps them (for the ball and beam they are exact).
    pub fn exact_targets(&self) -> bool {
        self.spec.dynamics.is_some() && self.robust.is_none()
    }

    /// The target of the set-point `r1` on the first state, the one the controller
    /// drives to: [`Design::equilibrium_for_first_state`], refined to the fixed point
    /// of the model's step when [`Design::exact_targets`] ([`crate::steady`]).
    ///
    /// # Errors
    ///
    /// Those of [`Design::equilibrium_for_first_state`];
    /// [`ReferenceError::NoSteadyState`] when Newton's method finds no fixed point.
    pub fn setpoint_equilibrium(&self, r1: f64) -> Result<Equilibrium, ReferenceError> {
        let linear = self.equilibrium_for_first_state(r1)?;
        if !self.exact_targets() {
            return Ok(linear);
        }
        self.refine(linear, &[0], &[r1])
    }

    /// The target whose state is the whole vector `r` (the function's `reference`):
    /// [`Design::equilibrium_for_state`], or when [`Design::exact_targets`] the input
    /// that holds the model's step at `r`, `F(r, u) = r`, by Gauss-Newton on `u` from
    /// the linear model's input (each step the least-squares solution of
    /// `B(r, u) du = r - F(r, u)`), accepted within `1e-9 (1 + ‖r‖∞)`.
    ///
    /// # Errors
    ///
    /// [`ReferenceError::Dimension`], [`ReferenceError::NonFinite`];
    /// [`ReferenceError::NotEquilibrium`] when no input holds the model at `r` (the
    /// distance is the least `‖F(r, u) - r‖∞` reached).
    pub fn reference_equilibrium(&self, r: &[f64]) -> Result<Equilibrium, ReferenceError> {
        let Some(dynamics) = self.spec.dynamics.as_ref().filter(|_| self.exact_targets()) else {
            return self.equilibrium_for_state(r);
        };
        let (m_x, m_u) = self.equilibrium_basis();
        let n = m_x.nrows();
        check_reference(r, n)?;
        let x = DVector::from_column_slice(r);
        let unreachable = ReferenceError::NotEquilibrium {
            distance: f64::INFINITY,
        };
        let theta = m_x
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|_| unreachable.clone())?
            * &x;
        let mut u = m_u * theta;
        let gap = |u: &DVector<f64>| -> Option<(DVector<f64>, f64)> {
            let gap = DVector::from_vec(dynamics.step::<f64>(r, u.as_slice())) - &x;
            finite_size(&gap).map(|size| (gap, size))
        };
        let Some((mut g, mut size)) = gap(&u) else {
            return Err(unreachable);
        };
        for _ in 0..MAX_NEWTON_STEPS {
            if size <= 1e-15 * (1.0 + x.amax()) {
                break;
            }
            let (_, _, b) = dynamics.step_jacobian(r, u.as_slice());
            let svd = b.svd(true, true);
            let Ok(du) = svd.solve(&(-&g), 1e-13 * svd.singular_values.max()) else {
                break;
            };
            let trial = &u + &du;
            match gap(&trial) {
                Some((g_new, s_new)) if s_new < size => (u, g, size) = (trial, g_new, s_new),
                _ => break,
            }
        }
        if size > 1e-9 * (1.0 + x.amax()) {
            return Err(ReferenceError::NotEquilibrium { distance: size });
        }
        let z = DVector::from_iterator(n + u.len(), x.iter().chain(u.iter()).copied());
        Ok(Equilibrium {
            theta: self.stacked_basis().transpose() * z,
            x,
            u,
        })
    }

    /// `[M_x; M_u]`.
    fn stacked_basis(&self) -> DMatrix<f64> {
        let (m_x, m_u) = self.equilibrium_basis();
        let (n, m, p) = (m_x.nrows(), m_u.nrows(), m_x.ncols());
        let mut b = DMatrix::<f64>::zeros(n + m, p);
        b.view_mut((0, 0), (n, p)).copy_from(m_x);
        b.view_mut((n, 0), (m, p)).copy_from(m_u);
        b
    }

    /// `linear`, refined to the fixed point of the spec's step with the tracked states
    /// at `r` (module docs, "Nonlinear"); `linear` itself for a linear spec.
    fn refine(
        &self,
        linear: Equilibrium,
        tracked: &[usize],
        r: &[f64],
    ) -> Result<Equilibrium, ReferenceError> {
        let Some(dynamics) = self.spec.dynamics.as_ref() else {
            return Ok(linear);
        };
        let (m_x, m_u) = self.equilibrium_basis();
        let (n, m) = (m_x.nrows(), m_u.nrows());
        let basis = self.stacked_basis();
        // N' M': the free directions of θ, pinned at the linear target's.
        let free = linalg::null_space(&tracked_rows(m_x, tracked));
        let pin = free.transpose() * basis.transpose();
        let z_lin = DVector::from_iterator(n + m, linear.x.iter().chain(linear.u.iter()).copied());
        let residual = |z: &DVector<f64>| -> Option<(DVector<f64>, f64)> {
            let (x, u) = (&z.as_slice()[..n], &z.as_slice()[n..]);
            let next = dynamics.step::<f64>(x, u);
            let mut res = DVector::<f64>::zeros(n + tracked.len() + pin.nrows());
            for i in 0..n {
                res[i] = next[i] - x[i];
            }
            for (k, &i) in tracked.iter().enumerate() {
                res[n + k] = x[i] - r[k];
            }
            let pinned = &pin * (z - &z_lin);
            res.rows_mut(n + tracked.len(), pin.nrows())
                .copy_from(&pinned);
            finite_size(&res).map(|size| (res, size))
        };
        let mut z = z_lin.clone();
        let Some((mut res, mut size)) = residual(&z) else {
            return Err(ReferenceError::NoSteadyState {
                residual: f64::INFINITY,
            });
        };
        for _ in 0..=MAX_NEWTON_STEPS {
            if size <= 1e-12 * (1.0 + z.amax()) {
                let theta = basis.transpose() * &z;
                return Ok(Equilibrium {
                    x: z.rows(0, n).into_owned(),
                    u: z.rows(n, m).into_owned(),
                    theta,
                });
            }
            let (_, a, b) = dynamics.step_jacobian(&z.as_slice()[..n], &z.as_slice()[n..]);
            let rows = n + tracked.len() + pin.nrows();
            let mut jac = DMatrix::<f64>::zeros(rows, n + m);
            jac.view_mut((0, 0), (n, n))
                .copy_from(&(a - DMatrix::<f64>::identity(n, n)));
            jac.view_mut((0, n), (n, m)).copy_from(&b);
            for (k, &i) in tracked.iter().enumerate() {
                jac[(n + k, i)] = 1.0;
            }
            jac.view_mut((n + tracked.len(), 0), (pin.nrows(), n + m))
                .copy_from(&pin);
            let svd = jac.svd(true, true);
            let tolerance = 1e-13 * svd.singular_values.max();
            let Ok(dz) = svd.solve(&(-&res), tolerance) else {
                break;
            };
            let mut step = 1.0;
            let mut improved = None;
            for _ in 0..30 {
                let trial = &z + &dz * step;
                if let Some((r_new, s_new)) = residual(&trial) {
                    if s_new < size {
                        improved = Some((trial, r_new, s_new));
                        break;
                    }
                }
                step *= 0.5;
            }
            let Some((trial, r_new, s_new)) = improved else {
                break;
            };
            (z, res, size) = (trial, r_new, s_new);
        }
        Err(ReferenceError::NoSteadyState { residual: size })
    }
}
