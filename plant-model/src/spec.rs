//! The control problem spec: the one definition of model, cost and constraints.
//!
//! [`RawSpec`] is the document as written (JSON or TOML);
//! [`ProblemSpec`] is the validated form, in nalgebra types, that every other part of
//! the workspace consumes. Validation names the offending field in every error.
//!
//! The format, every field with its default and rules, is documented below (this is
//! the crate's `README.md`, whose examples are parsed by `tests/readme_examples.rs`).
//!
#![doc = include_str!("../README.md")]

use std::path::Path;
use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::dynamics::{Dynamics, RawDynamics};
pub use crate::error::SpecError;
use crate::error::{MESSAGE_CHARS, clip, excerpt};
use crate::expr::{self, MAX_SPEC_TERMS, MAX_TERMS};
use crate::linalg;

/// The most states a spec may have: every spec is refused beyond, before anything is
/// computed. The design's dense steps (the DARE's doubling, the eigenvalues of the
/// stabilizability test, the LQR's matrices) take O(n^3) time and O(n^2) memory: about a
/// second at 200 states on a 2-core machine, and a minute or more at 1000.
pub const MAX_STATES: usize = 500;

/// The most inputs a spec may have (refused beyond, as [`MAX_STATES`]).
pub const MAX_INPUTS: usize = 100;

/// [`MAX_STATES`] and [`MAX_INPUTS`], from the cost matrices' rows (`Q` is `n x n` and `R`
/// is `m x m` in every spec), before any matrix is built.
fn check_size(raw: &RawSpec) -> Result<(), SpecError> {
    let rows = |matrix: &RawMatrix| match matrix {
        RawMatrix::Scalar(_) => 1,
        RawMatrix::Rows(rows) => rows.len(),
    };
    for (field, count, limit, what) in [
        ("Q", rows(&raw.q), MAX_STATES, "states"),
        ("R", rows(&raw.r), MAX_INPUTS, "inputs"),
    ] {
        if count > limit {
            return Err(SpecError::field(
                field,
                format!("{count} rows: a spec has at most {limit} {what}"),
            ));
        }
    }
    Ok(())
}

/// A matrix as written in a spec: rows of numbers, or a bare number for a 1x1 matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawMatrix {
    /// A scalar, read as a 1x1 matrix (handy for `R` with one input).
    Scalar(f64),
    /// Row-major rows.
    Rows(Vec<Vec<f64>>),
}

impl RawMatrix {
    /// The square matrix with `values` on its diagonal (a cost `Q` or `R` as most
    /// specs write it).
    #[must_use]
    pub fn diagonal(values: &[f64]) -> Self {
        RawMatrix::Rows(
            (0..values.len())
                .map(|i| {
                    (0..values.len())
                        .map(|j| if i == j { values[i] } else { 0.0 })
                        .collect()
                })
                .collect(),
        )
    }
}

/// A true plant that differs from the controller's model (for simulation only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// Discrete plant state matrix at the spec's `dt` (or `dynamics`).
    #[serde(rename = "A", default, skip_serializing_if = "Option::is_none")]
    pub a: Option<RawMatrix>,
    /// Discrete plant input matrix; defaults to the model's `B`.
    #[serde(rename = "B", default, skip_serializing_if = "Option::is_none")]
    pub b: Option<RawMatrix>,
    /// Nonlinear dynamics of the true plant (instead of `A`, `B`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<RawDynamics>,
}

/// The spec document exactly as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpec {
    /// Problem name.
    pub name: String,
    /// One-line human description.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Sample period in seconds.
    pub dt: f64,
    /// Discrete state matrix (with `B`), or omitted when `Ac`/`Bc` are given.
    #[serde(rename = "A", default, skip_serializing_if = "Option::is_none")]
    pub a: Option<RawMatrix>,
    /// Discrete input matrix.
    #[serde(rename = "B", default, skip_serializing_if = "Option::is_none")]
    pub b: Option<RawMatrix>,
    /// Continuous state matrix, discretized by zero-order hold at `dt`.
    #[serde(rename = "Ac", default, skip_serializing_if = "Option::is_none")]
    pub ac: Option<RawMatrix>,
    /// Continuous input matrix.
    #[serde(rename = "Bc", default, skip_serializing_if = "Option::is_none")]
    pub bc: Option<RawMatrix>,
    /// Nonlinear dynamics `x' = f(x, u)`, instead of a linear model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<RawDynamics>,
    /// Measured outputs y = C x (default identity).
    #[serde(rename = "C", default, skip_serializing_if = "Option::is_none")]
    pub c: Option<RawMatrix>,
    /// State cost (positive semidefinite).
    #[serde(rename = "Q")]
    pub q: RawMatrix,
    /// Input cost (positive definite).
    #[serde(rename = "R")]
    pub r: RawMatrix,
    /// Lower state bounds (default: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_min: Option<Vec<f64>>,
    /// Upper state bounds (default: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_max: Option<Vec<f64>>,
    /// Lower input bounds (default: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds (default: unbounded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_max: Option<Vec<f64>>,
    /// `"invariant"` (default) or `"none"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terminal: Option<String>,
    /// A true plant differing from the model, for simulation (model-error studies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<RawPlant>,
    /// Names of the states, for humans (e.g. `["angle rad", "speed rad/s"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_names: Option<Vec<String>>,
    /// Names of the inputs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_names: Option<Vec<String>>,
    /// Names of the measured outputs (rows of `C`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_names: Option<Vec<String>>,
}

/// Optional human names of a spec's states, inputs and measured outputs; each list,
/// when given, has one entry per state, input or output.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Names {
    /// One per state.
    pub states: Option<Vec<String>>,
    /// One per input.
    pub inputs: Option<Vec<String>>,
    /// One per measured output.
    pub outputs: Option<Vec<String>>,
}

impl Names {
    /// The name of state `i`, if the spec gives names.
    pub fn state(&self, i: usize) -> Option<&str> {
        self.states.as_ref()?.get(i).map(String::as_str)
    }

    /// The name of input `j`, if the spec gives names.
    pub fn input(&self, j: usize) -> Option<&str> {
        self.inputs.as_ref()?.get(j).map(String::as_str)
    }

    /// The name of measured output `i`, if the spec gives names.
    pub fn output(&self, i: usize) -> Option<&str> {
        self.outputs.as_ref()?.get(i).map(String::as_str)
    }
}

fn check_names(
    field: &str,
    names: Option<&Vec<String>>,
    len: usize,
    what: &str,
) -> Result<(), SpecError> {
    let Some(names) = names else {
        return Ok(());
    };
    if names.len() != len {
        return Err(SpecError::field(
            field,
            format!("has {} names, the model has {len} {what}", names.len()),
        ));
    }
    if let Some(i) = names
        .iter()
        .position(|n| n.trim().is_empty() || n.chars().any(char::is_control))
    {
        return Err(SpecError::field(
            field,
            format!("name {} is empty or holds a control character", i + 1),
        ));
    }
    Ok(())
}

/// Which terminal constraint the MPC uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerminalKind {
    /// The maximal positively invariant set of the LQR closed loop.
    Invariant,
    /// No terminal constraint (terminal cost only).
    None,
}

impl TerminalKind {
    /// The spelling used in specs.
    pub fn as_str(self) -> &'static str {
        match self {
            TerminalKind::Invariant => "invariant",
            TerminalKind::None => "none",
        }
    }
}

/// The true plant of a spec whose `plant` section differs from the model.
#[derive(Debug, Clone, PartialEq)]
pub enum TruePlant {
    /// `x+ = A x + B u`.
    Linear {
        /// Discrete state matrix.
        a: DMatrix<f64>,
        /// Discrete input matrix.
        b: DMatrix<f64>,
    },
    /// Nonlinear dynamics, with their linearization at the operating point.
    Nonlinear {
        /// The dynamics.
        dynamics: Arc<Dynamics>,
        /// `dF/dx` at the operating point.
        a: DMatrix<f64>,
        /// `dF/du` at the operating point.
        b: DMatrix<f64>,
    },
}

/// A validated control problem: discrete model, cost and bounds.
///
/// Bounds that a spec omits are infinite. Every matrix is finite and has the right
/// shape; `Q` is symmetric positive semidefinite, `R` symmetric positive definite and
/// `(A, B)` stabilizable.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemSpec {
    /// Problem name.
    pub name: String,
    /// Human description.
    pub description: Option<String>,
    /// Sample period in seconds.
    pub dt_s: f64,
    /// Discrete state matrix (n x n).
    pub a: DMatrix<f64>,
    /// Discrete input matrix (n x m).
    pub b: DMatrix<f64>,
    /// Output matrix (p x n).
    pub c: DMatrix<f64>,
    /// State cost (n x n).
    pub q: DMatrix<f64>,
    /// Input cost (m x m).
    pub r: DMatrix<f64>,
    /// Lower state bounds (may be -inf).
    pub x_min: DVector<f64>,
    /// Upper state bounds (may be +inf).
    pub x_max: DVector<f64>,
    /// Lower input bounds (may be -inf).
    pub u_min: DVector<f64>,
    /// Upper input bounds (may be +inf).
    pub u_max: DVector<f64>,
    /// Terminal constraint kind.
    pub terminal: TerminalKind,
    /// Nonlinear dynamics, when the spec gives them; `a`, `b` are then their
    /// linearization at the operating point, and every state and input is a deviation
    /// from it ([`crate::dynamics`]).
    pub dynamics: Option<Arc<Dynamics>>,
    /// The true plant when it differs from the model.
    pub plant: Option<TruePlant>,
    /// Human names of states, inputs and outputs, where given.
    pub names: Names,
}

impl ProblemSpec {
    /// Number of states n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs m.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Number of measured outputs.
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// The true plant's `(A, B)`: the override when present, else the model (for a
    /// nonlinear plant, its linearization).
    pub fn plant_model(&self) -> (&DMatrix<f64>, &DMatrix<f64>) {
        match &self.plant {
            Some(TruePlant::Linear { a, b } | TruePlant::Nonlinear { a, b, .. }) => (a, b),
            None => (&self.a, &self.b),
        }
    }

    /// The true plant's nonlinear dynamics: the override's, else the model's; `None`
    /// when the true plant is linear.
    pub fn plant_dynamics(&self) -> Option<&Arc<Dynamics>> {
        match &self.plant {
            Some(TruePlant::Nonlinear { dynamics, .. }) => Some(dynamics),
            Some(TruePlant::Linear { .. }) => None,
            None => self.dynamics.as_ref(),
        }
    }

    /// One sample of the controller's model from `x` with input `u` (deviations): the
    /// nonlinear step when the spec has dynamics, else `A x + B u`.
    pub fn model_step(&self, x: &DVector<f64>, u: &DVector<f64>) -> DVector<f64> {
        match &self.dynamics {
            Some(d) => DVector::from_vec(d.step::<f64>(x.as_slice(), u.as_slice())),
            None => &self.a * x + &self.b * u,
        }
    }

    /// Parses and validates a JSON spec.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let raw: RawSpec =
            serde_json::from_str(text).map_err(|e| SpecError::Parse(e.to_string()))?;
        Self::from_raw(&raw)
    }

    /// Validates a spec given as an already-parsed JSON value (an inline request spec).
    pub fn from_json_value(value: &serde_json::Value) -> Result<Self, SpecError> {
        let raw = RawSpec::deserialize(value).map_err(|e| SpecError::Parse(e.to_string()))?;
        Self::from_raw(&raw)
    }

    /// Parses and validates a TOML spec. A parse error echoes at most
    /// [`EXCERPT_CHARS`](crate::error::EXCERPT_CHARS) characters of the offending line,
    /// around its column.
    pub fn from_toml(text: &str) -> Result<Self, SpecError> {
        let raw: RawSpec = toml::from_str(text).map_err(|e| toml_error(text, &e))?;
        Self::from_raw(&raw)
    }

    /// Reads a spec file: TOML when the name ends in `.toml`, JSON otherwise.
    pub fn from_path(path: &Path) -> Result<Self, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|e| SpecError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let is_toml = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("toml"));
        if is_toml {
            Self::from_toml(&text)
        } else {
            Self::from_json(&text)
        }
    }

    /// Validates a raw spec.
    pub fn from_raw(raw: &RawSpec) -> Result<Self, SpecError> {
        if raw.name.trim().is_empty() {
            return Err(SpecError::field("name", "must not be empty"));
        }
        if !raw.dt.is_finite() || raw.dt <= 0.0 {
            return Err(SpecError::field(
                "dt",
                format!("must be a positive number of seconds, got {}", raw.dt),
            ));
        }
        check_size(raw)?;
        check_expression_terms(raw)?;
        let dynamics = match &raw.dynamics {
            None => None,
            Some(d) => {
                if raw.a.is_some() || raw.b.is_some() || raw.ac.is_some() || raw.bc.is_some() {
                    return Err(SpecError::field(
                        "dynamics",
                        "give either nonlinear `dynamics` or a linear model (`A`, `B` or `Ac`, `Bc`), not both",
                    ));
                }
                Some(Dynamics::from_raw(d, raw.dt, "dynamics")?)
            }
        };
        let (a, b) = match (&dynamics, &raw.a, &raw.b, &raw.ac, &raw.bc) {
            (Some(d), ..) => linearize(d, "dynamics")?,
            (None, Some(a), Some(b), None, None) => {
                let a = to_matrix("A", a)?;
                let b = to_matrix("B", b)?;
                (a, b)
            }
            (None, None, None, Some(ac), Some(bc)) => {
                let ac = to_matrix("Ac", ac)?;
                let bc = to_matrix("Bc", bc)?;
                check_square("Ac", &ac)?;
                check_rows("Bc", &bc, ac.nrows())?;
                // The error says what overflowed (a product, the norm, the exponential),
                // not an entry of Ac, which is finite.
                let field = |e: &linalg::ZohError| match e {
                    linalg::ZohError::Product { matrix, .. } => *matrix,
                    _ => "Ac",
                };
                linalg::try_zoh(&ac, &bc, raw.dt)
                    .map_err(|e| SpecError::field(field(&e), e.to_string()))?
            }
            (None, Some(_), None, _, _) => {
                return Err(SpecError::field("B", "missing (A is given)"));
            }
            (None, None, Some(_), _, _) => {
                return Err(SpecError::field("A", "missing (B is given)"));
            }
            (None, None, None, Some(_), None) => {
                return Err(SpecError::field("Bc", "missing (Ac is given)"));
            }
            (None, None, None, None, Some(_)) => {
                return Err(SpecError::field("Ac", "missing (Bc is given)"));
            }
            (None, None, None, None, None) => {
                return Err(SpecError::field(
                    "A",
                    "missing: give a discrete model `A`, `B`, a continuous one `Ac`, `Bc`, or nonlinear `dynamics`",
                ));
            }
            _ => {
                return Err(SpecError::field(
                    "Ac",
                    "give either a discrete model (`A`, `B`) or a continuous one (`Ac`, `Bc`), not both",
                ));
            }
        };
        check_square("A", &a)?;
        let n = a.nrows();
        check_rows("B", &b, n)?;
        let m = b.ncols();
        if m == 0 {
            return Err(SpecError::field(
                "B",
                "must have at least one column (input)",
            ));
        }
        let c = match &raw.c {
            Some(c) => {
                let c = to_matrix("C", c)?;
                check_cols("C", &c, n)?;
                c
            }
            None => DMatrix::identity(n, n),
        };
        let q = to_matrix("Q", &raw.q)?;
        check_shape("Q", &q, n, n)?;
        if !linalg::is_symmetric(&q) {
            return Err(SpecError::field("Q", "must be symmetric"));
        }
        let q_min = linalg::min_symmetric_eigenvalue(&q);
        if q_min.is_nan() {
            return Err(SpecError::field("Q", linalg::EigenError.to_string()));
        }
        if q_min < -1e-10 * q.amax().max(1.0) {
            return Err(SpecError::field(
                "Q",
                format!("must be positive semidefinite (smallest eigenvalue {q_min:.3e})"),
            ));
        }
        let r = to_matrix("R", &raw.r)?;
        check_shape("R", &r, m, m)?;
        if !linalg::is_symmetric(&r) {
            return Err(SpecError::field("R", "must be symmetric"));
        }
        let r_min = linalg::min_symmetric_eigenvalue(&r);
        if r_min.is_nan() || r_min <= 1e-12 * r.amax().max(1.0) {
            return Err(SpecError::field(
                "R",
                format!("must be positive definite (smallest eigenvalue {r_min:.3e})"),
            ));
        }
        let (x_min, x_max) = bounds("x", raw.x_min.as_deref(), raw.x_max.as_deref(), n)?;
        let (u_min, u_max) = bounds("u", raw.u_min.as_deref(), raw.u_max.as_deref(), m)?;
        let terminal = match raw.terminal.as_deref() {
            None | Some("invariant") => TerminalKind::Invariant,
            Some("none") => TerminalKind::None,
            Some(other) => {
                return Err(SpecError::field(
                    "terminal",
                    format!("must be \"invariant\" or \"none\", got {other:?}"),
                ));
            }
        };
        let mode = linalg::uncontrollable_unstable_mode(&a, &b)
            .map_err(|e| SpecError::field("A", e.to_string()))?;
        if let Some(mode) = mode {
            let (field, what) = if dynamics.is_some() {
                (
                    "dynamics",
                    "the linearization at the operating point (A, B)",
                )
            } else {
                ("B", "(A, B)")
            };
            return Err(SpecError::field(
                field,
                format!(
                    "{what} is not stabilizable: the mode with eigenvalue {:.4}{:+.4}i is not controllable",
                    mode.re, mode.im
                ),
            ));
        }
        let plant = match &raw.plant {
            None => None,
            Some(RawPlant {
                a: None,
                b: None,
                dynamics: Some(d),
            }) => {
                let dynamics = Dynamics::from_raw(d, raw.dt, "plant.dynamics")?;
                if dynamics.states() != n || dynamics.inputs() != m {
                    return Err(SpecError::field(
                        "plant.dynamics",
                        format!(
                            "has {} states and {} inputs, the model has {n} and {m}",
                            dynamics.states(),
                            dynamics.inputs()
                        ),
                    ));
                }
                let (pa, pb) = linearize(&dynamics, "plant.dynamics")?;
                Some(TruePlant::Nonlinear {
                    dynamics,
                    a: pa,
                    b: pb,
                })
            }
            Some(RawPlant {
                dynamics: Some(_), ..
            }) => {
                return Err(SpecError::field(
                    "plant.dynamics",
                    "give either `dynamics` or `A` (with `B`) in `plant`, not both",
                ));
            }
            Some(RawPlant { a: None, .. }) => {
                return Err(SpecError::field(
                    "plant.A",
                    "missing: a `plant` section gives `A` (and optionally `B`) or `dynamics`",
                ));
            }
            Some(RawPlant {
                a: Some(pa),
                b: pb,
                dynamics: None,
            }) => {
                let pa = to_matrix("plant.A", pa)?;
                check_shape("plant.A", &pa, n, n)?;
                let pb = match pb {
                    Some(pb) => {
                        let pb = to_matrix("plant.B", pb)?;
                        check_shape("plant.B", &pb, n, m)?;
                        pb
                    }
                    None => b.clone(),
                };
                Some(TruePlant::Linear { a: pa, b: pb })
            }
        };
        check_names("state_names", raw.state_names.as_ref(), n, "states")?;
        check_names("input_names", raw.input_names.as_ref(), m, "inputs")?;
        check_names(
            "output_names",
            raw.output_names.as_ref(),
            c.nrows(),
            "measured outputs",
        )?;
        let names = Names {
            states: raw.state_names.clone(),
            inputs: raw.input_names.clone(),
            outputs: raw.output_names.clone(),
        };
        Ok(ProblemSpec {
            name: raw.name.clone(),
            description: raw.description.clone(),
            dt_s: raw.dt,
            a,
            b,
            c,
            q,
            r,
            x_min,
            x_max,
            u_min,
            u_max,
            terminal,
            dynamics,
            plant,
            names,
        })
    }

    /// The spec as a document in discrete form (continuous models are written as
    /// their discretization, nonlinear ones as their `dynamics`); reading it back
    /// gives an equal spec.
    pub fn to_raw(&self) -> RawSpec {
        let opt_bound = |v: &DVector<f64>| -> Option<Vec<f64>> {
            if v.iter().all(|x| x.is_infinite()) {
                None
            } else {
                Some(v.iter().copied().collect())
            }
        };
        let c = if self.c == DMatrix::identity(self.states(), self.states()) {
            None
        } else {
            Some(from_matrix(&self.c))
        };
        RawSpec {
            name: self.name.clone(),
            description: self.description.clone(),
            dt: self.dt_s,
            a: self.dynamics.is_none().then(|| from_matrix(&self.a)),
            b: self.dynamics.is_none().then(|| from_matrix(&self.b)),
            ac: None,
            bc: None,
            dynamics: self.dynamics.as_ref().map(|d| d.to_raw()),
            c,
            q: from_matrix(&self.q),
            r: from_matrix(&self.r),
            x_min: opt_bound(&self.x_min),
            x_max: opt_bound(&self.x_max),
            u_min: opt_bound(&self.u_min),
            u_max: opt_bound(&self.u_max),
            terminal: Some(self.terminal.as_str().to_string()),
            plant: self.plant.as_ref().map(|p| match p {
                TruePlant::Linear { a, b } => RawPlant {
                    a: Some(from_matrix(a)),
                    b: Some(from_matrix(b)),
                    dynamics: None,
                },
                TruePlant::Nonlinear { dynamics, .. } => RawPlant {
                    a: None,
                    b: None,
                    dynamics: Some(dynamics.to_raw()),
                },
            }),
            state_names: self.names.states.clone(),
            input_names: self.names.inputs.clone(),
            output_names: self.names.outputs.clone(),
        }
    }

    /// The spec as pretty JSON.
    pub fn to_json(&self) -> String {
        // RawSpec holds only strings, numbers and arrays: serialization cannot fail.
        serde_json::to_string_pretty(&self.to_raw()).unwrap_or_default()
    }

    /// The spec as TOML.
    pub fn to_toml(&self) -> Result<String, SpecError> {
        toml::to_string(&self.to_raw()).map_err(|e| SpecError::Parse(e.to_string()))
    }
}

/// `toml`'s parse error as its own message renders it (line, column, the line with a
/// caret under the error, the message), but with the line cut to a window of
/// [`EXCERPT_CHARS`](crate::error::EXCERPT_CHARS) characters around the column and the
/// message to [`MESSAGE_CHARS`]:
/// `toml` echoes the whole line, and a spec's line may be megabytes long.
fn toml_error(text: &str, e: &toml::de::Error) -> SpecError {
    let message = clip(e.message().trim_end(), MESSAGE_CHARS);
    let located = e.span().and_then(|span| {
        let start = span.start.min(text.len());
        let before = text.get(..start)?;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let rest = &text[line_start..];
        let line = rest
            .split('\n')
            .next()
            .unwrap_or(rest)
            .trim_end_matches('\r');
        let column = before[line_start..].chars().count();
        let marked = text.get(start..span.end.min(text.len()))?.chars().count();
        Some((before.matches('\n').count() + 1, line, column, marked))
    });
    let Some((line_no, line, column, marked)) = located else {
        return SpecError::Parse(clip(e.to_string().trim_end(), MESSAGE_CHARS));
    };
    let (shown, at) = excerpt(line, column);
    let carets = marked.clamp(1, (shown.chars().count().saturating_sub(at)).max(1));
    let gutter = " ".repeat(line_no.to_string().len());
    SpecError::Parse(format!(
        "TOML parse error at line {line_no}, column {}\n{gutter} |\n{line_no} | {shown}\n{gutter} | {}{}\n{message}",
        column + 1,
        " ".repeat(at),
        "^".repeat(carets),
    ))
}

/// Refuses a spec whose expressions (`dynamics.f` and `plant.dynamics.f`) hold more than
/// [`MAX_SPEC_TERMS`] terms together, naming the expression that crosses the limit,
/// before any of them is parsed or compiled ([`crate::expr`], "Limits"). An expression
/// that is too long, has more than [`MAX_TERMS`] terms or is not made of the grammar's
/// tokens stops the count: its own parse refuses it, more precisely.
fn check_expression_terms(raw: &RawSpec) -> Result<(), SpecError> {
    let sections = [
        ("dynamics", raw.dynamics.as_ref()),
        (
            "plant.dynamics",
            raw.plant.as_ref().and_then(|p| p.dynamics.as_ref()),
        ),
    ];
    let mut total = 0usize;
    for (prefix, dynamics) in sections {
        for (i, text) in dynamics.iter().flat_map(|d| d.f.iter().enumerate()) {
            let Some(terms) = expr::terms(text).filter(|&t| t <= MAX_TERMS) else {
                return Ok(());
            };
            total += terms;
            if total > MAX_SPEC_TERMS {
                return Err(SpecError::field(
                    format!("{prefix}.f[{i}]"),
                    format!(
                        "the spec's expressions have {total} terms up to this one, more than the \
                         limit of {MAX_SPEC_TERMS} for one spec (numbers, names and operators \
                         of `dynamics.f` and `plant.dynamics.f` together)"
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The linearization `(A, B)` of one sample at the operating point.
fn linearize(d: &Dynamics, field: &str) -> Result<(DMatrix<f64>, DMatrix<f64>), SpecError> {
    let n = d.states();
    let (_, a, b) = d.step_jacobian(&vec![0.0; n], &vec![0.0; d.inputs()]);
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(SpecError::field(
            field,
            "the linearization of one sample at the operating point is not finite",
        ));
    }
    Ok((a, b))
}

fn to_matrix(field: &str, raw: &RawMatrix) -> Result<DMatrix<f64>, SpecError> {
    let m = match raw {
        RawMatrix::Scalar(x) => DMatrix::from_element(1, 1, *x),
        RawMatrix::Rows(rows) => {
            let nrows = rows.len();
            if nrows == 0 {
                return Err(SpecError::field(field, "must have at least one row"));
            }
            let ncols = rows[0].len();
            if ncols == 0 {
                return Err(SpecError::field(field, "rows must not be empty"));
            }
            for (i, row) in rows.iter().enumerate() {
                if row.len() != ncols {
                    return Err(SpecError::field(
                        field,
                        format!(
                            "ragged matrix: row {i} has {} entries, row 0 has {ncols}",
                            row.len()
                        ),
                    ));
                }
            }
            DMatrix::from_fn(nrows, ncols, |i, j| rows[i][j])
        }
    };
    check_finite_matrix(field, &m)?;
    Ok(m)
}

fn from_matrix(m: &DMatrix<f64>) -> RawMatrix {
    RawMatrix::Rows(
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
            .collect(),
    )
}

fn check_finite_matrix(field: &str, m: &DMatrix<f64>) -> Result<(), SpecError> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            if !m[(i, j)].is_finite() {
                return Err(SpecError::field(
                    format!("{field}[{i}][{j}]"),
                    format!("must be a finite number, got {}", m[(i, j)]),
                ));
            }
        }
    }
    Ok(())
}

fn check_square(field: &str, m: &DMatrix<f64>) -> Result<(), SpecError> {
    if m.nrows() != m.ncols() {
        return Err(SpecError::field(
            field,
            format!("must be square, got {}x{}", m.nrows(), m.ncols()),
        ));
    }
    Ok(())
}

fn check_rows(field: &str, m: &DMatrix<f64>, rows: usize) -> Result<(), SpecError> {
    if m.nrows() != rows {
        return Err(SpecError::field(
            field,
            format!("must have {rows} rows (one per state), got {}", m.nrows()),
        ));
    }
    Ok(())
}

fn check_cols(field: &str, m: &DMatrix<f64>, cols: usize) -> Result<(), SpecError> {
    if m.ncols() != cols {
        return Err(SpecError::field(
            field,
            format!(
                "must have {cols} columns (one per state), got {}",
                m.ncols()
            ),
        ));
    }
    Ok(())
}

fn check_shape(field: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<(), SpecError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(SpecError::field(
            field,
            format!("must be {rows}x{cols}, got {}x{}", m.nrows(), m.ncols()),
        ));
    }
    Ok(())
}

fn bounds(
    prefix: &str,
    lo: Option<&[f64]>,
    hi: Option<&[f64]>,
    len: usize,
) -> Result<(DVector<f64>, DVector<f64>), SpecError> {
    let read = |name: String, v: Option<&[f64]>, default: f64| -> Result<DVector<f64>, SpecError> {
        match v {
            None => Ok(DVector::from_element(len, default)),
            Some(v) => {
                if v.len() != len {
                    return Err(SpecError::field(
                        &name,
                        format!("must have {len} entries, got {}", v.len()),
                    ));
                }
                for (i, x) in v.iter().enumerate() {
                    if !x.is_finite() {
                        return Err(SpecError::field(
                            format!("{name}[{i}]"),
                            format!(
                                "must be a finite number, got {x} (omit the field for no bound)"
                            ),
                        ));
                    }
                }
                Ok(DVector::from_column_slice(v))
            }
        }
    };
    let lo_name = format!("{prefix}_min");
    let hi_name = format!("{prefix}_max");
    let lo = read(lo_name.clone(), lo, f64::NEG_INFINITY)?;
    let hi = read(hi_name.clone(), hi, f64::INFINITY)?;
    for i in 0..len {
        if lo[i] > hi[i] {
            return Err(SpecError::field(
                format!("{lo_name}[{i}]"),
                format!("{} is above {hi_name}[{i}] = {}", lo[i], hi[i]),
            ));
        }
    }
    Ok((lo, hi))
}
