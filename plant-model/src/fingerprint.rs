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
//! where the canonical form of an expression is fully parenthesized, names states and
//! inputs by slot (`x0`, `u0`) and parameters by their place in name order (`p0`), and
//! spells numbers in their shortest round-trip form (`Dynamics::canonical_f`): two
//! spellings of one expression share it, renaming a symbol does not change it, and
//! any change of the mathematics does. `A` and `B` above are then the linearization.
//!
//! where every `f64` is its IEEE 754 bit pattern, little endian, with `-0.0` written as
//! `0.0`. It covers exactly what the MPC and the controller's design depend on: the
//! discrete model (a continuous spec enters through its zero-order-hold discretization,
//! so a spec and its discrete form written by [`ProblemSpec::to_raw`] share one
//! fingerprint), the costs, the bounds and the terminal kind. It leaves out the name
//! and the description (checked separately, or free text) and the true `plant`
//! section (a simulation setting the controller never sees).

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

    #[test]
    fn catalog_problems_with_different_models_have_different_fingerprints() {
        let fp = |name: &str| catalog::get(name).unwrap().fingerprint();
        assert_ne!(fp("paper-example"), fp("ball-and-beam"));
        // Parsed twice, the same spec gives the same digest.
        assert_eq!(fp("ball-and-beam"), fp("ball-and-beam"));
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
