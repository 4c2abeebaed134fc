//! What "on a bound", "in the terminal set" and "the same model" mean: one definition
//! for the function, the controller and the harness.
//!
//! Every comparison of a computed number with a bound allows an amount relative to the
//! bound, [`allowance`]` = tol · (1 + |bound|)`: absolute near zero, relative for large
//! bounds, and infinite for an infinite bound (which is then never violated).
//!
//! | tolerance | checks | value |
//! |---|---|---|
//! | [`BOUND_TOL`] | an input or state on its bound: the function's test of a request's state, the controller's certification of a plan, the controller's snap of a request's state to a bound | `1e-6` |
//! | [`TERMINAL_TOL`] | a row of the terminal set `H e + G θ <= h` | `1e-6` |
//! | [`MODEL_TOL`] | a plan's states against the controller's own roll-out of its inputs, and its first state against the state asked about | `1e-6` |
//! | [`PLAN_TOL`] | the solvers' own check of a plan before they call it `optimal` | `1e-7` |
//! | [`ZERO_ROW`], [`SET_TOL`] | the geometry of a terminal set: a row that does not involve the state, and how far such a row may be violated before the reference is inadmissible | `1e-12`, `1e-9` |
//!
//! # Why these values, and why they nest
//!
//! - The interior-point solvers meet bounds to about `1e-8`, and an honest plan's states
//!   agree with the controller's roll-out to rounding (about `1e-15`), so `1e-6` is two
//!   orders of magnitude above any artefact of arithmetic. A 1% error in one entry of `B`
//!   shows up at `1e-4` after one step of an input at its bound, far above it.
//! - [`PLAN_TOL`] is ten times stricter than the certification's tolerances, so a plan
//!   that a solver calls `optimal` always passes the controller's bound and terminal
//!   checks (on the same model), with room for the roll-out's rounding.
//! - The controller snaps a request's state to a bound when it is outside by at most
//!   [`BOUND_TOL`] ([`snap`]), the same amount its certification allows a plan's
//!   predicted states: the prediction of a certified plan is then always sent as a state
//!   the function accepts ([`within`] with [`BOUND_TOL`]), which keeps recursive
//!   feasibility when the solver's rounding leaves a state 1e-11 outside its bound.
//!   A state outside by more is a real violation and is sent as it is.

/// An input or state within its bounds: [`within`]`(v, lo, hi, BOUND_TOL)`.
pub const BOUND_TOL: f64 = 1e-6;

/// A row `i` of the terminal set holds when `H_i e + G_i θ - h_i <= `[`allowance`]`(TERMINAL_TOL, h_i - G_i θ)`.
pub const TERMINAL_TOL: f64 = 1e-6;

/// The same model: `|x - x̄| <= `[`allowance`]`(MODEL_TOL, x̄)` per entry, where `x̄` is the
/// checker's own value.
pub const MODEL_TOL: f64 = 1e-6;

/// A solver's plan is `optimal` only if it meets every state bound and terminal row to
/// [`allowance`]`(PLAN_TOL, bound)`.
pub const PLAN_TOL: f64 = 1e-7;

/// A row of a terminal set whose largest entry in `H` is below this does not involve the
/// state: it constrains the reference only.
pub const ZERO_ROW: f64 = 1e-12;

/// A reference-only row of a terminal set may be violated by this much before the
/// reference counts as inadmissible (its set is empty); a terminal row may be dropped
/// for a reference only if the others keep it satisfied to within this.
pub const SET_TOL: f64 = 1e-9;

/// How far beyond `bound` a value may lie and still count as on it: `tol · (1 + |bound|)`.
#[must_use]
pub fn allowance(tol: f64, bound: f64) -> f64 {
    tol * (1.0 + bound.abs())
}

/// True when `lo - allowance(tol, lo) <= v <= hi + allowance(tol, hi)`; false for NaN.
#[must_use]
pub fn within(v: f64, lo: f64, hi: f64, tol: f64) -> bool {
    v >= lo - allowance(tol, lo) && v <= hi + allowance(tol, hi)
}

/// `v` set to the bound it exceeds by at most [`allowance`]`(BOUND_TOL, bound)`;
/// otherwise unchanged (inside, or a real violation).
#[must_use]
pub fn snap(v: f64, lo: f64, hi: f64) -> f64 {
    if v > hi && v <= hi + allowance(BOUND_TOL, hi) {
        hi
    } else if v < lo && v >= lo - allowance(BOUND_TOL, lo) {
        lo
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allowance_is_relative_with_an_absolute_floor() {
        assert_eq!(allowance(1e-6, 0.0), 1e-6);
        assert!((allowance(1e-6, -3.0) - 4e-6).abs() < 1e-18);
        assert_eq!(allowance(1e-6, f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn within_allows_the_allowance_and_no_more() {
        let (lo, hi) = (-0.2, 1.5);
        assert!(within(
            hi + 0.99 * allowance(BOUND_TOL, hi),
            lo,
            hi,
            BOUND_TOL
        ));
        assert!(!within(
            hi + 1.01 * allowance(BOUND_TOL, hi),
            lo,
            hi,
            BOUND_TOL
        ));
        assert!(within(
            lo - 0.99 * allowance(BOUND_TOL, lo),
            lo,
            hi,
            BOUND_TOL
        ));
        assert!(!within(
            lo - 1.01 * allowance(BOUND_TOL, lo),
            lo,
            hi,
            BOUND_TOL
        ));
        assert!(!within(f64::NAN, lo, hi, BOUND_TOL));
        assert!(within(1e300, lo, f64::INFINITY, BOUND_TOL));
        assert!(within(-1e300, f64::NEG_INFINITY, hi, BOUND_TOL));
    }

    #[test]
    fn snap_moves_only_what_is_within_the_allowance() {
        let (lo, hi) = (-0.5, 0.5);
        assert_eq!(snap(0.5 + 1e-9, lo, hi), 0.5);
        assert_eq!(snap(-0.5 - 1e-9, lo, hi), -0.5);
        assert_eq!(snap(0.3, lo, hi), 0.3);
        assert_eq!(snap(0.5 + 1e-5, lo, hi), 0.5 + 1e-5);
        // Whatever is snapped is accepted as on its bound, and whatever `within` accepts
        // is snapped onto `[lo, hi]`.
        for k in 0..=2000 {
            let v = hi + (k as f64 - 1000.0) * 2e-9;
            if within(v, lo, hi, BOUND_TOL) {
                let s = snap(v, lo, hi);
                assert!((lo..=hi).contains(&s), "{v} snapped to {s}");
            }
        }
    }

    #[test]
    fn plan_tolerance_is_stricter_than_certification() {
        assert!(PLAN_TOL * 10.0 <= BOUND_TOL.min(TERMINAL_TOL));
    }
}
