//! The tapes ([`crate::tape`]) of a model's right-hand side `f`: `f` alone, to
//! simulate, and `f` with the entries of its Jacobian and of its rows' Hessians that are
//! not zero by their structure, which [`crate::linearize`] combines by the integrator's
//! chain rule. Built once per [`Dynamics`](crate::Dynamics). The values of `f` in both
//! are the bits of the expression tree, NaN included ([`crate::tape`], "One
//! arithmetic"); the derivatives drop structural zeros.

use std::fmt;

use crate::expr::Expr;
use crate::tape::{Builder, Slot, Tape};

/// The tapes of one [`Dynamics`](crate::Dynamics): `f` alone (to simulate), and `f` with its derivatives.
#[derive(Clone, PartialEq)]
pub(crate) struct Compiled {
    pub(crate) n: usize,
    pub(crate) p: usize,
    pub(crate) value: Tape,
    pub(crate) value_out: Vec<Slot>,
    pub(crate) derivatives: Tape,
    /// `f_i` in `derivatives`.
    pub(crate) f_out: Vec<Slot>,
    /// `(i, j, slot)` of `∂f_i/∂z_j`, not zero by structure.
    pub(crate) jacobian: Vec<(usize, usize, Slot)>,
    /// `(i, j, k, slot)` of `∂²f_i/∂z_j∂z_k`, `j <= k`, not zero by structure; empty
    /// when no Hessian is compiled.
    pub(crate) hessian: Vec<(usize, usize, usize, Slot)>,
    pub(crate) has_hessian: bool,
}

impl fmt::Debug for Compiled {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Compiled")
            .field("value_slots", &self.value.slots())
            .field("derivative_slots", &self.derivatives.slots())
            .field("hessian_entries", &self.hessian.len())
            .finish()
    }
}

impl Compiled {
    /// `(n, p)`: the compile-time sizes `N`, `P` of a caller specialized for them, or
    /// these tapes' own for `0`.
    pub(crate) fn sizes<const N: usize, const P: usize>(&self) -> (usize, usize) {
        debug_assert!(
            N == 0 || (N, P) == (self.n, self.p),
            "the sizes dispatched on"
        );
        (
            if N == 0 { self.n } else { N },
            if P == 0 { self.p } else { P },
        )
    }

    /// Compiles `f` (`n` expressions over `p` variables); the Hessian's tapes only when
    /// `with_hessian` (their size grows as `n p²`).
    pub(crate) fn new(f: &[Expr], p: usize, with_hessian: bool) -> Compiled {
        let n = f.len();
        let mut b = Builder::default();
        let roots: Vec<Slot> = f.iter().map(|e| b.lower(e)).collect();
        let (value, value_out) = b.finish(&roots);
        b.derivatives();
        let mut outputs = roots.clone();
        let mut jac_slots = Vec::with_capacity(n * p);
        for &r in &roots {
            for j in 0..p {
                jac_slots.push(b.derivative(r, j as u32));
            }
        }
        let mut hess_slots = Vec::new();
        if with_hessian {
            for i in 0..n {
                for j in 0..p {
                    for k in j..p {
                        let s = b.derivative(jac_slots[i * p + j], k as u32);
                        if !b.is_zero(s) {
                            hess_slots.push((i, j, k, s));
                        }
                    }
                }
            }
        }
        outputs.extend(jac_slots.iter().filter(|&&s| !b.is_zero(s)));
        outputs.extend(hess_slots.iter().map(|h| h.3));
        let (derivatives, renumbered) = b.finish(&outputs);
        let mut it = renumbered.into_iter();
        let f_out: Vec<Slot> = it.by_ref().take(n).collect();
        let jacobian = jac_slots
            .iter()
            .enumerate()
            .filter(|(_, s)| !b.is_zero(**s))
            .map(|(ij, _)| (ij / p, ij % p, it.next().expect("one slot per entry")))
            .collect();
        let hessian = hess_slots
            .iter()
            .map(|&(i, j, k, _)| (i, j, k, it.next().expect("one slot per entry")))
            .collect();
        Compiled {
            n,
            p,
            value,
            value_out,
            derivatives,
            f_out,
            jacobian,
            hessian,
            has_hessian: with_hessian,
        }
    }
}
