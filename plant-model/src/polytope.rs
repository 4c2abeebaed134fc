//! Polytopes in halfspace form `{z : H z <= h}` and the linear programs on them,
//! solved with Clarabel.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::budget::{Budget, Exhausted};

/// `{z : H z <= h}`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polytope {
    /// Constraint normals, one row per halfspace.
    pub h_mat: DMatrix<f64>,
    /// Right-hand sides.
    pub h_vec: DVector<f64>,
}

/// Outcome of maximizing a linear function over a polytope.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LpOutcome {
    /// The maximum value.
    Max(f64),
    /// The objective is unbounded above.
    Unbounded,
    /// The polytope is empty.
    Empty,
    /// The solver failed to decide.
    Failed,
}

fn lp_settings() -> DefaultSettings<f64> {
    // Measured on the ball-and-beam terminal set (82 rows, 4 variables): iterative
    // refinement doubles the time of a solve and changes no redundancy decision at the
    // tolerances used here; presolve must stay off so that `q` and `b` can be updated.
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .iterative_refinement_enable(false)
        .build()
        .unwrap_or_default()
}

/// Dense matrix to Clarabel's compressed sparse column form (zeros dropped).
pub fn to_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(m.ncols() + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

/// A Clarabel solver for LPs over one polytope: built (and factorized symbolically)
/// once, then each objective or right-hand side is updated in place.
pub struct LpSolver {
    solver: Lp,
    dim: usize,
    rhs: Vec<f64>,
}

/// What an [`LpSolver`] solves with.
enum Lp {
    /// No rows: the whole space (no solver needed).
    Unconstrained,
    /// Clarabel, built over the rows.
    Clarabel(Box<DefaultSolver<f64>>),
    /// Clarabel refused the data (its message): every LP is [`LpOutcome::Failed`].
    Refused(String),
}

impl std::fmt::Debug for LpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LpSolver")
            .field("dim", &self.dim)
            .field("rows", &self.rhs.len())
            .finish()
    }
}

impl LpSolver {
    /// A solver over `{z : H z <= h}`.
    pub fn new(h_mat: &DMatrix<f64>, h_vec: &DVector<f64>) -> Self {
        Self::with_settings(h_mat, h_vec, lp_settings())
    }

    fn with_settings(
        h_mat: &DMatrix<f64>,
        h_vec: &DVector<f64>,
        settings: DefaultSettings<f64>,
    ) -> Self {
        let dim = h_mat.ncols();
        let rhs: Vec<f64> = h_vec.iter().copied().collect();
        let solver = if h_mat.nrows() == 0 {
            Lp::Unconstrained
        } else {
            let p = CscMatrix::<f64>::zeros((dim, dim));
            let q = vec![0.0; dim];
            let cones = [SupportedConeT::NonnegativeConeT(h_mat.nrows())];
            match DefaultSolver::new(&p, &q, &to_csc(h_mat), &rhs, &cones, settings) {
                Ok(solver) => Lp::Clarabel(Box::new(solver)),
                Err(err) => Lp::Refused(err.to_string()),
            }
        };
        LpSolver { solver, dim, rhs }
    }

    /// Why Clarabel refused to build this solver, if it did (then every LP is
    /// [`LpOutcome::Failed`]).
    #[must_use]
    pub fn refused(&self) -> Option<&str> {
        match &self.solver {
            Lp::Refused(why) => Some(why),
            Lp::Unconstrained | Lp::Clarabel(_) => None,
        }
    }

    /// Changes the right-hand side of row `i`.
    pub fn set_rhs(&mut self, i: usize, value: f64) {
        self.rhs[i] = value;
        if let Lp::Clarabel(s) = &mut self.solver {
            if s.update_b(&self.rhs).is_err() {
                // Same length as at construction and presolve is off, so Clarabel
                // accepts it; if it ever did not, no LP may use the stale data.
                self.solver = Lp::Refused(format!("right-hand side {i} rejected"));
            }
        }
    }

    /// Maximizes `c' z`.
    pub fn maximize(&mut self, c: &[f64]) -> LpOutcome {
        let solver = match &mut self.solver {
            Lp::Clarabel(solver) => solver,
            Lp::Refused(_) => return LpOutcome::Failed,
            Lp::Unconstrained => {
                return if c.iter().all(|&x| x == 0.0) {
                    LpOutcome::Max(0.0)
                } else {
                    LpOutcome::Unbounded
                };
            }
        };
        let q: Vec<f64> = c.iter().map(|x| -x).collect();
        if solver.update_q(&q).is_err() {
            return LpOutcome::Failed;
        }
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                LpOutcome::Max(-solver.solution.obj_val)
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                LpOutcome::Unbounded
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                LpOutcome::Empty
            }
            _ => LpOutcome::Failed,
        }
    }

    /// Per-coordinate `[lo, hi]` of the polytope (infinite where unbounded), padded
    /// by the LP tolerance so that it is a true outer bound.
    pub fn bounding_box(&mut self) -> Vec<(f64, f64)> {
        let pad = |v: f64| 1e-6 * (1.0 + v.abs());
        (0..self.dim)
            .map(|j| {
                let mut c = vec![0.0; self.dim];
                c[j] = 1.0;
                let hi = match self.maximize(&c) {
                    LpOutcome::Max(v) => v + pad(v),
                    _ => f64::INFINITY,
                };
                c[j] = -1.0;
                let lo = match self.maximize(&c) {
                    LpOutcome::Max(v) => -v - pad(v),
                    _ => f64::NEG_INFINITY,
                };
                (lo, hi)
            })
            .collect()
    }
}

/// True when row `pos` of the solver's polytope (normal `row.0`, bound `row.1`) is
/// needed: relaxing it by one unit (rows have unit norm) lets the maximum of its normal
/// exceed its bound exactly when the other rows do not imply it.
fn is_needed(lp: &mut LpSolver, pos: usize, row: &(DVector<f64>, f64), tol: f64) -> bool {
    lp.set_rhs(pos, row.1 + 1.0);
    let needed = !matches!(lp.maximize(row.0.as_slice()), LpOutcome::Max(v) if v <= row.1 + tol);
    lp.set_rhs(pos, row.1);
    needed
}

/// Maximizes `c' z` subject to `H z <= h`.
pub fn maximize(h_mat: &DMatrix<f64>, h_vec: &DVector<f64>, c: &[f64]) -> LpOutcome {
    LpSolver::new(h_mat, h_vec).maximize(c)
}

/// Maximum of `row' z` over a box, `None` if unbounded.
pub fn box_max(bbox: &[(f64, f64)], row: &[f64]) -> Option<f64> {
    let mut total = 0.0;
    for (&(lo, hi), &c) in bbox.iter().zip(row) {
        if c > 0.0 {
            if !hi.is_finite() {
                return None;
            }
            total += c * hi;
        } else if c < 0.0 {
            if !lo.is_finite() {
                return None;
            }
            total += c * lo;
        }
    }
    Some(total)
}

impl Polytope {
    /// Builds `{z : H z <= h}`.
    pub fn new(h_mat: DMatrix<f64>, h_vec: DVector<f64>) -> Self {
        Polytope { h_mat, h_vec }
    }

    /// Dimension of the space.
    pub fn dim(&self) -> usize {
        self.h_mat.ncols()
    }

    /// Number of halfspaces.
    pub fn rows(&self) -> usize {
        self.h_mat.nrows()
    }

    /// True when every constraint holds within `tol`.
    pub fn contains(&self, z: &DVector<f64>, tol: f64) -> bool {
        let v = &self.h_mat * z - &self.h_vec;
        v.iter().all(|&x| x <= tol)
    }

    /// Largest constraint violation at `z` (negative inside).
    pub fn max_violation(&self, z: &DVector<f64>) -> f64 {
        let v = &self.h_mat * z - &self.h_vec;
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// Maximizes `c' z` over the polytope.
    pub fn maximize(&self, c: &[f64]) -> LpOutcome {
        maximize(&self.h_mat, &self.h_vec, c)
    }

    /// The same set with redundant halfspaces removed (one LP per row) and rows
    /// scaled to unit norm. Duplicate rows are dropped first without an LP.
    pub fn remove_redundant(&self, tol: f64) -> Polytope {
        match self.remove_redundant_within(tol, &Budget::unlimited()) {
            Ok(polytope) => polytope,
            Err(_) => unreachable!("an unlimited budget is never spent"),
        }
    }

    /// [`Polytope::remove_redundant`] within `budget`, checked before every LP.
    ///
    /// # Errors
    ///
    /// [`Exhausted`] once the budget is spent.
    pub fn remove_redundant_within(
        &self,
        tol: f64,
        budget: &Budget,
    ) -> Result<Polytope, Exhausted> {
        let dim = self.dim();
        // Normalize rows and drop exact duplicates (keep the tightest).
        let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
        'outer: for i in 0..self.rows() {
            let row = self.h_mat.row(i).transpose();
            let norm = row.norm();
            if norm < 1e-12 {
                continue; // 0 <= h: trivially true when h >= 0 (an empty set is not handled here)
            }
            let r = row / norm;
            let b = self.h_vec[i] / norm;
            for (other, ob) in rows.iter_mut() {
                if (&*other - &r).amax() < 1e-10 {
                    *ob = ob.min(b);
                    continue 'outer;
                }
            }
            rows.push((r, b));
        }
        let h = DMatrix::from_fn(rows.len(), dim, |r, c| rows[r].0[c]);
        let hv = DVector::from_fn(rows.len(), |r, _| rows[r].1);
        let mut keep: Vec<bool> = vec![true; rows.len()];
        // Rows implied by the bounding box need no LP of their own.
        let mut lp = LpSolver::new(&h, &hv);
        let bbox = lp.bounding_box();
        for i in 0..rows.len() {
            if let Some(v) = box_max(&bbox, rows[i].0.as_slice()) {
                if v <= rows[i].1 - tol {
                    keep[i] = false;
                }
            }
        }
        let active = |keep: &[bool]| -> (DMatrix<f64>, DVector<f64>) {
            let idx: Vec<usize> = (0..rows.len()).filter(|&j| keep[j]).collect();
            (
                DMatrix::from_fn(idx.len(), dim, |r, c| rows[idx[r]].0[c]),
                DVector::from_fn(idx.len(), |r, _| rows[idx[r]].1),
            )
        };
        // Phase 1, in parallel: test every row against all the others. A row that is
        // needed now stays needed after removing redundant ones (the set is unchanged).
        let (h, hv) = active(&keep);
        let remaining: Vec<usize> = (0..rows.len()).filter(|&i| keep[i]).collect();
        // On rayon's pool (the caller's, when called from inside one), with one LP
        // solver per task, built for at least 16 rows (building one costs several LPs).
        let needed: Vec<bool> = remaining
            .par_iter()
            .enumerate()
            .with_min_len(16)
            .map_init(
                || LpSolver::new(&h, &hv),
                // Once the budget is spent the remaining rows are not tested.
                |lp, (pos, &i)| budget.check().is_err() || is_needed(lp, pos, &rows[i], tol),
            )
            .collect();
        budget.check()?;
        // Phase 2, in order: drop the candidates one at a time, re-testing each against
        // what is left, since two nearly parallel rows may each be redundant only
        // because of the other.
        let candidates: Vec<usize> = remaining
            .iter()
            .zip(&needed)
            .filter(|&(_, &n)| !n)
            .map(|(&i, _)| i)
            .collect();
        for i in candidates {
            budget.check()?;
            let (h, hv) = active(&keep);
            let pos = (0..i).filter(|&j| keep[j]).count();
            let mut lp = LpSolver::new(&h, &hv);
            if !is_needed(&mut lp, pos, &rows[i], tol) {
                keep[i] = false;
            }
        }
        let kept: Vec<usize> = (0..rows.len()).filter(|&i| keep[i]).collect();
        Ok(Polytope {
            h_mat: DMatrix::from_fn(kept.len(), dim, |r, c| rows[kept[r]].0[c]),
            h_vec: DVector::from_fn(kept.len(), |r, _| rows[kept[r]].1),
        })
    }

    /// Vertices of a bounded 2-D polytope, counter-clockwise from the smallest angle.
    pub fn vertices_2d(&self, tol: f64) -> Vec<[f64; 2]> {
        assert_eq!(self.dim(), 2, "vertices_2d needs a 2-D polytope");
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for i in 0..self.rows() {
            for j in (i + 1)..self.rows() {
                let (a1, b1, c1) = (self.h_mat[(i, 0)], self.h_mat[(i, 1)], self.h_vec[i]);
                let (a2, b2, c2) = (self.h_mat[(j, 0)], self.h_mat[(j, 1)], self.h_vec[j]);
                let det = a1 * b2 - a2 * b1;
                if det.abs() < 1e-12 {
                    continue;
                }
                let x = (c1 * b2 - c2 * b1) / det;
                let y = (a1 * c2 - a2 * c1) / det;
                let z = DVector::from_column_slice(&[x, y]);
                if self.contains(&z, tol)
                    && !pts
                        .iter()
                        .any(|p| (p[0] - x).abs() < tol && (p[1] - y).abs() < tol)
                {
                    pts.push([x, y]);
                }
            }
        }
        let cx = pts.iter().map(|p| p[0]).sum::<f64>() / pts.len().max(1) as f64;
        let cy = pts.iter().map(|p| p[1]).sum::<f64>() / pts.len().max(1) as f64;
        pts.sort_by(|p, q| {
            let ap = (p[1] - cy).atan2(p[0] - cx);
            let aq = (q[1] - cy).atan2(q[0] - cx);
            ap.total_cmp(&aq)
        });
        pts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Polytope {
        Polytope::new(
            DMatrix::from_row_slice(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]),
            DVector::from_element(4, 1.0),
        )
    }

    #[test]
    fn lp_on_box() {
        assert!(
            matches!(unit_box().maximize(&[1.0, 1.0]), LpOutcome::Max(v) if (v - 2.0).abs() < 1e-7)
        );
        let half = Polytope::new(
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DVector::from_element(1, 1.0),
        );
        assert_eq!(half.maximize(&[0.0, 1.0]), LpOutcome::Unbounded);
    }

    #[test]
    fn redundant_rows_are_removed_and_vertices_found() {
        let mut h = unit_box().h_mat.insert_row(4, 0.0);
        h[(4, 0)] = 1.0;
        h[(4, 1)] = 1.0;
        let mut v = unit_box().h_vec.insert_row(4, 5.0); // redundant
        let p = Polytope::new(h.clone(), v.clone()).remove_redundant(1e-9);
        assert_eq!(p.rows(), 4);
        v[4] = 1.0; // cuts a corner: 5 vertices
        let p = Polytope::new(h, v).remove_redundant(1e-9);
        assert_eq!(p.rows(), 5);
        assert_eq!(p.vertices_2d(1e-9).len(), 5);
    }

    #[test]
    fn a_solver_clarabel_refuses_fails_every_lp_instead_of_reading_as_no_rows() {
        let boxed = unit_box();
        // Built as a struct, so that only the solver's own check sees the bad value.
        let refused = DefaultSettings {
            direct_solve_method: "no-such-method".to_owned(),
            ..lp_settings()
        };
        let mut lp = LpSolver::with_settings(&boxed.h_mat, &boxed.h_vec, refused);
        assert!(
            lp.refused().is_some_and(|why| why.contains("settings")),
            "{:?}",
            lp.refused()
        );
        // Not "no rows" (which would read as the whole space: Max(0) or Unbounded).
        assert_eq!(lp.maximize(&[0.0, 0.0]), LpOutcome::Failed);
        assert_eq!(lp.maximize(&[1.0, 0.0]), LpOutcome::Failed);
        assert_eq!(
            lp.bounding_box(),
            vec![(f64::NEG_INFINITY, f64::INFINITY); 2],
            "an LP that failed bounds nothing"
        );
        let row = (DVector::from_column_slice(&[1.0, 0.0]), 1.0);
        assert!(
            is_needed(&mut lp, 0, &row, 1e-9),
            "an undecided row is kept"
        );
        // The same rows with working settings, and no rows at all.
        let mut ok = LpSolver::new(&boxed.h_mat, &boxed.h_vec);
        assert_eq!(ok.refused(), None);
        assert!(matches!(ok.maximize(&[1.0, 0.0]), LpOutcome::Max(v) if (v - 1.0).abs() < 1e-7));
        let mut free = LpSolver::new(&DMatrix::zeros(0, 2), &DVector::zeros(0));
        assert_eq!(free.maximize(&[0.0, 0.0]), LpOutcome::Max(0.0));
        assert_eq!(free.maximize(&[1.0, 0.0]), LpOutcome::Unbounded);
    }

    #[test]
    fn redundancy_removal_inside_a_thread_pool_gives_the_same_rows() {
        let mut h = unit_box().h_mat;
        let mut v = unit_box().h_vec;
        // Many redundant rows, so that the parallel phase splits into several tasks.
        for k in 0..60 {
            let angle = f64::from(k) * 0.1;
            let r = h.nrows();
            h = h.insert_row(r, 0.0);
            h[(r, 0)] = angle.cos();
            h[(r, 1)] = angle.sin();
            v = v.insert_row(r, 2.0);
        }
        let alone = Polytope::new(h.clone(), v.clone()).remove_redundant(1e-9);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        let inside = pool.install(|| Polytope::new(h, v).remove_redundant(1e-9));
        assert_eq!(alone, inside);
        assert_eq!(alone.rows(), 4, "only the box is needed");
    }
}
