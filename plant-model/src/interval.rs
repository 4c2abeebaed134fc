//! Interval arithmetic and forward-mode derivatives over any [`Real`], for enclosures.
//!
//! [`Interval`] evaluates an expression over a box of its variables and returns an
//! interval that contains every value the expression takes there (the natural interval
//! extension of each operation). [`Dual`] carries one directional derivative beside the
//! value; `Dual<Interval>` therefore encloses a derivative over a box, which is what
//! the robust terminal set needs ([`crate::robust`]). Both are evaluated by the same
//! generic integrator as `f64` and `num_dual::Dual64` ([`crate::dynamics`]).
//!
//! Rounding: each operation is computed in round-to-nearest and its bounds are then
//! widened by one unit in the last place of the larger magnitude ([`Interval::widen`]),
//! which covers the rounding of that operation (the elementary functions of the Rust
//! standard library are accurate to well under one ulp on x86-64). An interval that
//! would hold a non-finite value (a `sqrt` or `ln` of an interval reaching below 0, a
//! division by an interval holding 0) is the whole line, `[-inf, inf]`, and so is every
//! operation on an interval that is not finite (an end infinite): such an interval
//! stands for values that may be NaN, whose `f64` results are NaN again (`0 NaN`,
//! `sin(NaN)`, `1 / cosh(NaN)`), so an enclosure is never wrongly finite, not even where
//! a bounded function or a factor 0 would hide it (`0 sqrt(0.01 - r²)` over
//! `r ∈ [0, 0.3]` is the whole line, where the model is NaN for `r > 0.1`). The one
//! exception is `x^0`, which is `1` for every `f64` (`powi`), NaN included.

use std::ops::{Add, Div, Mul, Neg, Sub};

use crate::expr::{Func, Real};

/// A closed interval `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

const WHOLE: Interval = Interval {
    lo: f64::NEG_INFINITY,
    hi: f64::INFINITY,
};

fn ulp(x: f64) -> f64 {
    let a = x.abs();
    if !a.is_finite() {
        return 0.0;
    }
    (f64::from_bits(a.to_bits() + 1) - a).max(f64::MIN_POSITIVE)
}

impl Interval {
    /// `[lo, hi]`.
    #[must_use]
    pub fn new(lo: f64, hi: f64) -> Self {
        Interval { lo, hi }
    }

    /// The point `[x, x]`.
    #[must_use]
    pub fn point(x: f64) -> Self {
        Interval { lo: x, hi: x }
    }

    /// The largest absolute value, `max(|lo|, |hi|)`.
    #[must_use]
    pub fn mag(self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// True when both ends are finite.
    #[must_use]
    pub fn is_finite(self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// Outward by one ulp of each end (the rounding of one operation); the whole line
    /// when an end is not a number.
    #[must_use]
    pub fn widen(self) -> Self {
        if self.lo.is_nan() || self.hi.is_nan() {
            return WHOLE;
        }
        Interval {
            lo: self.lo - ulp(self.lo),
            hi: self.hi + ulp(self.hi),
        }
    }

    fn from_values(values: &[f64]) -> Self {
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if values.iter().any(|v| v.is_nan()) {
            return WHOLE;
        }
        Interval { lo, hi }.widen()
    }

    fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// A monotone increasing function applied to both ends.
    fn increasing(self, f: impl Fn(f64) -> f64) -> Self {
        Interval::from_values(&[f(self.lo), f(self.hi)])
    }

    /// `sin` over the interval: the ends, and every extremum `pi/2 + k pi` inside.
    fn sin(self) -> Self {
        if !self.is_finite() || self.hi - self.lo >= 2.0 * std::f64::consts::PI {
            return Interval::new(-1.0, 1.0);
        }
        let mut values = vec![self.lo.sin(), self.hi.sin()];
        let half_pi = std::f64::consts::FRAC_PI_2;
        let pi = std::f64::consts::PI;
        let mut k = ((self.lo - half_pi) / pi).ceil();
        while half_pi + k * pi <= self.hi {
            values.push(if (k as i64).rem_euclid(2) == 0 {
                1.0
            } else {
                -1.0
            });
            k += 1.0;
        }
        let i = Interval::from_values(&values);
        Interval::new(i.lo.max(-1.0), i.hi.min(1.0))
    }
}

impl Add for Interval {
    type Output = Interval;
    fn add(self, o: Interval) -> Interval {
        if !self.is_finite() || !o.is_finite() {
            return WHOLE;
        }
        Interval::new(self.lo + o.lo, self.hi + o.hi).widen()
    }
}

impl Sub for Interval {
    type Output = Interval;
    fn sub(self, o: Interval) -> Interval {
        if !self.is_finite() || !o.is_finite() {
            return WHOLE;
        }
        Interval::new(self.lo - o.hi, self.hi - o.lo).widen()
    }
}

impl Mul for Interval {
    type Output = Interval;
    fn mul(self, o: Interval) -> Interval {
        // Not `0 * [.., inf] = 0`: in `f64` that is `0 * inf` or `0 * NaN`, NaN.
        if !self.is_finite() || !o.is_finite() {
            return WHOLE;
        }
        Interval::from_values(&[
            self.lo * o.lo,
            self.lo * o.hi,
            self.hi * o.lo,
            self.hi * o.hi,
        ])
    }
}

impl Div for Interval {
    type Output = Interval;
    fn div(self, o: Interval) -> Interval {
        if !self.is_finite() || !o.is_finite() || o.contains(0.0) {
            return WHOLE;
        }
        self * Interval::from_values(&[1.0 / o.lo, 1.0 / o.hi])
    }
}

impl Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval::new(-self.hi, -self.lo)
    }
}

impl Real for Interval {
    fn cst(x: f64) -> Self {
        Interval::point(x)
    }
    fn re(self) -> f64 {
        0.5 * (self.lo + self.hi)
    }
    fn call(self, func: Func) -> Self {
        use std::f64::consts::FRAC_PI_2;
        if !self.is_finite() {
            // sin, tanh, atan of NaN are NaN: not their finite range.
            return WHOLE;
        }
        match func {
            Func::Sin => self.sin(),
            Func::Cos => (self + Interval::point(FRAC_PI_2)).sin(),
            Func::Tan => {
                // Monotone between poles only.
                let k = ((self.lo + FRAC_PI_2) / std::f64::consts::PI).floor();
                let pole = FRAC_PI_2 + k * std::f64::consts::PI;
                if !self.is_finite() || self.hi >= pole {
                    WHOLE
                } else {
                    self.increasing(f64::tan)
                }
            }
            Func::Asin | Func::Acos if self.lo < -1.0 || self.hi > 1.0 => WHOLE,
            Func::Asin => self.increasing(f64::asin),
            Func::Acos => Interval::from_values(&[self.hi.acos(), self.lo.acos()]),
            Func::Atan => self.increasing(f64::atan),
            Func::Sinh => self.increasing(f64::sinh),
            Func::Cosh => {
                let mut values = vec![self.lo.cosh(), self.hi.cosh()];
                if self.contains(0.0) {
                    values.push(1.0);
                }
                Interval::from_values(&values)
            }
            Func::Tanh => self.increasing(f64::tanh),
            Func::Exp => self.increasing(f64::exp),
            Func::Ln | Func::Log10 | Func::Sqrt if self.lo < 0.0 => WHOLE,
            Func::Ln if self.lo == 0.0 => WHOLE,
            Func::Log10 if self.lo == 0.0 => WHOLE,
            Func::Ln => self.increasing(f64::ln),
            Func::Log10 => self.increasing(f64::log10),
            Func::Sqrt => {
                let i = self.increasing(f64::sqrt);
                Interval::new(i.lo.max(0.0), i.hi)
            }
            Func::Abs => {
                if self.contains(0.0) {
                    Interval::new(0.0, self.mag())
                } else {
                    Interval::from_values(&[self.lo.abs(), self.hi.abs()])
                }
            }
        }
    }
    fn powi(self, k: i32) -> Self {
        if k == 0 {
            return Interval::point(1.0);
        }
        if !self.is_finite() {
            return WHOLE;
        }
        if k < 0 {
            return Interval::point(1.0) / self.powi(-k);
        }
        let mut values = vec![self.lo.powi(k), self.hi.powi(k)];
        if k % 2 == 0 && self.contains(0.0) {
            values.push(0.0);
        }
        // Each ulp of widening covers one rounding; powi rounds about log2(k) times.
        let mut i = Interval::from_values(&values);
        for _ in 0..(32 - (k as u32).leading_zeros()) {
            i = i.widen();
        }
        if k % 2 == 0 {
            // An even power is never negative (the widening must not say otherwise).
            i.lo = i.lo.max(0.0);
        }
        i
    }
    fn powf(self, c: f64) -> Self {
        if !self.is_finite() || self.lo < 0.0 || (self.lo == 0.0 && c < 0.0) {
            return WHOLE;
        }
        Interval::from_values(&[self.lo.powf(c), self.hi.powf(c)]).widen()
    }
}

/// A value with one directional derivative, over any [`Real`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<T> {
    /// The value.
    pub re: T,
    /// The derivative in the seeded direction.
    pub eps: T,
}

impl<T: Real> Dual<T> {
    /// A constant (derivative 0).
    pub fn constant(re: T) -> Self {
        Dual {
            re,
            eps: T::cst(0.0),
        }
    }
}

impl<T: Real> Add for Dual<T> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Dual {
            re: self.re + o.re,
            eps: self.eps + o.eps,
        }
    }
}

impl<T: Real> Sub for Dual<T> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Dual {
            re: self.re - o.re,
            eps: self.eps - o.eps,
        }
    }
}

impl<T: Real> Mul for Dual<T> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Dual {
            re: self.re * o.re,
            eps: self.eps * o.re + self.re * o.eps,
        }
    }
}

impl<T: Real> Div for Dual<T> {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let q = self.re / o.re;
        Dual {
            re: q,
            eps: (self.eps - q * o.eps) / o.re,
        }
    }
}

impl<T: Real> Neg for Dual<T> {
    type Output = Self;
    fn neg(self) -> Self {
        Dual {
            re: -self.re,
            eps: -self.eps,
        }
    }
}

impl<T: Real> Real for Dual<T> {
    fn cst(x: f64) -> Self {
        Dual::constant(T::cst(x))
    }
    fn re(self) -> f64 {
        self.re.re()
    }
    fn call(self, func: Func) -> Self {
        let x = self.re;
        let one = T::cst(1.0);
        let d = match func {
            Func::Sin => x.call(Func::Cos),
            Func::Cos => -x.call(Func::Sin),
            Func::Tan => {
                let c = x.call(Func::Cos);
                one / (c * c)
            }
            Func::Asin => one / (one - x * x).call(Func::Sqrt),
            Func::Acos => -(one / (one - x * x).call(Func::Sqrt)),
            Func::Atan => one / (one + x * x),
            Func::Sinh => x.call(Func::Cosh),
            Func::Cosh => x.call(Func::Sinh),
            Func::Tanh => {
                let t = x.call(Func::Tanh);
                one - t * t
            }
            Func::Exp => x.call(Func::Exp),
            Func::Ln => one / x,
            Func::Log10 => one / (x * T::cst(std::f64::consts::LN_10)),
            Func::Sqrt => T::cst(0.5) / x.call(Func::Sqrt),
            // sign(x): exact away from 0; over an interval holding 0, [-1, 1].
            Func::Abs => x / x.call(Func::Abs),
        };
        Dual {
            re: x.call(func),
            eps: d * self.eps,
        }
    }
    fn powi(self, k: i32) -> Self {
        Dual {
            re: self.re.powi(k),
            eps: T::cst(f64::from(k)) * self.re.powi(k - 1) * self.eps,
        }
    }
    fn powf(self, c: f64) -> Self {
        Dual {
            re: self.re.powf(c),
            eps: T::cst(c) * self.re.powf(c - 1.0) * self.eps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_and_cosine_enclose_their_extrema() {
        let i = Interval::new(0.5, 2.0).call(Func::Sin);
        assert!(i.hi >= 1.0 && i.lo <= 0.5f64.sin());
        let c = Interval::new(-0.3, 0.2).call(Func::Cos);
        assert!(c.hi >= 1.0 && c.lo <= 0.3f64.cos());
        assert!(c.lo > 0.95);
    }

    #[test]
    fn enclosures_hold_every_sampled_value() {
        let x = Interval::new(-0.7, 1.3);
        let f = |v: f64| v * v.sin() - 2.0 * v.powi(3) + (1.0 + v * v).sqrt();
        let fi = x * x.call(Func::Sin) - Interval::point(2.0) * x.powi(3)
            + (Interval::point(1.0) + x * x).call(Func::Sqrt);
        for k in 0..=1000 {
            let v = -0.7 + 2.0 * f64::from(k) / 1000.0;
            assert!(
                fi.lo <= f(v) && f(v) <= fi.hi,
                "{v}: {} not in {fi:?}",
                f(v)
            );
        }
        assert_eq!(Interval::new(-1.0, 1.0).call(Func::Sqrt), WHOLE);
        assert_eq!(Interval::point(1.0) / Interval::new(-1.0, 1.0), WHOLE);
        assert_eq!(Interval::new(-2.0, 1.0).powi(2).lo, 0.0);
    }

    #[test]
    fn an_interval_that_may_be_nan_stays_the_whole_line() {
        // sqrt(0.01 - r²) over r in [0, 0.3] may be NaN (r > 0.1): so are 0 times it,
        // its sine, its arctangent, 1 / cosh of it; f64 gives NaN at r = 0.3 for each.
        let r = Interval::new(0.0, 0.3);
        let root = (Interval::point(0.01) - r * r).call(Func::Sqrt);
        assert_eq!(root, WHOLE);
        let zero = Interval::point(0.0);
        for (what, i) in [
            ("0 x", zero * root),
            ("x 0", root * zero),
            ("sin x", root.call(Func::Sin)),
            ("cos x", root.call(Func::Cos)),
            ("tanh x", root.call(Func::Tanh)),
            ("atan x", root.call(Func::Atan)),
            ("1 / cosh x", Interval::point(1.0) / root.call(Func::Cosh)),
            ("x^-1", root.powi(-1)),
            ("x^0.5", root.powf(0.5)),
            ("x + 1", root + Interval::point(1.0)),
            ("1 - x", Interval::point(1.0) - root),
        ] {
            assert_eq!(i, WHOLE, "{what}");
        }
        assert!((0.0 * (0.01f64 - 0.09).sqrt()).is_nan());
        // x^0 is 1 for every f64, NaN included (powi).
        assert_eq!(root.powi(0), Interval::point(1.0));
        assert_eq!(f64::NAN.powi(0), 1.0);
        // A finite interval times 0 is 0.
        let product = r * zero;
        assert!(product.lo <= 0.0 && product.hi >= 0.0 && product.mag() < 1e-300);
    }

    #[test]
    fn dual_intervals_enclose_the_derivative() {
        // d/dx (x sin x) = sin x + x cos x over [0.2, 0.9].
        let x = Dual {
            re: Interval::new(0.2, 0.9),
            eps: Interval::point(1.0),
        };
        let d = (x * x.call(Func::Sin)).eps;
        for k in 0..=100 {
            let v = 0.2 + 0.7 * f64::from(k) / 100.0;
            let want = v.sin() + v * v.cos();
            assert!(d.lo <= want && want <= d.hi);
        }
    }
}
