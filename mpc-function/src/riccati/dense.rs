//! The small dense kernels of the Riccati solver: the state and input dimensions as
//! compile-time constants or runtime values, the Cholesky factorization and its solves,
//! and the reductions over the rows.

// The dense kernels index small row-major matrices by row and column; index loops mirror
// the formulas of the module docs.
#![allow(clippy::needless_range_loop)]

/// Independent accumulators of the reductions over the rows.
pub(super) const LANES: usize = 4;

/// The state and input dimensions, as compile-time constants ([`Fixed`]) or runtime
/// values ([`Dynamic`]).
pub(super) trait Dims: Copy {
    fn n(self) -> usize;
    fn m(self) -> usize;
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Fixed<const N: usize, const M: usize>;

impl<const N: usize, const M: usize> Dims for Fixed<N, M> {
    #[inline(always)]
    fn n(self) -> usize {
        N
    }
    #[inline(always)]
    fn m(self) -> usize {
        M
    }
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Dynamic {
    pub(super) n: usize,
    pub(super) m: usize,
}

impl Dims for Dynamic {
    fn n(self) -> usize {
        self.n
    }
    fn m(self) -> usize {
        self.m
    }
}

/// `a'b` and `‖c‖∞` (of equally long slices), in [`LANES`] independent accumulators.
#[inline]
pub(super) fn dot_and_inf_norm(a: &[f64], b: &[f64], c: &[f64]) -> (f64, f64) {
    let (mut dot, mut inf) = ([0.0; LANES], [0.0f64; LANES]);
    let (ac, bc, cc) = (
        a.chunks_exact(LANES),
        b.chunks_exact(LANES),
        c.chunks_exact(LANES),
    );
    let (ar, br, cr) = (ac.remainder(), bc.remainder(), cc.remainder());
    for ((ac, bc), cc) in ac.zip(bc).zip(cc) {
        for l in 0..LANES {
            dot[l] += ac[l] * bc[l];
            let x = cc[l].abs();
            inf[l] = if x > inf[l] { x } else { inf[l] };
        }
    }
    for ((&a, &b), &c) in ar.iter().zip(br).zip(cr) {
        dot[0] += a * b;
        let x = c.abs();
        inf[0] = if x > inf[0] { x } else { inf[0] };
    }
    let inf = inf.iter().fold(0.0f64, |a, &b| if b > a { b } else { a });
    (dot.iter().sum(), inf)
}

pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub(super) fn inf_norm(a: &[f64]) -> f64 {
    a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()))
}

/// In-place Cholesky `M = L L'` of a row-major `dim x dim` matrix: the strictly lower
/// triangle of `L` written below the diagonal and `1 / L_jj` on it (so that solves
/// multiply instead of divide), upper triangle left as is; for `dim = 1`, `1 / M` itself
/// (no square root). `false` if a pivot is not positive.
#[inline]
pub(super) fn cholesky(a: &mut [f64], dim: usize) -> bool {
    if dim == 1 {
        let d = a[0];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        a[0] = 1.0 / d;
        return true;
    }
    for j in 0..dim {
        let mut d = a[j * dim + j];
        for k in 0..j {
            d -= a[j * dim + k] * a[j * dim + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d.sqrt();
        a[j * dim + j] = inv;
        for i in j + 1..dim {
            let mut acc = a[i * dim + j];
            for k in 0..j {
                acc -= a[i * dim + k] * a[j * dim + k];
            }
            a[i * dim + j] = acc * inv;
        }
    }
    true
}

/// Solves `L L' x = b` in place with the factor of [`cholesky`].
#[inline]
pub(super) fn cholesky_solve(l: &[f64], dim: usize, b: &mut [f64]) {
    if dim == 1 {
        b[0] *= l[0];
        return;
    }
    for i in 0..dim {
        let mut acc = b[i];
        for k in 0..i {
            acc -= l[i * dim + k] * b[k];
        }
        b[i] = acc * l[i * dim + i];
    }
    for i in (0..dim).rev() {
        let mut acc = b[i];
        for k in i + 1..dim {
            acc -= l[k * dim + i] * b[k];
        }
        b[i] = acc * l[i * dim + i];
    }
}

/// Solves `L L' X = B` in place for a row-major `dim x cols` right-hand side `B`.
#[inline]
pub(super) fn cholesky_solve_rows(l: &[f64], dim: usize, cols: usize, b: &mut [f64]) {
    if dim == 1 {
        let f = l[0];
        for x in &mut b[..cols] {
            *x *= f;
        }
        return;
    }
    for i in 0..dim {
        for k in 0..i {
            let f = l[i * dim + k];
            for c in 0..cols {
                b[i * cols + c] -= f * b[k * cols + c];
            }
        }
        let f = l[i * dim + i];
        for c in 0..cols {
            b[i * cols + c] *= f;
        }
    }
    for i in (0..dim).rev() {
        for k in i + 1..dim {
            let f = l[k * dim + i];
            for c in 0..cols {
                b[i * cols + c] -= f * b[k * cols + c];
            }
        }
        let f = l[i * dim + i];
        for c in 0..cols {
            b[i * cols + c] *= f;
        }
    }
}
