//! A terminal set that is safe for the LQR on the nonlinear model, not only on its
//! linearization.
//!
//! # The argument
//!
//! In deviation coordinates the spec's model is one sample `x+ = F(x, u)` of its
//! integrator, and the design's `A`, `B` are `dF/dx`, `dF/du` at the operating point.
//! Write `F(x, u) = A x + B u + w(x, u)`. For a reference `θ` with the linear
//! equilibrium `(x_r, u_r) = (M_x θ, M_u θ)` (`A x_r + B u_r = x_r`) and the LQR
//! `u = u_r - K e`, `e = x - x_r`, the closed loop is exactly
//!
//! ```text
//! e+ = (A - B K) e + w(x, u),      θ+ = θ.
//! ```
//!
//! 1. **A bound on `w` over a box.** Let `Z = X_s × U_s` be a box of states and inputs
//!    that contains the origin. By the mean-value theorem along the segment from 0 to
//!    `z = (x, u)` (inside `Z`),
//!    `w(z) = F(0) + ∫_0^1 (J(t z) - J(0)) dt z` with `J = [dF/dx, dF/du]`, so
//!    `|w_i(z)| <= |F_i(0)| + Σ_j sup_Z |J_ij - J_ij(0)| · max_Z |z_j| =: w̄_i`.
//!    `sup_Z J` is enclosed by evaluating the very integrator step over `Z` in interval
//!    arithmetic with one dual direction per variable ([`crate::interval`]); `w̄` is then
//!    widened by [`ERROR_MARGIN`] (rounding, and the difference between the model and
//!    a plant integrated more finely).
//! 2. **A robust invariant set inside that box.** The set `O` is the maximal set of
//!    `(e, θ)` from which the LQR keeps the state in `X_s` and the input in `U_s` for
//!    every disturbance sequence with `|w_i| <= w̄_i`: Gilbert and Tan's algorithm with
//!    the constraints of step `k` tightened by `Σ_{j<k} |F A_cl^j| w̄`
//!    (Kolmanovsky and Gilbert, 1998), computed by [`crate::Design`].
//! 3. **Together.** From any `(e, θ) ∈ O` the LQR keeps `x ∈ X_s`, `u ∈ U_s`; so every
//!    state and input it visits lies in `Z`, where `|w| <= w̄` holds, so the robust
//!    invariance of step 2 applies to the nonlinear closed loop itself: the state stays
//!    in `O`, hence within `X_s` (inside the spec's bounds) and the input within `U_s`,
//!    forever. The argument is for the model `F` and exact state knowledge; noise and
//!    estimation error are absorbed only as far as the margin in `O` reaches.
//!
//! `X_s`, `U_s` are the spec's bounds, each scaled toward the operating point by a
//! factor of its own: a smaller box makes `w̄` smaller (the ball and beam's `r adot^2`
//! term shrinks with the square of the voltage, `g (a - sin a)` with the cube of the
//! angle) and the set inside it smaller. The design starts from the spec's bounds and,
//! while the robust set is empty, shrinks by [`SHRINK`] the one bound whose shrinking
//! lowers `Σ_i w̄_i / half-range_i` the most (the first state's, which bounds the
//! set-points, only at a 1.5 times higher price), at most [`MAX_SHRINKS`] times.
//!
//! # The local controller's reference governor
//!
//! A set-point limit alone guarantees nothing: a fast ball runs off the beam whatever
//! the next set-point is. With this set the local controller moves its reference only
//! to set-points `r1` whose set contains the predicted state ([`crate::Design::governed_setpoint`]):
//! membership is linear in `r1`, so the admissible `r1` form an interval
//! ([`crate::Design::setpoint_interval`]), and the governor takes the point of it
//! nearest the (limited) set-point. The reference it used last is admissible again
//! after one sample (invariance), so the interval is never empty while the model holds,
//! and the governed LQR keeps the state in `O` for its reference at every sample:
//! every bound holds. Should noise or a disturbance beyond the margins push the state
//! out of every set, the governor takes the set-point whose set the state violates
//! least, so that the LQR pulls the state back rather than chasing the set-point.
//!
//! The **safe set-point range** ([`RobustSet::setpoint_range`]) holds the set-points
//! whose set contains their own rest state; the **safe set-point limit**
//! ([`RobustSet::setpoint_limit`]) is the largest step between two set-points of that
//! range that the governor accepts at once from rest (the step allowed from rest at
//! `r0` is a minimum of affine functions of `r0`, concave, so its smallest value over
//! the range is at one of its ends, where it is computed). `harness design` prints it.
//! Safety does not depend on it: the governor keeps every bound whatever
//! `setpoint_limit` is (0, no limit, included), so the FMU keeps its default of 0; the
//! limit only says how far the governor is sure to move the set-point in one sample
//! from rest (0.028 m for `ball-and-beam-nonlinear`: as a `setpoint_limit` it slows
//! the ball to 0.18 m in a 3 s half-period, measured through fmpy).
//!
//! The design takes about 0.1 s for `ball-and-beam-nonlinear`
//! (`cargo bench -p plant-model --bench terminal_set`).

use nalgebra::DMatrix;

use crate::budget::{Budget, Exhausted};
use crate::dynamics::Dynamics;
use crate::interval::{Dual, Interval};

/// Relative widening of the error bound (plus the same fraction of each state's
/// half-range, absolutely): rounding of the enclosure, and the model's integration
/// error against a finer plant (RK4 with 4 sub-steps against 40: 5e-8 m/s on the ball
/// and beam, 1e-8 of its velocity range).
pub const ERROR_MARGIN: f64 = 1e-6;

/// The steady-state margin of a robust set, a fraction of each (scaled) half-range:
/// larger than the nominal set's 1 % so that the rows of late steps, whose tightening
/// still grows by `|F A_cl^k| w̄`, become redundant within a few dozen steps.
pub const STEADY_STATE_MARGIN: f64 = 0.05;

/// The factor by which one bound is shrunk per try.
pub const SHRINK: f64 = 0.8;

/// How many bounds the design shrinks at most before it gives up.
pub const MAX_SHRINKS: usize = 24;

/// What the robust terminal set was derived from, and what it allows.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustSet {
    /// The factor of each bound of `X_s × U_s` (one per state, then one per input).
    pub scales: Vec<f64>,
    /// The bound `w̄` on the linearization error of one sample over `X_s × U_s`.
    pub error_bound: Vec<f64>,
    /// The first-state set-points at rest inside the set: `[lo, hi]`.
    pub setpoint_range: (f64, f64),
    /// The safe set-point limit (module docs).
    pub setpoint_limit: f64,
}

/// How many parts each variable's range is split into for the error bound: the
/// mean-value form is applied per sub-box, around its centre, which roughly halves the
/// overestimate of a quadratic term against the whole box at once.
pub const SUBDIVISIONS: usize = 2;

/// `w̄` over the box `x ∈ x_box`, `u ∈ u_box` (deviations), for the model `d` with
/// linearization `(a, b)`; `Ok(None)` when the enclosure is not finite there or the
/// sub-boxes cannot be counted (`SUBDIVISIONS^(n+m)` above `usize`).
///
/// Per sub-box `B` with centre `c` ([`SUBDIVISIONS`] parts per variable):
/// `|w_i(z)| <= |w_i(c)| + Σ_j sup_B |J_ij - J_ij(0)| · |z_j - c_j|`, since
/// `w(z) - w(c) = ∫_0^1 (J(c + t (z - c)) - J(0)) dt (z - c)` along a segment inside `B`.
///
/// # Errors
///
/// [`Exhausted`] when `budget` runs out; it is checked before every sub-box.
pub fn linearization_error_bound(
    d: &Dynamics,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    x_box: &[(f64, f64)],
    u_box: &[(f64, f64)],
    half_ranges: &[f64],
    budget: &Budget,
) -> Result<Option<Vec<f64>>, Exhausted> {
    let n = d.states();
    let m = d.inputs();
    let ranges: Vec<(f64, f64)> = x_box.iter().chain(u_box).copied().collect();
    let dims = n + m;
    let mut bound = vec![0.0f64; n];
    let parts = SUBDIVISIONS.max(1);
    let Some(count) = u32::try_from(dims)
        .ok()
        .and_then(|dims| parts.checked_pow(dims))
    else {
        return Ok(None);
    };
    for index in 0..count {
        budget.check()?;
        let mut rest = index;
        let sub: Vec<(f64, f64)> = ranges
            .iter()
            .map(|&(lo, hi)| {
                let k = rest % parts;
                rest /= parts;
                let width = (hi - lo) / parts as f64;
                (
                    lo + width * k as f64,
                    if k + 1 == parts {
                        hi
                    } else {
                        lo + width * (k + 1) as f64
                    },
                )
            })
            .collect();
        let centre: Vec<f64> = sub.iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
        // w(c), in interval arithmetic so that its rounding is covered.
        let cx: Vec<Interval> = centre[..n].iter().map(|&v| Interval::point(v)).collect();
        let cu: Vec<Interval> = centre[n..].iter().map(|&v| Interval::point(v)).collect();
        let fc = d.step(&cx, &cu);
        let mut local: Vec<f64> = (0..n)
            .map(|i| {
                let lin: f64 = (0..n).map(|j| a[(i, j)] * centre[j]).sum::<f64>()
                    + (0..m).map(|j| b[(i, j)] * centre[n + j]).sum::<f64>();
                let w = fc[i] - Interval::point(lin);
                w.mag() + lin.abs() * f64::EPSILON * 4.0
            })
            .collect();
        for k in 0..dims {
            let seed = |j: usize, (lo, hi): (f64, f64)| Dual {
                re: Interval::new(lo, hi),
                eps: Interval::point(if j == k { 1.0 } else { 0.0 }),
            };
            let xs: Vec<Dual<Interval>> = sub[..n]
                .iter()
                .enumerate()
                .map(|(j, &r)| seed(j, r))
                .collect();
            let us: Vec<Dual<Interval>> = sub[n..]
                .iter()
                .enumerate()
                .map(|(j, &r)| seed(n + j, r))
                .collect();
            let next = d.step(&xs, &us);
            let radius = 0.5 * (sub[k].1 - sub[k].0);
            for i in 0..n {
                let j0 = if k < n { a[(i, k)] } else { b[(i, k - n)] };
                let jac = next[i].eps;
                if !jac.is_finite() {
                    return Ok(None);
                }
                local[i] += (jac.hi - j0).abs().max((jac.lo - j0).abs()) * radius;
            }
        }
        for i in 0..n {
            bound[i] = bound[i].max(local[i]);
        }
    }
    let out: Vec<f64> = bound
        .iter()
        .zip(half_ranges)
        .map(|(w, h)| w * (1.0 + ERROR_MARGIN) + ERROR_MARGIN * h)
        .collect();
    Ok(out.iter().all(|v| v.is_finite()).then_some(out))
}
