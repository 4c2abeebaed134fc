//! The fingerprint of a spec: which model, cost and constraints a plan was made for.
//!
//! A controller and a function that were built from different specs (an older version
//! of the same problem, an actuator gain re-identified on one side only) would talk
//! past each other: the function's plans would be optimal and feasible for a model
//! the controller does not have. The fingerprint names the spec so that the controller
//! can tell ([`ProblemSpec::fingerprint`]).
//!
//! # Algorithm
//!
//! `sha256:` followed by the 64 lowercase hex digits of the SHA-256 digest (FIPS
//! 180-4) of the spec's canonical form, the byte string
//!
//! ```text
//! "cloud-assisted-control/spec-fingerprint/v1"
//! n, m, p                                    (u64, little endian)
//! dt                                         (f64)
//! A, B, C, Q, R                              (f64 each, row by row)
//! x_min, x_max, u_min, u_max                 (f64 each; an absent bound is ±inf)
//! terminal                                   (u8: 0 invariant, 1 none)
//! ```
//!
//! followed, for a spec with nonlinear `dynamics` only (so a linear spec's
//! fingerprint is what it always was), by
//!
//! ```text
//! "dynamics/v1"
//! method, substeps                           (u8: 0 rk4, 1 euler; u64)
//! parameter count, then each value           (u64; f64, in name order)
//! x_op, u_op                                 (f64 each)
//! for each f[i]: length, canonical form      (u64; UTF-8 bytes)
//! ```
//!
//! where, exactly:
//!
//! - a quoted string is its ASCII bytes, with no length and no terminator;
//! - every `u64` and `f64` is 8 bytes, little endian; an `f64` is its IEEE 754 bit
//!   pattern, with `-0.0` written as `0.0`; a `u8` is one byte;
//! - `n`, `m`, `p` are the numbers of states, inputs and outputs (rows of `C`);
//! - `A` (n x n) and `B` (n x m) are the discrete model: the spec's own, or the
//!   zero-order-hold discretization of a continuous one (`Ac`, `Bc`), or for
//!   nonlinear `dynamics` the Jacobians of one sample of its integrator at the
//!   operating point (the `A` and `B` that `harness design --json` prints);
//! - `C` (p x n) is the identity when the spec has none; `Q` is n x n, `R` m x m;
//! - the bounds have n, n, m and m entries; a spec without a bound has `-inf` for a
//!   lower and `+inf` for an upper one;
//! - `substeps` is 1 when the spec gives none; `x_op` (n entries) and `u_op` (m) are
//!   zeros when the spec gives none; "name order" is the parameters sorted by name,
//!   byte by byte;
//! - `length` is the number of bytes of the canonical form that follows.
//!
//! The canonical form of an expression is written from its tree, as the grammar of
//! [`crate::expr`] parses it (`+ -` and `* /` left-associative; a unary minus binds
//! tighter than `*` and looser than `^`, so `-k*x` is `((-p0)*x0)` and `-x^2` is
//! `(-(x0^2))`; parentheses and a unary `+` leave no node), node by node:
//!
//! | node | canonical form |
//! |---|---|
//! | number (also `pi`) | its spelling, below |
//! | state `i`, input `j` (0-based, in the order of `states`, `inputs`) | `x<i>`, `u<j>` |
//! | parameter, the `k`-th in name order (0-based) | `p<k>` |
//! | `-a` | `(-` a `)` |
//! | `a + b`, `a - b`, `a * b`, `a / b` | `(` a op b `)` |
//! | `a ^ e`, `e` without a state or input, of an integer value `k` from -64 to 64 | `(` a `^` k `)`, `k` in decimal (`-2`) |
//! | `a ^ e`, `e` without a state or input, of another value `c` | `(` a `^` c `)`, `c` spelled as a number |
//! | `a ^ e`, any other | `(` a `^` e `)` |
//! | `name(a)` | name `(` a `)` |
//!
//! with no spaces anywhere; the value of an exponent without a state or input is its
//! evaluation, parameters by their values (`x^g` with `g = 2` is `(x0^2)`). A number is
//! spelled with the shortest decimal digits that read back as the same `f64`:
//! positionally with at least one digit after the point when `1e-4 <= |v| < 1e16` or
//! `v = 0` (`5.0`, `0.44`, `0.0001`, `3.141592653589793`), otherwise as the digits with
//! a point after the first (none when there is one digit), `e` and the exponent in
//! decimal without `+` or leading zeros (`1e-5`, `2.5e-10`, `1.5e16`); a negative number
//! (only an exponent's value can be) starts with `-`. So
//! `5/7*(r*(0.44*V)^2 - g*sin(a))` with states `r, v, a`, input `V` and parameter `g`
//! is `((5.0/7.0)*((x0*((0.44*u0)^2))-(p0*sin(x2))))`: two spellings of one expression
//! share it, renaming a symbol does not change it, and any change of the mathematics
//! does (`Dynamics::canonical_f` writes it).
//!
//! The fingerprint covers exactly what the MPC and the controller's design depend on:
//! the discrete model (a continuous spec enters through its discretization, so a spec
//! and its discrete form written by [`ProblemSpec::to_raw`] share one fingerprint), the
//! costs, the bounds and the terminal kind. It leaves out the name and the description
//! (checked separately, or free text) and the true `plant` section (a simulation
//! setting the controller never sees). `tests/python/test_fingerprint.py` computes it
//! from this description alone, with hashlib and struct, for linear and nonlinear specs.

use sha2::{Digest, Sha256};

use crate::dynamics::Method;
use crate::spec::{ProblemSpec, TerminalKind};

/// The domain separator at the start of the canonical form.
const DOMAIN: &[u8] = b"cloud-assisted-control/spec-fingerprint/v1";

/// The prefix naming the algorithm.
pub const PREFIX: &str = "sha256:";

impl ProblemSpec {
    /// The spec's fingerprint, `sha256:<64 hex digits>` ([module docs](self)).
    ///
    /// ```
    /// use plant_model::{catalog, ProblemSpec};
    ///
    /// let spec = catalog::get("paper-example").unwrap();
    /// let fp = spec.fingerprint();
    /// assert!(fp.starts_with("sha256:") && fp.len() == 7 + 64);
    /// // The discrete form written back out is the same spec ...
    /// assert_eq!(ProblemSpec::from_json(&spec.to_json()).unwrap().fingerprint(), fp);
    /// // ... a changed actuator gain is not.
    /// let mut skewed = spec.clone();
    /// skewed.b *= 1.3;
    /// assert_ne!(skewed.fingerprint(), fp);
    /// ```
    #[must_use]
    pub fn fingerprint(&self) -> String {
        let mut hasher = Sha256::new();
        hasher.update(DOMAIN);
        for size in [self.states(), self.inputs(), self.outputs()] {
            hasher.update((size as u64).to_le_bytes());
        }
        let mut number = |v: f64| {
            let v = if v == 0.0 { 0.0 } else { v };
            hasher.update(v.to_bits().to_le_bytes());
        };
        number(self.dt_s);
        for matrix in [&self.a, &self.b, &self.c, &self.q, &self.r] {
            for i in 0..matrix.nrows() {
                for j in 0..matrix.ncols() {
                    number(matrix[(i, j)]);
                }
            }
        }
        for bound in [&self.x_min, &self.x_max, &self.u_min, &self.u_max] {
            bound.iter().copied().for_each(&mut number);
        }
        hasher.update([match self.terminal {
            TerminalKind::Invariant => 0u8,
            TerminalKind::None => 1,
        }]);
        if let Some(d) = &self.dynamics {
            hasher.update(b"dynamics/v1");
            let integrator = d.integrator();
            hasher.update([match integrator.method {
                Method::Rk4 => 0u8,
                Method::Euler => 1,
            }]);
            hasher.update(u64::from(integrator.substeps).to_le_bytes());
            hasher.update((d.parameters().len() as u64).to_le_bytes());
            let mut number = |v: f64| {
                let v = if v == 0.0 { 0.0 } else { v };
                hasher.update(v.to_bits().to_le_bytes());
            };
            d.parameters().iter().for_each(|(_, v)| number(*v));
            let (x_op, u_op) = d.operating_point();
            x_op.iter().chain(u_op).copied().for_each(&mut number);
            for text in d.canonical_f() {
                hasher.update((text.len() as u64).to_le_bytes());
                hasher.update(text.as_bytes());
            }
        }
        let digest = hasher.finalize();
        let mut text = String::with_capacity(PREFIX.len() + 2 * digest.len());
        text.push_str(PREFIX);
        for byte in digest {
            text.push(char::from_digit(u32::from(byte >> 4), 16).unwrap_or('0'));
            text.push(char::from_digit(u32::from(byte & 0xf), 16).unwrap_or('0'));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use crate::catalog;
    use crate::spec::ProblemSpec;

    /// The catalog's fingerprints, pinned. `tests/python/test_fingerprint.py` computes
    /// them (and those of spec files) from the module docs alone.
    const PINNED: [(&str, &str); 4] = [
        (
            "paper-example",
            "sha256:bd875140b3760c24cdb791099f5dfe64f76329af06ba55bfe00d7bd7fb1dd593",
        ),
        (
            "paper-example-model-error",
            "sha256:bd875140b3760c24cdb791099f5dfe64f76329af06ba55bfe00d7bd7fb1dd593",
        ),
        (
            "ball-and-beam",
            "sha256:b5b7e35c49011b7a1545a53fbcc93d0430a8a69176c992167a8dc3c907635051",
        ),
        (
            "ball-and-beam-nonlinear",
            "sha256:f91697f72d54e2d4915068eef47324296da2a3b806c02156687699f849972620",
        ),
    ];

    #[test]
    fn the_catalog_fingerprints_are_the_pinned_ones() {
        for name in catalog::NAMES {
            assert!(PINNED.iter().any(|(n, _)| *n == name), "pin {name} too");
        }
        for (name, want) in PINNED {
            let got = catalog::get(name).unwrap().fingerprint();
            assert_eq!(
                got, want,
                "the fingerprint of catalog problem {name} changed: either its model, cost \
                 or bounds changed (then pin the new digest), or the canonical form (the \
                 byte layout of the module docs, or the discretization or canonical \
                 expressions it hashes) did, and then every FMU and function built before \
                 this change discards the plans of those built after it as made for \
                 another spec: keep the layout, or version it (a new domain separator) \
                 and update the docs and tests/python/test_fingerprint.py"
            );
        }
        assert_ne!(PINNED[0].1, PINNED[2].1, "different models");
    }

    #[test]
    fn the_true_plant_and_the_name_do_not_change_it_every_model_field_does() {
        let base = catalog::get("paper-example").unwrap();
        let fp = base.fingerprint();
        let error = catalog::get("paper-example-model-error").unwrap();
        assert!(error.plant.is_some());
        assert_eq!(error.fingerprint(), fp, "differs only in plant and name");
        let mut renamed = base.clone();
        renamed.name = "other".into();
        renamed.description = Some("text".into());
        assert_eq!(renamed.fingerprint(), fp);

        type Change = Box<dyn Fn(&mut ProblemSpec)>;
        let changes: Vec<(&str, Change)> = vec![
            ("dt", Box::new(|s| s.dt_s *= 2.0)),
            ("A", Box::new(|s| s.a[(0, 1)] += 1e-12)),
            ("B", Box::new(|s| s.b[(1, 0)] *= 0.7)),
            ("C", Box::new(|s| s.c[(0, 0)] = 2.0)),
            ("Q", Box::new(|s| s.q[(0, 0)] = 11.0)),
            ("R", Box::new(|s| s.r[(0, 0)] = 2.0)),
            ("x_min", Box::new(|s| s.x_min[0] = f64::NEG_INFINITY)),
            ("x_max", Box::new(|s| s.x_max[1] = 0.3)),
            ("u_min", Box::new(|s| s.u_min[0] = -1.0)),
            ("u_max", Box::new(|s| s.u_max[0] = 1.0)),
            (
                "terminal",
                Box::new(|s| s.terminal = crate::spec::TerminalKind::None),
            ),
        ];
        for (field, change) in changes {
            let mut spec = base.clone();
            change(&mut spec);
            assert_ne!(spec.fingerprint(), fp, "changing {field} must change it");
        }
    }

    #[test]
    fn negative_zero_is_zero() {
        let base = catalog::get("paper-example").unwrap();
        let mut spec = base.clone();
        spec.q[(0, 1)] = -0.0;
        assert_eq!(spec.fingerprint(), base.fingerprint());
    }
}
