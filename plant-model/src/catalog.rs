//! The built-in problems, available by name everywhere a spec
//! is accepted.

use std::path::Path;

use crate::dynamics::{RawDynamics, RawIntegrator};
use crate::spec::{ProblemSpec, RawMatrix, RawPlant, RawSpec, SpecError};

/// Names of the built-in problems, in catalog order.
pub const NAMES: [&str; 4] = [
    "paper-example",
    "paper-example-model-error",
    "ball-and-beam",
    "ball-and-beam-nonlinear",
];

/// Standard gravity, m/s^2.
pub const GRAVITY_M_S2: f64 = 9.80665;

fn rows(r: &[&[f64]]) -> RawMatrix {
    RawMatrix::Rows(r.iter().map(|row| row.to_vec()).collect())
}

fn paper_example_raw() -> RawSpec {
    RawSpec {
        name: "paper-example".into(),
        description: Some("Second-order example of the paper's section IV.E".into()),
        dt: 0.05,
        a: Some(rows(&[&[0.9752, 1.4544], &[-0.0327, 0.9315]])),
        b: Some(rows(&[&[0.0248], &[0.0327]])),
        ac: None,
        bc: None,
        dynamics: None,
        c: None,
        q: rows(&[&[10.0, 0.0], &[0.0, 10.0]]),
        r: rows(&[&[1.0]]),
        x_min: Some(vec![-5.0, -0.2]),
        x_max: Some(vec![5.0, 0.2]),
        u_min: Some(vec![-1.75]),
        u_max: Some(vec![1.75]),
        terminal: None,
        plant: None,
        state_names: None,
        input_names: None,
        output_names: None,
    }
}

/// The raw document of a built-in problem.
pub fn raw(name: &str) -> Option<RawSpec> {
    match name {
        "paper-example" => Some(paper_example_raw()),
        "paper-example-model-error" => {
            let mut raw = paper_example_raw();
            raw.name = "paper-example-model-error".into();
            raw.description = Some(
                "paper-example whose true plant has A[0][0] = 0.95 (eq. exmodelerr); \
                 the controller keeps the nominal model"
                    .into(),
            );
            raw.plant = Some(RawPlant {
                a: Some(rows(&[&[0.95, 1.4544], &[-0.0327, 0.9315]])),
                b: None,
                dynamics: None,
            });
            Some(raw)
        }
        "ball-and-beam" => Some(ball_and_beam_raw()),
        "ball-and-beam-nonlinear" => {
            let mut raw = ball_and_beam_raw();
            raw.name = "ball-and-beam-nonlinear".into();
            raw.description = Some(
                "Ball and beam with its nonlinear physics: the ball's acceleration is \
                 5/7 (r adot^2 - g sin a), the beam angle rate 0.44 V; states, input, \
                 costs and bounds of ball-and-beam"
                    .into(),
            );
            raw.ac = None;
            raw.bc = None;
            raw.dynamics = Some(ball_and_beam_dynamics());
            Some(raw)
        }
        _ => None,
    }
}

/// The ball and beam's physics: `r' = v`, `v' = 5/7 (r adot^2 - g sin a)`,
/// `a' = adot = 0.44 V`, by RK4 with 4 steps per sample.
fn ball_and_beam_dynamics() -> RawDynamics {
    RawDynamics {
        states: vec!["r".into(), "v".into(), "a".into()],
        inputs: vec!["V".into()],
        parameters: [("g".to_string(), GRAVITY_M_S2)].into_iter().collect(),
        f: vec![
            "v".into(),
            "5/7*(r*(0.44*V)^2 - g*sin(a))".into(),
            "0.44*V".into(),
        ],
        x_op: None,
        u_op: None,
        integrator: RawIntegrator {
            method: "rk4".into(),
            substeps: Some(4),
        },
    }
}

/// The linear ball and beam (triple integrator), the paper's process.
fn ball_and_beam_raw() -> RawSpec {
    let k = -(5.0 / 7.0) * GRAVITY_M_S2;
    RawSpec {
        name: "ball-and-beam".into(),
        description: Some(
            "Ball and beam (triple integrator): ball position m, ball velocity m/s, \
             beam angle rad; input motor voltage V"
                .into(),
        ),
        dt: 0.05,
        a: None,
        b: None,
        ac: Some(rows(&[&[0.0, 1.0, 0.0], &[0.0, 0.0, k], &[0.0, 0.0, 0.0]])),
        bc: Some(rows(&[&[0.0], &[0.0], &[0.44]])),
        dynamics: None,
        c: Some(rows(&[&[1.0, 0.0, 0.0], &[0.0, 0.0, 1.0]])),
        q: rows(&[&[400.0, 0.0, 0.0], &[0.0, 5.0, 0.0], &[0.0, 0.0, 0.0]]),
        r: rows(&[&[0.25]]),
        x_min: Some(vec![-0.55, -10.0, -std::f64::consts::FRAC_PI_4]),
        x_max: Some(vec![0.55, 10.0, std::f64::consts::FRAC_PI_4]),
        u_min: Some(vec![-10.0]),
        u_max: Some(vec![10.0]),
        terminal: None,
        plant: None,
        state_names: Some(vec![
            "ball position m".into(),
            "ball velocity m/s".into(),
            "beam angle rad".into(),
        ]),
        input_names: Some(vec!["motor voltage V".into()]),
        output_names: Some(vec!["ball position m".into(), "beam angle rad".into()]),
    }
}

/// A built-in problem by name.
pub fn get(name: &str) -> Option<ProblemSpec> {
    // The catalog's documents are valid by construction (tested below).
    raw(name).and_then(|r| ProblemSpec::from_raw(&r).ok())
}

/// Why a problem reference could not be resolved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResolveError {
    /// Neither a catalog name nor an existing file.
    #[error("unknown problem {name:?}: not a catalog name ({known}) and no such file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The catalog names, comma separated.
        known: String,
    },
    /// A file that is not a valid spec.
    #[error("{path}: {source}")]
    Spec {
        /// The file as given.
        path: String,
        /// What is wrong with it (naming the field).
        source: SpecError,
    },
}

/// Resolves a catalog name or a path to a JSON/TOML spec file.
pub fn resolve(name_or_path: &str) -> Result<ProblemSpec, ResolveError> {
    if let Some(spec) = get(name_or_path) {
        return Ok(spec);
    }
    let path = Path::new(name_or_path);
    if path.is_file() {
        return ProblemSpec::from_path(path).map_err(|source| ResolveError::Spec {
            path: name_or_path.to_string(),
            source,
        });
    }
    Err(ResolveError::Unknown {
        name: name_or_path.to_string(),
        known: NAMES.join(", "),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_catalog_entry_is_valid() {
        for name in NAMES {
            let raw = raw(name).unwrap();
            let spec = ProblemSpec::from_raw(&raw).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(spec.name, name);
        }
    }

    #[test]
    fn model_error_plant_differs_only_in_a00() {
        let nominal = get("paper-example").unwrap();
        let err = get("paper-example-model-error").unwrap();
        assert_eq!(err.a, nominal.a, "the controller keeps the nominal model");
        let (pa, pb) = err.plant_model();
        assert_eq!(pa[(0, 0)], 0.95);
        assert_eq!(pa[(0, 1)], nominal.a[(0, 1)]);
        assert_eq!(pb, &nominal.b);
    }

    #[test]
    fn unknown_name_lists_the_catalog() {
        let e = resolve("no-such-problem").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("no-such-problem") && msg.contains("ball-and-beam"),
            "{msg}"
        );
    }
}
