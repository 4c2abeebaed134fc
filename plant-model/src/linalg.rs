//! Small dense linear-algebra routines the control design needs: zero-order-hold
//! discretization, the discrete algebraic Riccati equation, definiteness and
//! stabilizability tests, and null spaces.

use nalgebra::{Complex, DMatrix, DVector, Schur, SymmetricEigen};

/// Zero-order-hold discretization of `x' = Ac x + Bc u` at period `dt_s`.
///
/// Uses the block matrix exponential `exp([[Ac, Bc], [0, 0]] dt) = [[A, B], [0, I]]`,
/// which is exact for piecewise-constant inputs (nalgebra's `exp` is a scaled and
/// squared Padé approximant).
///
/// Entries that overflow are left non-finite, and a model too large to exponentiate
/// ([`ZohError::TooLarge`], [`ZohError::NotFinite`] of the product) gives matrices of NaN;
/// [`try_zoh`] is the same discretization with an error that says why.
pub fn zoh(ac: &DMatrix<f64>, bc: &DMatrix<f64>, dt_s: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    match exponential(ac, bc, dt_s) {
        Ok((e, _)) => split_zoh(&e, ac.nrows(), bc.ncols()),
        Err(_) => (
            DMatrix::from_element(ac.nrows(), ac.ncols(), f64::NAN),
            DMatrix::from_element(bc.nrows(), bc.ncols(), f64::NAN),
        ),
    }
}

/// The largest 1-norm of `[[Ac, Bc], [0, 0]] dt` that [`try_zoh`] exponentiates.
///
/// nalgebra's `exp` squares `2^s` times, with `s` from the norms of the matrix's powers up
/// to the tenth; beyond about `1e30` these overflow and `s` becomes `u64::MAX`, a loop
/// that does not end. A physical model is far below: a mode of rate `lambda` has
/// `|lambda| dt` above 710 only when its exponential over- or underflows anyway.
pub const ZOH_MAX_NORM: f64 = 1e30;

/// Why [`try_zoh`] gives no discrete model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ZohError {
    /// The scaled continuous model `Ac dt` or `Bc dt` is not finite (an entry times the
    /// sample time overflows).
    #[error(
        "{matrix} times the sample time ({dt_s} s) is not finite: {matrix}[{row}][{col}] dt overflows"
    )]
    Product {
        /// `Ac` or `Bc`.
        matrix: &'static str,
        /// Row of the first entry that overflows.
        row: usize,
        /// Its column.
        col: usize,
        /// The sample time.
        dt_s: f64,
    },
    /// The scaled model is too large to exponentiate ([`ZOH_MAX_NORM`]).
    #[error(
        "continuous-time model times the sample time too large to discretize: the 1-norm of [Ac Bc] dt is {norm:e}, at most {max:e}",
        max = ZOH_MAX_NORM
    )]
    TooLarge {
        /// The 1-norm of `[[Ac, Bc], [0, 0]] dt`.
        norm: f64,
    },
    /// The matrix exponential overflows: the discretized `A` or `B` has an entry that is
    /// not finite.
    #[error(
        "the discretized {matrix} is not finite ({matrix}[{row}][{col}] = {value}): exp(Ac dt) overflows, continuous-time Ac times the sample time too large (1-norm of [Ac Bc] dt = {norm:e})"
    )]
    NotFinite {
        /// `A` or `B`.
        matrix: &'static str,
        /// Row of its first entry that is not finite (row by row).
        row: usize,
        /// Its column.
        col: usize,
        /// The entry.
        value: f64,
        /// The 1-norm of `[[Ac, Bc], [0, 0]] dt`.
        norm: f64,
    },
}

/// [`zoh`], or why the continuous model has no finite discretization at `dt_s`: a
/// product `Ac dt`, `Bc dt` that overflows, a norm beyond [`ZOH_MAX_NORM`], or an
/// exponential that overflows (naming the first entry of the discretized `A` or `B`
/// that is not finite).
///
/// # Errors
///
/// [`ZohError`], saying which.
pub fn try_zoh(
    ac: &DMatrix<f64>,
    bc: &DMatrix<f64>,
    dt_s: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ZohError> {
    let (n, m) = (ac.nrows(), bc.ncols());
    let (e, norm) = exponential(ac, bc, dt_s)?;
    let (a, b) = split_zoh(&e, n, m);
    for (matrix, x) in [("A", &a), ("B", &b)] {
        if let Some((row, col)) = first_non_finite(x) {
            return Err(ZohError::NotFinite {
                matrix,
                row,
                col,
                value: x[(row, col)],
                norm,
            });
        }
    }
    Ok((a, b))
}

/// `exp([[Ac, Bc], [0, 0]] dt)` and the 1-norm of its argument, checked against
/// overflow of the argument and [`ZOH_MAX_NORM`].
fn exponential(
    ac: &DMatrix<f64>,
    bc: &DMatrix<f64>,
    dt_s: f64,
) -> Result<(DMatrix<f64>, f64), ZohError> {
    let n = ac.nrows();
    let m = bc.ncols();
    let mut big = DMatrix::<f64>::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(ac * dt_s));
    big.view_mut((0, n), (n, m)).copy_from(&(bc * dt_s));
    if let Some((row, col)) = first_non_finite(&big) {
        let (matrix, col) = if col < n {
            ("Ac", col)
        } else {
            ("Bc", col - n)
        };
        return Err(ZohError::Product {
            matrix,
            row,
            col,
            dt_s,
        });
    }
    let norm = big.column_iter().map(|c| c.lp_norm(1)).fold(0.0, f64::max);
    if norm > ZOH_MAX_NORM {
        return Err(ZohError::TooLarge { norm });
    }
    Ok((big.exp(), norm))
}

fn split_zoh(e: &DMatrix<f64>, n: usize, m: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// The first entry of `m` (row by row) that is not finite.
fn first_non_finite(m: &DMatrix<f64>) -> Option<(usize, usize)> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .find(|&(i, j)| !m[(i, j)].is_finite())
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
///
/// Memory is `O(n^2)`: the doubling iteration holds a few `n x n` matrices (`A_k`,
/// `G_k`, `H_k`, the LU factors of `I + G_k H_k` and its two solves), and so does the
/// Newton step, whose Lyapunov equation is solved by doubling as well
/// ([`stein_doubling`]); [`dense_design_bytes`] bounds a whole design's. Time is
/// `O(n^3)` per step of either iteration.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, DareError> {
    dare_polished_by(a, b, q, r, lyapunov_closed_loop)
}

/// [`dare`] with `cost_to_go(a, b, q, r, k)` as the Lyapunov solve of its Newton step
/// (the unit tests compare [`lyapunov_closed_loop`] with the vectorized solve it
/// replaced).
fn dare_polished_by(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    cost_to_go: impl Fn(
        &DMatrix<f64>,
        &DMatrix<f64>,
        &DMatrix<f64>,
        &DMatrix<f64>,
        &DMatrix<f64>,
    ) -> Option<DMatrix<f64>>,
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
    if let Some(p_newton) = cost_to_go(a, b, q, r, &k) {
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

/// Cost-to-go of the gain `K`: the solution of the Stein (discrete Lyapunov) equation
/// of its closed loop, `P = Acl' P Acl + C` with `Acl = A - BK` and `C = Q + K'RK`
/// ([`stein_doubling`]); `None` when the doubling iteration does not converge (the
/// closed loop is not Schur stable).
fn lyapunov_closed_loop(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let acl = a - b * k;
    let c = q + k.transpose() * r * k;
    stein_doubling(&acl, &c)
}

/// Steps allowed to [`stein_doubling`]. After `k` steps the iteration has summed the
/// first `2^k` terms of the series: 64 steps are `1.8e19` of them, which only a closed
/// loop with spectral radius within `1e-18` of 1 needs (it is then not stable in
/// floating point), so hitting the limit means divergence.
const STEIN_MAX_STEPS: usize = 64;

/// The relative bound on the rest of the series at which [`stein_doubling`] stops:
/// below the rounding of the sum itself (a sixteenth of the machine epsilon).
const STEIN_TOLERANCE: f64 = f64::EPSILON / 16.0;

/// Solves the Stein equation `P = A' P A + C` (`C` symmetric) by the doubling (Smith)
/// iteration, in `O(n^2)` memory and `O(n^3)` time per step.
///
/// When `A` is Schur stable (spectral radius `rho < 1`) the solution is the series
/// `P = sum_{j >= 0} (A')^j C A^j`. The iteration
///
/// ```text
/// P_0 = C,  A_0 = A,
/// P_{k+1} = P_k + A_k' P_k A_k,  A_{k+1} = A_k A_k
/// ```
///
/// keeps `A_k = A^(2^k)` and `P_k = sum_{j < 2^k} (A')^j C A^j`, doubling the number of
/// terms summed at each step (quadratic convergence: `||A_k|| ~ rho^(2^k)`). What is
/// left is `P - P_k = sum_{i >= 1} (A_k')^i P_k A_k^i`, whose 2-norm is at most
/// `||P_k|| a^2 / (1 - a^2)` with `a = ||A_k||_2 <= ||A_k||_F`; the iteration stops once
/// that bound (with the Frobenius norm) is below `STEIN_TOLERANCE` (`eps / 16`).
/// Steps: about `log2(37 / -ln rho)`, 6 for `rho = 0.5`, 15 for `rho = 0.999`.
///
/// For a positive semidefinite `C` (the LQR's `Q + K'RK`) every term is positive
/// semidefinite, so the sum has no cancellation. Its rounding grows with `||A_k||^2`,
/// which a closed loop far from normal makes large for a few steps (`||Acl||_F = 248`
/// with spectral radius 0.83 in the unit tests), so the sum is followed by one step of
/// iterative refinement: `P += ΔP` where `ΔP` solves the same equation with the residual
/// `C + A'PA - P` for `C`. That brings the residual to the vectorized solve's level or
/// below (on the tests' worst case `9.6e-11 -> 8.4e-13` relative, the vectorized one
/// `9.9e-13`); the two solutions then differ by about `eps` times the conditioning of
/// `P`, which is what the equation allows.
///
/// Memory: `A_k`, its transpose, `A_k'P_k`, `P_k`, the square being formed and, for
/// the refinement, the first solution: six `n x n` matrices beside the arguments (the
/// vectorized form `(I - A' (x) A') vec P = vec C` it replaces held an `n^2 x n^2` one,
/// 12.8 GB at `n = 200`). Time: `3 n^3` multiply-adds per step, twice.
///
/// `None` when the iteration does not converge within `STEIN_MAX_STEPS` (64) steps or
/// leaves the finite numbers (`A` is not Schur stable, or its powers overflow before
/// they decay).
///
/// # Panics
///
/// When `A` is not square or `C` not of its size.
pub fn stein_doubling(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    assert_eq!(a.shape(), (n, n), "stein_doubling: A must be square");
    assert_eq!(c.shape(), (n, n), "stein_doubling: C must be n x n");
    let mut p = doubling_sum(a, c.clone())?;
    // One step of iterative refinement: the correction solves the same equation with
    // the residual `C + A'PA - P` for C.
    let mut residual = c.clone();
    {
        let at = a.transpose();
        let atp = &at * &p;
        residual.gemm(1.0, &atp, a, 1.0);
    }
    residual -= &p;
    symmetrize(&mut residual);
    p += doubling_sum(a, residual)?;
    symmetrize(&mut p);
    Some(p)
}

/// The series `sum_{j >= 0} (A')^j C A^j` by doubling ([`stein_doubling`]).
fn doubling_sum(a: &DMatrix<f64>, c: DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut at = ak.transpose();
    let mut p = c;
    let mut atp = DMatrix::<f64>::zeros(n, n);
    let mut square = DMatrix::<f64>::zeros(n, n);
    for _ in 0..STEIN_MAX_STEPS {
        // P <- P + A_k' P A_k
        atp.gemm(1.0, &at, &p, 0.0);
        p.gemm(1.0, &atp, &ak, 1.0);
        symmetrize(&mut p);
        // A_k <- A_k^2
        square.gemm(1.0, &ak, &ak, 0.0);
        std::mem::swap(&mut ak, &mut square);
        ak.transpose_to(&mut at);
        let a2 = ak.norm_squared();
        if !a2.is_finite() || !p.iter().all(|x| x.is_finite()) {
            return None;
        }
        if a2 < 1.0 && a2 / (1.0 - a2) <= STEIN_TOLERANCE {
            return Some(p);
        }
    }
    None
}

/// Replaces `m` by its symmetric part `(m + m') / 2`, in place.
fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for j in 0..n {
        for i in 0..j {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// An upper bound on the memory that the dense linear algebra of a design of `states`
/// states and `inputs` inputs holds at its peak, in bytes: the spec's checks when it is
/// read (`Q` and `R` definite, the eigenvalues of `A` and the PBH test of each unstable
/// one, in complex arithmetic) and [`crate::Design::new`] without its terminal set (the
/// DARE with its Newton step, the closed loop's spectral radius, the equilibrium null
/// space), the spec's and the design's own matrices included. For whoever refuses a spec
/// too large before designing it.
///
/// Every step is `O((n + m)^2)` in memory, so the bound is [`DENSE_DESIGN_MATRICES`]
/// (40) `f64` matrices of `(n + m)^2` entries. Measured, as the growth of the peak
/// resident memory from before the spec was read: 18.7 such matrices at 1000 states and
/// 4 inputs (151 MB; spectral radius of `A` 0.9), 23.2 at 500 states (`A` unstable, so
/// the PBH tests run), 18.6 to 27.0 at 200 states (7 to 9 MB), the most relative to the
/// bound on small designs, where the allocator's own overhead counts;
/// `tests/large_designs.rs` checks it at 200 states. Not counted: the spec's text and
/// its parsed rows (about 20 bytes per written number), and the terminal set, whose
/// size depends on its rows rather than on `n` and `m` alone.
///
/// Saturates at `u64::MAX`.
#[must_use]
pub fn dense_design_bytes(states: usize, inputs: usize) -> u64 {
    let side = u64::try_from(states.saturating_add(inputs)).unwrap_or(u64::MAX);
    side.saturating_mul(side)
        .saturating_mul(DENSE_DESIGN_MATRICES)
        .saturating_mul(8)
}

/// The number of `(n + m) x (n + m)` `f64` matrices that [`dense_design_bytes`] counts.
pub const DENSE_DESIGN_MATRICES: u64 = 40;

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
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    /// The vectorized solve that `lyapunov_closed_loop` replaced, kept as the reference:
    /// `vec(Acl' P Acl) = (Acl' (x) Acl') vec(P)`, an `n^2 x n^2` LU.
    fn lyapunov_kronecker(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        k: &DMatrix<f64>,
    ) -> Option<DMatrix<f64>> {
        let n = a.nrows();
        let acl = a - b * k;
        let rhs = q + k.transpose() * r * k;
        let act = acl.transpose();
        let kron = act.kronecker(&act);
        let lhs = DMatrix::<f64>::identity(n * n, n * n) - kron;
        let vec_rhs = nalgebra::DVector::from_column_slice(rhs.as_slice());
        let sol = lhs.lu().solve(&vec_rhs)?;
        let p = DMatrix::from_column_slice(n, n, sol.as_slice());
        Some((&p + p.transpose()) * 0.5)
    }

    /// The Stein equation `P = A'PA + C` by the same vectorized solve.
    fn stein_kronecker(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        let n = a.nrows();
        lyapunov_kronecker(
            a,
            &DMatrix::zeros(n, 1),
            c,
            &DMatrix::identity(1, 1),
            &DMatrix::zeros(1, n),
        )
    }

    fn relative(x: &DMatrix<f64>, reference: &DMatrix<f64>) -> f64 {
        (x - reference).norm() / reference.norm()
    }

    fn gaussian(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| rng.sample(StandardNormal))
    }

    /// A random `n x n` matrix scaled to spectral radius `rho`.
    fn with_radius(rng: &mut ChaCha8Rng, n: usize, rho: f64) -> DMatrix<f64> {
        let a = gaussian(rng, n, n);
        let r0 = spectral_radius(&a);
        a * (rho / r0)
    }

    #[test]
    fn stein_doubling_matches_the_kronecker_solve_on_random_stable_systems() {
        let mut rng = ChaCha8Rng::seed_from_u64(27);
        let mut worst = 0.0_f64;
        for case in 0..120 {
            let n = 1 + case % 12;
            let rho = [0.05, 0.5, 0.9, 0.99, 0.999][case % 5];
            let a = with_radius(&mut rng, n, rho);
            let g = gaussian(&mut rng, n, n);
            // Positive semidefinite as the LQR's Q + K'RK, and (one case in four)
            // symmetric indefinite, which the doubling solves as well.
            let c = if case % 4 == 3 {
                &g + g.transpose()
            } else {
                &g * g.transpose()
            };
            let reference = stein_kronecker(&a, &c).expect("I - A' (x) A' is regular");
            let p = stein_doubling(&a, &c).expect("A is Schur stable");
            let rel = relative(&p, &reference);
            assert!(
                rel <= 1e-10,
                "case {case}: n {n}, rho {rho}: relative {rel:e}"
            );
            let residual = (&p - a.transpose() * &p * &a - &c).norm() / p.norm();
            assert!(residual <= 1e-12, "case {case}: residual {residual:e}");
            assert_eq!(p, p.transpose(), "case {case}: symmetric");
            worst = worst.max(rel);
        }
        eprintln!("stein doubling against Kronecker: worst relative difference {worst:e}");
    }

    #[test]
    fn stein_doubling_matches_the_kronecker_solve_at_thirty_states() {
        let mut rng = ChaCha8Rng::seed_from_u64(30);
        let a = with_radius(&mut rng, 30, 0.97);
        let g = gaussian(&mut rng, 30, 30);
        let c = &g * g.transpose();
        let reference = stein_kronecker(&a, &c).unwrap();
        let p = stein_doubling(&a, &c).unwrap();
        assert!(relative(&p, &reference) <= 1e-10);
    }

    #[test]
    fn stein_doubling_refuses_a_matrix_that_is_not_schur_stable() {
        let c = DMatrix::<f64>::identity(2, 2);
        // Unstable: the powers grow until they overflow.
        let unstable = DMatrix::from_row_slice(2, 2, &[1.01, 0.3, 0.0, 0.5]);
        assert_eq!(stein_doubling(&unstable, &c), None);
        // On the unit circle (exactly, in floating point: a permutation, whose powers
        // are exact): the sum grows without end and the steps run out.
        let swap = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        assert_eq!(stein_doubling(&swap, &c), None);
        // Stable but far from normal: powers grow a long way before they decay.
        let shear = DMatrix::from_row_slice(2, 2, &[0.9, 1e6, 0.0, 0.9]);
        let p = stein_doubling(&shear, &c).expect("stable");
        let reference = stein_kronecker(&shear, &c).unwrap();
        assert!(relative(&p, &reference) <= 1e-10);
    }

    /// `dare` with the doubling Newton step against `dare` with the vectorized one, on
    /// random systems (unstable ones included, several inputs).
    #[test]
    fn dare_with_the_doubling_newton_step_matches_the_kronecker_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..60 {
            let n = 1 + case % 10;
            let m = 1 + case % 3;
            let rho = [0.5, 0.95, 1.2, 1.02][case % 4];
            let a = with_radius(&mut rng, n, rho);
            let b = gaussian(&mut rng, n, m);
            let g = gaussian(&mut rng, n, n);
            let q = &g * g.transpose() * 0.1 + DMatrix::identity(n, n) * 1e-2;
            let h = gaussian(&mut rng, m, m);
            let r = &h * h.transpose() + DMatrix::identity(m, m);
            let new = dare(&a, &b, &q, &r).unwrap();
            let old = dare_polished_by(&a, &b, &q, &r, lyapunov_kronecker).unwrap();
            let (dp, dk) = (relative(&new.p, &old.p), relative(&new.k, &old.k));
            // The Lyapunov equation's sensitivity grows with the conditioning of P:
            // two solutions with residuals at rounding level differ by up to about
            // eps * kappa(P) (measured: 2e-15 and 3e-15 times kappa on the two cases
            // with kappa 4e4 and 4e6; the rest differ by rounding alone). 1e-14 kappa is
            // 1e-10 for kappa up to 1e4.
            let sv = new.p.clone().svd(false, false).singular_values;
            let kappa = sv.max() / sv.min();
            assert!(
                dp <= 1e-14 * kappa && dk <= 1e-14 * kappa,
                "case {case}: P {dp:e}, K {dk:e}, kappa(P) {kappa:e}"
            );
            // As accurate as the vectorized Newton step (measured: at most 2.4 times its
            // residual, on case 18, and 3.6 times smaller on case 42).
            assert!(
                new.relative_residual <= 1e-12
                    && new.relative_residual <= 4.0 * old.relative_residual + 1e-16,
                "case {case}: residual {:e}, vectorized {:e}",
                new.relative_residual,
                old.relative_residual
            );
        }
    }

    /// The catalog's designs: `K` and `P` within 1e-12 of what the vectorized Newton step
    /// gave (printed: whether they are the same bits).
    #[test]
    fn catalog_designs_are_those_of_the_kronecker_newton_step() {
        for name in crate::catalog::NAMES {
            let spec = crate::catalog::get(name).unwrap();
            let (a, b, q, r) = (&spec.a, &spec.b, &spec.q, &spec.r);
            let new = dare(a, b, q, r).unwrap();
            let old = dare_polished_by(a, b, q, r, lyapunov_kronecker).unwrap();
            let (dp, dk) = (relative(&new.p, &old.p), relative(&new.k, &old.k));
            eprintln!(
                "{name}: P relative {dp:e} (same bits: {}), K relative {dk:e} (same bits: {})",
                new.p == old.p,
                new.k == old.k
            );
            assert!(dp <= 1e-12 && dk <= 1e-12, "{name}: P {dp:e}, K {dk:e}");
        }
    }

    #[test]
    fn try_zoh_is_zoh_on_a_finite_model() {
        let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -2.0, -0.3]);
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (a, b) = try_zoh(&ac, &bc, 0.05).unwrap();
        let (a2, b2) = zoh(&ac, &bc, 0.05);
        assert_eq!((&a, &b), (&a2, &b2));
        // exp of the block matrix, directly.
        let mut big = DMatrix::zeros(3, 3);
        big.view_mut((0, 0), (2, 2)).copy_from(&(&ac * 0.05));
        big.view_mut((0, 2), (2, 1)).copy_from(&(&bc * 0.05));
        assert_eq!(a, big.exp().view((0, 0), (2, 2)).into_owned());
    }

    #[test]
    fn a_zoh_that_overflows_names_the_entry_and_the_cause() {
        // Only the second state's mode overflows: exp(800) = inf in A[1][1].
        let ac = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, 800.0]);
        let bc = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        let err = try_zoh(&ac, &bc, 1.0).unwrap_err();
        let ZohError::NotFinite {
            matrix, row, col, ..
        } = err
        else {
            panic!("{err:?}")
        };
        assert_eq!((matrix, row, col), ("A", 1, 1));
        let text = err.to_string();
        assert!(
            text.contains("the discretized A is not finite (A[1][1] = inf)"),
            "{text}"
        );
        assert!(
            text.contains("Ac times the sample time too large"),
            "{text}"
        );
        assert!(!text.contains("[0][0]"), "{text}");
        // An input through the overflowing mode: B overflows as well, A first.
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        assert!(matches!(
            try_zoh(&ac, &bc, 1.0),
            Err(ZohError::NotFinite {
                matrix: "A",
                row: 1,
                col: 1,
                ..
            })
        ));
    }

    #[test]
    fn a_zoh_whose_product_overflows_or_is_too_large_says_so() {
        let bc = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let ac = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1e308, 0.0]);
        let err = try_zoh(&ac, &bc, 10.0).unwrap_err();
        assert_eq!(
            err,
            ZohError::Product {
                matrix: "Ac",
                row: 1,
                col: 0,
                dt_s: 10.0
            }
        );
        assert_eq!(
            err.to_string(),
            "Ac times the sample time (10 s) is not finite: Ac[1][0] dt overflows"
        );
        let bc_huge = DMatrix::from_row_slice(2, 1, &[0.0, 1e308]);
        let ac_ok = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert!(matches!(
            try_zoh(&ac_ok, &bc_huge, 10.0),
            Err(ZohError::Product {
                matrix: "Bc",
                row: 1,
                col: 0,
                ..
            })
        ));
        // 1e40 per entry: nalgebra's exp would square 2^64 times; refused, and `zoh`
        // gives NaN at once.
        let ac_large = DMatrix::from_row_slice(2, 2, &[1e40, 1e40, -1e40, 1e40]);
        let err = try_zoh(&ac_large, &bc, 1.0).unwrap_err();
        assert!(
            matches!(err, ZohError::TooLarge { norm } if norm == 2e40),
            "{err:?}"
        );
        assert!(err.to_string().contains("2e40"), "{err}");
        let (a, b) = zoh(&ac_large, &bc, 1.0);
        assert!(a.iter().chain(b.iter()).all(|x| x.is_nan()));
    }

    #[test]
    fn dense_design_bytes_grows_with_the_square_and_saturates() {
        assert_eq!(dense_design_bytes(3, 1), 16 * DENSE_DESIGN_MATRICES * 8);
        assert_eq!(dense_design_bytes(200, 0) * 4, dense_design_bytes(400, 0));
        assert_eq!(dense_design_bytes(usize::MAX, 1), u64::MAX);
    }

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
