//! Small dense linear-algebra routines the control design needs: zero-order-hold
//! discretization, the discrete algebraic Riccati equation, definiteness and
//! stabilizability tests, and null spaces.

use nalgebra::{Complex, DMatrix, DVector, Schur, SymmetricEigen};

/// Zero-order-hold discretization of `x' = Ac x + Bc u` at period `dt_s`.
///
/// Uses the block matrix exponential `exp([[Ac, Bc], [0, 0]] dt) = [[A, B], [0, I]]`,
/// which is exact for piecewise-constant inputs (nalgebra's `exp` is a scaled and
/// squared Padé approximant).
pub fn zoh(ac: &DMatrix<f64>, bc: &DMatrix<f64>, dt_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = ac.nrows();
    let m = bc.ncols();
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(ac * dt_s));
    big.view_mut((0, n), (n, m)).copy_from(&(bc * dt_s));
    let e = big.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Result of [`dare`]: the stabilizing solution `P` and the LQR gain `K` (u = -K x).
#[derive(Debug, Clone)]
pub struct DareSolution {
    /// Stabilizing solution of `P = A'PA - A'PB (R + B'PB)^{-1} B'PA + Q`.
    pub p: DMatrix<f64>,
    /// Optimal gain `K = (R + B'PB)^{-1} B'PA`.
    pub k: DMatrix<f64>,
    /// Relative residual `||DARE(P)||_F / max(1, ||P||_F)`.
    pub relative_residual: f64,
    /// Doubling iterations used.
    pub iterations: usize,
}

/// Why [`dare`] found no stabilizing solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DareError {
    /// A matrix the algorithm must invert was singular.
    #[error("singular matrix in the Riccati iteration ({0})")]
    Singular(&'static str),
    /// The doubling iteration did not converge.
    #[error("the Riccati iteration did not converge in {0} steps")]
    NoConvergence(usize),
    /// The solution does not stabilize the closed loop (Q misses an unstable mode).
    #[error(
        "the LQR closed loop A - BK is not stable (spectral radius {0:.6}): (Q, A) is not detectable"
    )]
    NotStabilizing(f64),
}

/// Solves the discrete algebraic Riccati equation with the structure-preserving
/// doubling algorithm (SDA; Chu, Fan, Lin 2005), which converges quadratically, then
/// polishes with one Newton (Hewer) step and checks the residual.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, DareError> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let r_inv = r
        .clone()
        .cholesky()
        .ok_or(DareError::Singular("R"))?
        .inverse();
    let mut ak = a.clone();
    let mut gk = b * &r_inv * b.transpose();
    let mut hk = q.clone();
    let max_iter = 100;
    let mut iterations = 0;
    loop {
        iterations += 1;
        let w = &eye + &gk * &hk;
        let w_lu = w.lu();
        // V1 = W^{-1} A_k, V2 = G_k W^{-T} (G symmetric): G_k (I + H_k G_k)^{-1}
        let v1 = w_lu.solve(&ak).ok_or(DareError::Singular("I + G H"))?;
        let v2 = w_lu.solve(&gk).ok_or(DareError::Singular("I + G H"))?;
        let g_next = &gk + &ak * &v2 * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &v1;
        let a_next = &ak * &v1;
        let change = (&h_next - &hk).norm() / h_next.norm().max(1.0);
        ak = a_next;
        gk = (&g_next + g_next.transpose()) * 0.5;
        hk = (&h_next + h_next.transpose()) * 0.5;
        if change < 1e-13 || ak.norm() < 1e-200 {
            break;
        }
        if iterations >= max_iter {
            return Err(DareError::NoConvergence(max_iter));
        }
    }
    let mut p = hk;
    let mut k = lqr_gain(a, b, r, &p)?;
    // One Newton step: solve the Lyapunov equation of the closed loop for the
    // cost-to-go of K; this removes rounding left by the doubling iteration.
    if let Some(p_newton) = lyapunov_closed_loop(a, b, q, r, &k) {
        let k_newton = lqr_gain(a, b, r, &p_newton)?;
        if dare_residual(a, b, q, r, &p_newton) <= dare_residual(a, b, q, r, &p) {
            p = p_newton;
            k = k_newton;
        }
    }
    let rho = spectral_radius(&(a - b * &k));
    if rho.is_nan() || rho >= 1.0 {
        return Err(DareError::NotStabilizing(rho));
    }
    let relative_residual = dare_residual(a, b, q, r, &p) / p.norm().max(1.0);
    Ok(DareSolution {
        p,
        k,
        relative_residual,
        iterations,
    })
}

fn lqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, DareError> {
    let bt_p = b.transpose() * p;
    let lhs = r + &bt_p * b;
    lhs.lu()
        .solve(&(&bt_p * a))
        .ok_or(DareError::Singular("R + B'PB"))
}

/// Cost-to-go of the gain `K`: solves `P = Acl' P Acl + Q + K'RK` by vectorization.
fn lyapunov_closed_loop(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let acl = a - b * k;
    let rhs = q + k.transpose() * r * k;
    // vec(Acl' P Acl) = (Acl' ⊗ Acl') vec(P)
    let act = acl.transpose();
    let kron = act.kronecker(&act);
    let lhs = DMatrix::<f64>::identity(n * n, n * n) - kron;
    let vec_rhs = nalgebra::DVector::from_column_slice(rhs.as_slice());
    let sol = lhs.lu().solve(&vec_rhs)?;
    let p = DMatrix::from_column_slice(n, n, sol.as_slice());
    Some((&p + p.transpose()) * 0.5)
}

/// Frobenius norm of the DARE residual at `p`.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let bt_p = b.transpose() * p;
    let s = r + &bt_p * b;
    let Some(s_inv_bpa) = s.lu().solve(&(&bt_p * a)) else {
        return f64::INFINITY;
    };
    let res = a.transpose() * p * a - p - a.transpose() * p * b * s_inv_bpa + q;
    res.norm()
}

/// QR sweeps allowed per eigenvalue decomposition. nalgebra's own `eigenvalues` and
/// `complex_eigenvalues` iterate without limit, and some inputs (e.g. companion
/// matrices, nalgebra issue 611) make them loop forever; a spec is user input, so
/// every decomposition here is bounded and reports failure instead.
const MAX_QR_SWEEPS: usize = 10_000;

/// The eigenvalues of `m`, or `None` when the QR iteration does not converge within
/// `MAX_QR_SWEEPS` (10,000) (or `m` has non-finite entries).
pub fn eigenvalues(m: &DMatrix<f64>) -> Option<DVector<Complex<f64>>> {
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    Schur::try_new(m.clone(), f64::EPSILON, MAX_QR_SWEEPS).map(|s| s.complex_eigenvalues())
}

/// The eigenvalues of the Hermitian (or real symmetric) `m`, bounded as
/// [`eigenvalues`].
fn hermitian_eigenvalues<T>(m: DMatrix<T>) -> Option<DVector<f64>>
where
    T: nalgebra::ComplexField<RealField = f64>,
{
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    SymmetricEigen::try_new(m, f64::EPSILON, MAX_QR_SWEEPS).map(|e| e.eigenvalues)
}

/// Largest eigenvalue modulus; NaN when the eigenvalues cannot be computed.
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    eigenvalues(m).map_or(f64::NAN, |ev| {
        ev.iter().map(|c| c.norm()).fold(0.0, f64::max)
    })
}

/// Smallest eigenvalue of the symmetric part of `m`; NaN when it cannot be computed.
pub fn min_symmetric_eigenvalue(m: &DMatrix<f64>) -> f64 {
    hermitian_eigenvalues((m + m.transpose()) * 0.5).map_or(f64::NAN, |ev| {
        ev.iter().copied().fold(f64::INFINITY, f64::min)
    })
}

/// The eigenvalues of a matrix could not be computed (the bounded QR iteration did
/// not converge).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("its eigenvalues could not be computed (the QR iteration did not converge)")]
pub struct EigenError;

/// True when `m` equals its transpose to a relative tolerance.
pub fn is_symmetric(m: &DMatrix<f64>) -> bool {
    let scale = m.amax().max(1.0);
    (m - m.transpose()).amax() <= 1e-9 * scale
}

/// Popov-Belevitch-Hautus test: every eigenvalue with modulus >= 1 must be
/// controllable, i.e. `rank [A - λI, B] = n`. Returns the first uncontrollable
/// unstable eigenvalue, if any.
///
/// # Errors
///
/// [`EigenError`] when the eigenvalues of `A` or a rank test cannot be computed.
pub fn uncontrollable_unstable_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<Option<Complex<f64>>, EigenError> {
    let n = a.nrows();
    let m = b.ncols();
    let scale = a.amax().max(b.amax()).max(1.0);
    for lambda in eigenvalues(a).ok_or(EigenError)?.iter() {
        if lambda.norm() < 1.0 - 1e-9 {
            continue;
        }
        let mut pbh = DMatrix::<Complex<f64>>::zeros(n, n + m);
        for i in 0..n {
            for j in 0..n {
                let mut v = Complex::new(a[(i, j)], 0.0);
                if i == j {
                    v -= lambda;
                }
                pbh[(i, j)] = v;
            }
            for j in 0..m {
                pbh[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        // rank via the smallest singular value of the n x (n+m) matrix (take the
        // n x n Gram matrix, whose eigenvalues are the squared singular values).
        let gram = &pbh * pbh.adjoint();
        let min_sv2 = hermitian_eigenvalues(gram)
            .ok_or(EigenError)?
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        if min_sv2.max(0.0).sqrt() <= 1e-9 * scale {
            return Ok(Some(*lambda));
        }
    }
    Ok(None)
}

/// Orthonormal basis (as columns) of the null space of `m`, with a deterministic
/// sign: the entry of largest magnitude of each column is positive.
pub fn null_space(m: &DMatrix<f64>) -> DMatrix<f64> {
    let cols = m.ncols();
    let gram = m.transpose() * m;
    let scale = gram.amax().max(1.0);
    let eig = gram.symmetric_eigen();
    let mut basis: Vec<nalgebra::DVector<f64>> = Vec::new();
    for (i, &ev) in eig.eigenvalues.iter().enumerate() {
        if ev.abs() <= 1e-12 * scale {
            let mut v = eig.eigenvectors.column(i).into_owned();
            let imax = v.iamax();
            if v[imax] < 0.0 {
                v = -v;
            }
            // Snap round-off so that an axis-aligned null space prints as such.
            v.apply(|x| {
                if x.abs() < 1e-14 {
                    *x = 0.0;
                }
            });
            basis.push(v);
        }
    }
    // Deterministic order: by index of the largest entry.
    basis.sort_by_key(|v| v.iamax());
    if basis.is_empty() {
        DMatrix::zeros(cols, 0)
    } else {
        DMatrix::from_columns(&basis)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dare_scalar_matches_closed_form() {
        // x+ = a x + b u, cost q x^2 + r u^2: p solves b^2 p^2 + (r - a^2 r - q b^2) p - q r = 0.
        let (a, b, q, r) = (1.2_f64, 0.5_f64, 2.0_f64, 0.3_f64);
        let qa = b * b;
        let qb = r - a * a * r - q * b * b;
        let qc = -q * r;
        let p_exact = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        let sol = dare(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        assert!((sol.p[(0, 0)] - p_exact).abs() < 1e-10 * p_exact);
        assert!(sol.relative_residual < 1e-12);
    }

    #[test]
    fn dare_rejects_undetectable_unstable_mode() {
        // The unstable mode is not weighted by Q: the Riccati solution with P = 0 exists
        // but does not stabilize.
        let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let r = DMatrix::from_element(1, 1, 1.0);
        assert!(matches!(
            dare(&a, &b, &q, &r),
            Err(DareError::NotStabilizing(_))
        ));
    }

    #[test]
    fn pbh_finds_uncontrollable_unstable_mode() {
        let a = DMatrix::from_row_slice(2, 2, &[1.5, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let mode = uncontrollable_unstable_mode(&a, &b).unwrap().unwrap();
        assert!((mode.re - 1.5).abs() < 1e-12);
        let b_ok = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        assert!(uncontrollable_unstable_mode(&a, &b_ok).unwrap().is_none());
    }

    #[test]
    fn null_space_of_integrator_equilibria() {
        // [A - I, B] for a double integrator: equilibria are (p, 0) with u = 0.
        let m = DMatrix::from_row_slice(2, 3, &[0.0, 0.1, 0.005, 0.0, 0.0, 0.1]);
        let ns = null_space(&m);
        assert_eq!(ns.ncols(), 1);
        assert!((ns[(0, 0)] - 1.0).abs() < 1e-12);
        assert_eq!(ns[(1, 0)], 0.0);
    }

    /// nalgebra issue 611: this companion matrix (x^11 = c) made nalgebra's unbounded
    /// Schur iteration loop forever. The bounded one converges on it (nalgebra 0.34)
    /// to eigenvalues of modulus c^(1/11), and the PBH test answers.
    #[test]
    fn eigenvalues_of_a_companion_matrix() {
        let n = 11;
        let c = 1.774_809_211_101_797_7;
        let mut a = DMatrix::zeros(n, n);
        a[(0, n - 1)] = c;
        for i in 1..n {
            a[(i, i - 1)] = 1.0;
        }
        let ev = eigenvalues(&a).expect("converges within the bound");
        assert_eq!(ev.len(), n);
        for z in ev.iter() {
            assert!((z.norm() - c.powf(1.0 / 11.0)).abs() < 1e-9, "{z}");
        }
        // Controllable from the first state (a companion form).
        let b = DMatrix::from_fn(n, 1, |i, _| if i == 0 { 1.0 } else { 0.0 });
        assert_eq!(uncontrollable_unstable_mode(&a, &b), Ok(None));
    }

    #[test]
    fn non_finite_matrices_have_no_eigenvalues() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, f64::NAN, 0.0, 1.0]);
        assert!(eigenvalues(&a).is_none());
        assert!(spectral_radius(&a).is_nan());
        assert!(min_symmetric_eigenvalue(&a).is_nan());
    }
}
