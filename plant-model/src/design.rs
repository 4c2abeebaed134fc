//! Control design derived from one [`ProblemSpec`]: the LQR (DARE), the equilibria
//! used for tracking, and the terminal set (maximal positively invariant set).
//!
//! # Terminal set for tracking
//!
//! The equilibria of `x+ = A x + B u` are the null space of `[A - I, B]`; with an
//! orthonormal basis `[M_x; M_u]` every equilibrium is `(x_r, u_r) = (M_x θ, M_u θ)`
//! for a parameter `θ ∈ R^p`. In deviations `e = x - x_r` the LQR closed loop is
//! `e+ = (A - BK) e` and the absolute bounds read
//!
//! ```text
//! x_min <= e + M_x θ <= x_max,     u_min <= -K e + M_u θ <= u_max.
//! ```
//!
//! The set is computed once, by Gilbert and Tan's algorithm, in the augmented space
//! `z = (e, θ)` with `θ+ = θ`, so that for any reference the terminal constraint is
//!
//! ```text
//! H e <= h - G θ
//! ```
//!
//! and only the right-hand side depends on the reference. The augmented set is finitely
//! determined once the steady state itself is kept a margin inside the bounds
//! ([`STEADY_STATE_MARGIN`] of each half-range); its slice at `θ = 0` is exactly the
//! maximal positively invariant set of the regulator problem.

use nalgebra::{DMatrix, DVector};

use crate::linalg::{self, DareError};
use crate::polytope::{self, LpOutcome, LpSolver, Polytope};
use crate::spec::{ProblemSpec, SpecError, TerminalKind};

/// Fraction of each bound's half-range that an admissible steady state keeps free.
pub const STEADY_STATE_MARGIN: f64 = 0.01;

/// Largest number of closed-loop steps Gilbert and Tan's algorithm may stack.
pub const MAX_DETERMINEDNESS_INDEX: usize = 400;

/// Relative tolerance of the redundancy tests.
const REDUNDANCY_TOL: f64 = 1e-7;

/// Why a spec has no valid control design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// The spec itself is invalid.
    #[error(transparent)]
    Spec(#[from] SpecError),
}

fn field_error(field: &str, message: impl Into<String>) -> DesignError {
    DesignError::Spec(SpecError::Field {
        field: field.to_string(),
        message: message.into(),
    })
}

/// A reference that is not an admissible equilibrium.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// Wrong length.
    #[error("reference has {got} entries, the problem has {want} states")]
    Dimension {
        /// Entries given.
        got: usize,
        /// States of the problem.
        want: usize,
    },
    /// A non-finite entry.
    #[error("reference[{0}] is not a finite number")]
    NonFinite(usize),
    /// No input holds the state there.
    #[error(
        "reference is not an equilibrium of the model (nearest equilibrium is {distance:.3e} away)"
    )]
    NotEquilibrium {
        /// Distance to the nearest equilibrium.
        distance: f64,
    },
    /// The first state cannot be chosen freely at equilibrium.
    #[error("the first state cannot be set independently at an equilibrium of this model")]
    FirstStateFixed,
}

/// An equilibrium `(x_r, u_r)` with its parameter `θ`.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium {
    /// Parameter in the equilibrium basis.
    pub theta: DVector<f64>,
    /// Equilibrium state.
    pub x: DVector<f64>,
    /// Equilibrium input.
    pub u: DVector<f64>,
}

/// The terminal set `{e : H e <= h - G θ}` in deviation coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct TerminalSet {
    /// `H` (rows x n).
    pub h_e: DMatrix<f64>,
    /// `G` (rows x p).
    pub g: DMatrix<f64>,
    /// `h` (rows).
    pub h: DVector<f64>,
    /// Number of closed-loop steps after which the constraints became redundant.
    pub determinedness_index: usize,
}

impl TerminalSet {
    /// Number of halfspaces.
    pub fn rows(&self) -> usize {
        self.h.len()
    }

    /// `h - G θ`.
    pub fn rhs(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.h - &self.g * theta
    }

    /// True when the deviation `e` is in the set for reference parameter `theta`.
    pub fn contains(&self, e: &DVector<f64>, theta: &DVector<f64>, tol: f64) -> bool {
        let v = &self.h_e * e - self.rhs(theta);
        v.iter().all(|&x| x <= tol)
    }

    /// The set for one reference as a polytope in `e`, with rows that do not involve
    /// `e` dropped. `None` when the reference is not admissible (the set is empty).
    pub fn slice(&self, theta: &DVector<f64>) -> Option<Polytope> {
        let rhs = self.rhs(theta);
        let mut keep = Vec::new();
        for i in 0..self.rows() {
            if self.h_e.row(i).amax() < 1e-12 {
                if rhs[i] < -1e-9 {
                    return None;
                }
            } else {
                keep.push(i);
            }
        }
        let n = self.h_e.ncols();
        Some(Polytope::new(
            DMatrix::from_fn(keep.len(), n, |r, c| self.h_e[(keep[r], c)]),
            DVector::from_fn(keep.len(), |r, _| rhs[keep[r]]),
        ))
    }
}

/// Everything derived from a spec.
#[derive(Debug, Clone)]
pub struct Design {
    /// The spec the design was derived from.
    pub spec: ProblemSpec,
    /// LQR gain, u = -K x (m x n).
    pub k: DMatrix<f64>,
    /// Terminal cost, the DARE solution (n x n).
    pub p: DMatrix<f64>,
    /// Relative DARE residual of `p`.
    pub dare_residual: f64,
    /// Equilibrium basis, state part (n x p).
    pub m_x: DMatrix<f64>,
    /// Equilibrium basis, input part (m x p).
    pub m_u: DMatrix<f64>,
    /// Terminal set; `None` when the spec says `terminal = "none"`.
    pub terminal: Option<TerminalSet>,
}

impl Design {
    /// Derives LQR, equilibria and terminal set from a spec.
    pub fn new(spec: ProblemSpec) -> Result<Design, DesignError> {
        let dare = linalg::dare(&spec.a, &spec.b, &spec.q, &spec.r).map_err(|e| match e {
            DareError::NotStabilizing(_) => field_error("Q", e.to_string()),
            _ => field_error("R", e.to_string()),
        })?;
        let n = spec.states();
        let m = spec.inputs();
        let mut stacked = DMatrix::<f64>::zeros(n, n + m);
        stacked
            .view_mut((0, 0), (n, n))
            .copy_from(&(&spec.a - DMatrix::<f64>::identity(n, n)));
        stacked.view_mut((0, n), (n, m)).copy_from(&spec.b);
        let basis = linalg::null_space(&stacked);
        let m_x = basis.rows(0, n).into_owned();
        let m_u = basis.rows(n, m).into_owned();
        let mut design = Design {
            spec,
            k: dare.k,
            p: dare.p,
            dare_residual: dare.relative_residual,
            m_x,
            m_u,
            terminal: None,
        };
        if design.spec.terminal == TerminalKind::Invariant {
            design.terminal = Some(design.maximal_invariant_set()?);
        }
        Ok(design)
    }

    /// Dimension p of the equilibrium parameter.
    pub fn reference_dim(&self) -> usize {
        self.m_x.ncols()
    }

    /// The LQR closed-loop matrix `A - BK`.
    pub fn closed_loop(&self) -> DMatrix<f64> {
        &self.spec.a - &self.spec.b * &self.k
    }

    /// The equilibrium at the origin.
    pub fn origin(&self) -> Equilibrium {
        Equilibrium {
            theta: DVector::zeros(self.reference_dim()),
            x: DVector::zeros(self.spec.states()),
            u: DVector::zeros(self.spec.inputs()),
        }
    }

    fn equilibrium_from_theta(&self, theta: DVector<f64>) -> Equilibrium {
        Equilibrium {
            x: &self.m_x * &theta,
            u: &self.m_u * &theta,
            theta,
        }
    }

    /// The equilibrium whose state is the full reference vector `r`.
    pub fn equilibrium_for_state(&self, r: &[f64]) -> Result<Equilibrium, ReferenceError> {
        let n = self.spec.states();
        if r.len() != n {
            return Err(ReferenceError::Dimension {
                got: r.len(),
                want: n,
            });
        }
        if let Some(i) = r.iter().position(|x| !x.is_finite()) {
            return Err(ReferenceError::NonFinite(i));
        }
        let r = DVector::from_column_slice(r);
        if r.amax() == 0.0 {
            return Ok(self.origin());
        }
        // M_x has orthonormal-ish columns only jointly with M_u, so use the pseudo-inverse.
        let pinv = self
            .m_x
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|_| ReferenceError::NotEquilibrium { distance: r.norm() })?;
        let theta = pinv * &r;
        let eq = self.equilibrium_from_theta(theta);
        let distance = (&eq.x - &r).norm();
        if distance > 1e-8 * (1.0 + r.norm()) {
            return Err(ReferenceError::NotEquilibrium { distance });
        }
        Ok(eq)
    }

    /// The smallest equilibrium whose first state equals `r1` (the FMU's set-point).
    pub fn equilibrium_for_first_state(&self, r1: f64) -> Result<Equilibrium, ReferenceError> {
        if !r1.is_finite() {
            return Err(ReferenceError::NonFinite(0));
        }
        let row = self.m_x.row(0).transpose();
        let norm2 = row.norm_squared();
        if norm2 < 1e-20 {
            return if r1 == 0.0 {
                Ok(self.origin())
            } else {
                Err(ReferenceError::FirstStateFixed)
            };
        }
        Ok(self.equilibrium_from_theta(row * (r1 / norm2)))
    }

    /// The unsaturated LQR law for tracking: `u = u_r - K (x - x_r)`.
    pub fn lqr_input(&self, x: &DVector<f64>, eq: &Equilibrium) -> DVector<f64> {
        &eq.u - &self.k * (x - &eq.x)
    }

    /// Clamps an input to the spec's bounds.
    pub fn saturate(&self, u: &DVector<f64>) -> DVector<f64> {
        DVector::from_fn(u.len(), |i, _| {
            u[i].clamp(self.spec.u_min[i], self.spec.u_max[i])
        })
    }

    /// True when `x` is within the state bounds (within `tol`).
    pub fn state_admissible(&self, x: &DVector<f64>, tol: f64) -> bool {
        (0..x.len()).all(|i| x[i] >= self.spec.x_min[i] - tol && x[i] <= self.spec.x_max[i] + tol)
    }

    /// True when `u` is within the input bounds (within `tol`).
    pub fn input_admissible(&self, u: &DVector<f64>, tol: f64) -> bool {
        (0..u.len()).all(|i| u[i] >= self.spec.u_min[i] - tol && u[i] <= self.spec.u_max[i] + tol)
    }

    /// The output constraints of the augmented system `z = (e, θ)`: `F z <= f`, the
    /// state and input bounds written in `z`, and the steady-state rows on `θ`.
    fn augmented_constraints(&self) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let n = self.spec.states();
        let m = self.spec.inputs();
        let p = self.reference_dim();
        let mut f_rows: Vec<Vec<f64>> = Vec::new();
        let mut f_rhs: Vec<f64> = Vec::new();
        let mut ss_rows: Vec<Vec<f64>> = Vec::new();
        let mut ss_rhs: Vec<f64> = Vec::new();
        let mut add = |coef_e: Vec<f64>, coef_theta: Vec<f64>, lo: f64, hi: f64| {
            let tighten = if lo.is_finite() && hi.is_finite() {
                STEADY_STATE_MARGIN * 0.5 * (hi - lo)
            } else {
                let finite = if hi.is_finite() { hi.abs() } else { lo.abs() };
                STEADY_STATE_MARGIN * finite.max(1.0)
            };
            let mut up: Vec<f64> = coef_e.clone();
            up.extend(&coef_theta);
            let down: Vec<f64> = up.iter().map(|x| -x).collect();
            let mut ss_up = vec![0.0; n];
            ss_up.extend(&coef_theta);
            let ss_down: Vec<f64> = ss_up.iter().map(|x| -x).collect();
            if hi.is_finite() {
                f_rows.push(up);
                f_rhs.push(hi);
                ss_rows.push(ss_up);
                ss_rhs.push(hi - tighten);
            }
            if lo.is_finite() {
                f_rows.push(down);
                f_rhs.push(-lo);
                ss_rows.push(ss_down);
                ss_rhs.push(-lo - tighten);
            }
        };
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            let th: Vec<f64> = (0..p).map(|j| self.m_x[(i, j)]).collect();
            add(e, th, self.spec.x_min[i], self.spec.x_max[i]);
        }
        for i in 0..m {
            let e: Vec<f64> = (0..n).map(|j| -self.k[(i, j)]).collect();
            let th: Vec<f64> = (0..p).map(|j| self.m_u[(i, j)]).collect();
            add(e, th, self.spec.u_min[i], self.spec.u_max[i]);
        }
        let dim = n + p;
        let to_mat = |rows: &[Vec<f64>]| DMatrix::from_fn(rows.len(), dim, |r, c| rows[r][c]);
        (
            to_mat(&f_rows),
            DVector::from_vec(f_rhs),
            to_mat(&ss_rows),
            DVector::from_vec(ss_rhs),
        )
    }

    /// Gilbert and Tan (1991): stack `F A_z^k z <= f` for k = 0, 1, ... until the
    /// constraints of the next step are all redundant (checked by LP), then drop the
    /// redundant rows.
    fn maximal_invariant_set(&self) -> Result<TerminalSet, DesignError> {
        let n = self.spec.states();
        let p = self.reference_dim();
        let dim = n + p;
        let (f, f_rhs, ss, ss_rhs) = self.augmented_constraints();
        let mut a_z = DMatrix::<f64>::identity(dim, dim);
        a_z.view_mut((0, 0), (n, n)).copy_from(&self.closed_loop());
        let mut h_rows: Vec<DVector<f64>> = Vec::new();
        let mut h_rhs: Vec<f64> = Vec::new();
        for i in 0..f.nrows() {
            h_rows.push(f.row(i).transpose());
            h_rhs.push(f_rhs[i]);
        }
        for i in 0..ss.nrows() {
            h_rows.push(ss.row(i).transpose());
            h_rhs.push(ss_rhs[i]);
        }
        let build = |rows: &[DVector<f64>], rhs: &[f64]| {
            (
                DMatrix::from_fn(rows.len(), dim, |r, c| rows[r][c]),
                DVector::from_column_slice(rhs),
            )
        };
        if f.nrows() == 0 {
            // No bounds at all: every state is admissible forever.
            return Ok(TerminalSet {
                h_e: DMatrix::zeros(0, n),
                g: DMatrix::zeros(0, p),
                h: DVector::zeros(0),
                determinedness_index: 0,
            });
        }
        let mut power = a_z.clone();
        let mut determined = None;
        // The box around O_0 bounds every later O_k: rows of high powers of the
        // (stable) closed loop shrink, and the box then proves them redundant without
        // an LP. Recomputing it per step costs more LPs than it saves (measured).
        let bbox = {
            let (hm, hv) = build(&h_rows, &h_rhs);
            LpSolver::new(&hm, &hv).bounding_box()
        };
        for k in 1..=MAX_DETERMINEDNESS_INDEX {
            // Test every row of step k against O_{k-1} with one solver, then add the
            // ones that are not redundant.
            let (hm, hv) = build(&h_rows, &h_rhs);
            let mut lp = LpSolver::new(&hm, &hv);
            let cand = &f * &power;
            let mut new_rows = Vec::new();
            for i in 0..cand.nrows() {
                let row = cand.row(i).transpose();
                let bound = f_rhs[i];
                let tol = REDUNDANCY_TOL * (1.0 + bound.abs());
                if let Some(bmax) = polytope::box_max(&bbox, row.as_slice()) {
                    if bmax <= bound + tol {
                        continue;
                    }
                }
                let redundant = matches!(
                    lp.maximize(row.as_slice()),
                    LpOutcome::Max(v) if v <= bound + tol
                );
                if !redundant {
                    new_rows.push((row, bound));
                }
            }
            let added = !new_rows.is_empty();
            for (row, bound) in new_rows {
                h_rows.push(row);
                h_rhs.push(bound);
            }
            if !added {
                determined = Some(k - 1);
                break;
            }
            power = &power * &a_z;
        }
        let Some(determinedness_index) = determined else {
            return Err(field_error(
                "terminal",
                format!(
                    "the maximal invariant set of the LQR closed loop is not finitely determined within {MAX_DETERMINEDNESS_INDEX} steps; \
                     use \"terminal\": \"none\" or check the bounds"
                ),
            ));
        };
        let (hm, hv) = build(&h_rows, &h_rhs);
        let pruned = Polytope::new(hm, hv).remove_redundant(REDUNDANCY_TOL);
        if pruned.rows() == 0 || matches!(pruned.maximize(&vec![0.0; dim]), LpOutcome::Empty) {
            return Err(field_error(
                "terminal",
                "the invariant set is empty: the bounds admit no equilibrium",
            ));
        }
        Ok(TerminalSet {
            h_e: pruned.h_mat.columns(0, n).into_owned(),
            g: pruned.h_mat.columns(n, p).into_owned(),
            h: pruned.h_vec,
            determinedness_index,
        })
    }
}
