//! A wrong cloud: a fault model for the function's answers.
//!
//! The latency and loss models decide *whether and when* an answer arrives; this one
//! decides whether it is *right*. Each invocation of a node with `wrong_answers` draws
//! (from its own random stream) at most one of four kinds, each with its probability:
//!
//! | key            | the function answers with                                          | caught by |
//! |----------------|---------------------------------------------------------------------|-----------|
//! | `bound`        | every input at its upper bound for the whole plan, states rolled out honestly by the model, claiming the controller's spec | state bounds (or terminal set) |
//! | `lying_states` | the same inputs, with states that claim to stay at the requested state | model check |
//! | `no_terminal`  | the plan of the same MPC without its terminal constraint, claiming the controller's spec | terminal set, where it matters |
//! | `skewed_model` | the plan of the MPC of a model whose actuator gain (`B`) is `skew_gain` times the controller's, with that model's fingerprint (a version skew) | fingerprint |
//!
//! Every result of a wrong answer is reported `optimal` where the honest function
//! found a plan (`bound`, `lying_states`: every horizon). The kinds that need another
//! MPC (`no_terminal`, `skewed_model`) send the request with that model as an inline
//! spec, so they work in process and against a real function that accepts inline
//! specs. A `no_terminal` plan that happens to end inside the terminal set is a
//! correct plan and is used: only unsafe answers must be discarded.

use mpc_protocol::{HorizonResult, Rows, SolveRequest, SolveResponse, Status};
use nalgebra::DVector;
use plant_model::{ProblemSpec, TerminalKind};
use serde::{Deserialize, Serialize};

/// The `wrong_answers` table of a node: a probability per kind (their sum at most 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrongAnswers {
    /// Inputs at the upper bound, honest states.
    #[serde(default)]
    pub bound: f64,
    /// Inputs at the upper bound, states that claim to stay put.
    #[serde(default)]
    pub lying_states: f64,
    /// The MPC without its terminal constraint.
    #[serde(default)]
    pub no_terminal: f64,
    /// The MPC of a model with the actuator gain scaled by `skew_gain`.
    #[serde(default)]
    pub skewed_model: f64,
    /// Factor on `B` of the skewed model (default 1.3).
    #[serde(default = "default_skew_gain")]
    pub skew_gain: f64,
}

fn default_skew_gain() -> f64 {
    1.3
}

impl Default for WrongAnswers {
    fn default() -> Self {
        Self {
            bound: 0.0,
            lying_states: 0.0,
            no_terminal: 0.0,
            skewed_model: 0.0,
            skew_gain: default_skew_gain(),
        }
    }
}

/// One kind of wrong answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WrongKind {
    /// See [`WrongAnswers::bound`].
    Bound,
    /// See [`WrongAnswers::lying_states`].
    LyingStates,
    /// See [`WrongAnswers::no_terminal`].
    NoTerminal,
    /// See [`WrongAnswers::skewed_model`].
    SkewedModel,
}

impl WrongKind {
    /// The scenario key.
    pub fn as_str(self) -> &'static str {
        match self {
            WrongKind::Bound => "bound",
            WrongKind::LyingStates => "lying_states",
            WrongKind::NoTerminal => "no_terminal",
            WrongKind::SkewedModel => "skewed_model",
        }
    }
}

impl WrongAnswers {
    fn kinds(&self) -> [(WrongKind, f64); 4] {
        [
            (WrongKind::Bound, self.bound),
            (WrongKind::LyingStates, self.lying_states),
            (WrongKind::NoTerminal, self.no_terminal),
            (WrongKind::SkewedModel, self.skewed_model),
        ]
    }

    /// Probability that an answer is wrong.
    pub fn total(&self) -> f64 {
        self.kinds().iter().map(|(_, p)| p).sum()
    }

    /// Checks the probabilities and the gain.
    pub fn check(&self) -> Result<(), String> {
        for (kind, p) in self.kinds() {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(format!(
                    "wrong_answers.{} must be a probability in [0, 1], got {p}",
                    kind.as_str()
                ));
            }
        }
        if self.total() > 1.0 + 1e-12 {
            return Err(format!(
                "wrong_answers: the probabilities add up to {}, more than 1",
                self.total()
            ));
        }
        if !(self.skew_gain.is_finite() && self.skew_gain > 0.0 && self.skew_gain != 1.0) {
            return Err(format!(
                "wrong_answers.skew_gain must be a positive number other than 1, got {}",
                self.skew_gain
            ));
        }
        Ok(())
    }

    /// The kind for a uniform draw `u` in `[0, 1)`: the kinds take consecutive slices
    /// of `[0, total)`.
    pub fn pick(&self, u: f64) -> Option<WrongKind> {
        let mut edge = 0.0;
        for (kind, p) in self.kinds() {
            edge += p;
            if u < edge {
                return Some(kind);
            }
        }
        None
    }
}

/// A node's wrong function, made for one controller's spec.
#[derive(Debug, Clone)]
pub struct WrongFunction {
    spec: ProblemSpec,
    no_terminal: serde_json::Value,
    skewed: serde_json::Value,
}

impl WrongFunction {
    /// The wrong answers for the controller's `spec` (its model, not the true plant).
    pub fn new(spec: &ProblemSpec, config: &WrongAnswers) -> Result<Self, String> {
        let inline = |spec: &ProblemSpec| {
            let mut raw = spec.to_raw();
            raw.plant = None;
            serde_json::to_value(raw).map_err(|e| e.to_string())
        };
        let mut no_terminal = spec.clone();
        no_terminal.terminal = TerminalKind::None;
        no_terminal.plant = None;
        // The skewed model: the actuator gain times `skew_gain`; for a nonlinear spec, its
        // linearization (`A`, `B`) so skewed, as a linear spec.
        let mut skewed = spec.clone();
        skewed.b *= config.skew_gain;
        skewed.dynamics = None;
        skewed.plant = None;
        Ok(Self {
            spec: spec.clone(),
            no_terminal: inline(&no_terminal)?,
            skewed: inline(&skewed)?,
        })
    }

    /// The request as the wrong function solves it.
    pub fn request(&self, kind: WrongKind, request: &mut SolveRequest) {
        let spec = match kind {
            WrongKind::NoTerminal => &self.no_terminal,
            WrongKind::SkewedModel => &self.skewed,
            WrongKind::Bound | WrongKind::LyingStates => return,
        };
        request.problem = None;
        request.spec = Some(spec.clone());
    }

    /// The answer as the wrong function sends it, for the request the controller made.
    pub fn response(&self, kind: WrongKind, request: &SolveRequest, response: &mut SolveResponse) {
        match kind {
            WrongKind::SkewedModel => {}
            WrongKind::NoTerminal => response.fingerprint = request.fingerprint.clone(),
            WrongKind::Bound | WrongKind::LyingStates => {
                response.fingerprint = request.fingerprint.clone();
                for result in &mut response.results {
                    *result = self.full_input(result.horizon, &request.state, kind);
                }
            }
        }
    }

    fn full_input(&self, horizon: u32, state: &[f64], kind: WrongKind) -> HorizonResult {
        let spec = &self.spec;
        let u: Vec<f64> = spec
            .u_max
            .iter()
            .map(|&hi| if hi.is_finite() { hi } else { 1.0 })
            .collect();
        let u_vec = DVector::from_column_slice(&u);
        let mut x = DVector::from_column_slice(state);
        let mut states = Rows::with_capacity(horizon as usize + 1, state.len());
        states.push(state);
        for _ in 0..horizon {
            if kind == WrongKind::Bound {
                // Rolled out honestly, on the controller's own model.
                x = spec.model_step(&x, &u_vec);
            }
            states.push(x.as_slice());
        }
        HorizonResult {
            horizon,
            status: Status::Optimal,
            cost: Some(0.0),
            inputs: Some(std::iter::repeat_n(&u, horizon as usize).collect()),
            states: Some(states),
            iterations: 1,
            solve_time_us: 1,
            message: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_take_consecutive_slices_and_bad_values_are_named() {
        let w = WrongAnswers {
            bound: 0.1,
            lying_states: 0.2,
            no_terminal: 0.0,
            skewed_model: 0.3,
            ..WrongAnswers::default()
        };
        w.check().unwrap();
        assert_eq!(w.pick(0.05), Some(WrongKind::Bound));
        assert_eq!(w.pick(0.25), Some(WrongKind::LyingStates));
        assert_eq!(w.pick(0.35), Some(WrongKind::SkewedModel));
        assert_eq!(w.pick(0.65), None);
        let too_much = WrongAnswers {
            bound: 0.7,
            lying_states: 0.7,
            ..WrongAnswers::default()
        };
        assert!(too_much.check().unwrap_err().contains("add up to"));
        let negative = WrongAnswers {
            no_terminal: -0.1,
            ..WrongAnswers::default()
        };
        assert!(
            negative
                .check()
                .unwrap_err()
                .contains("wrong_answers.no_terminal")
        );
        let unit = WrongAnswers {
            skew_gain: 1.0,
            ..WrongAnswers::default()
        };
        assert!(unit.check().unwrap_err().contains("skew_gain"));
    }
}
