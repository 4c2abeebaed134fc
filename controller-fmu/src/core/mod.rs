//! The assisted controller of the paper's section V: a local LQR assisted by a
//! stateless cloud MPC, with no clock and no I/O.
//!
//! ```
//! use std::sync::Arc;
//!
//! use controller_fmu::core::{Config, Controller, Mode};
//! use plant_model::{catalog, Design};
//!
//! let design = Arc::new(Design::new(catalog::get("paper-example").unwrap()).unwrap());
//! let mut controller = Controller::new(design, Config::new("paper-example"))?;
//! // Sample k: measure, predict, ask (nothing to ask: no cloud configured) ...
//! let outgoing = controller.begin_step(&[1.0, 0.05], 0.0)?;
//! assert!(outgoing.is_empty());
//! // ... and decide the input for sample k + 1 from what arrived in time.
//! let output = controller.finish_step(Vec::new());
//! assert_eq!(output.mode, Mode::Local);
//! assert!(output.u[0].abs() <= 1.75);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # One sample of the controller
//!
//! The controller runs with a one-sample delay, so that the whole period is available
//! for the cloud. At sample `k`, with the input `u_k` (the output decided one sample
//! earlier, which the actuator applies during `[k, k+1)`):
//!
//! 1. [`Controller::begin_step`] takes `y_k` and the set-point `r` (of the first state)
//!    for `k+1`, updates the estimate `x̂_k` ([observer](#observer)), predicts
//!    `x̂_{k+1} = A x̂_k + B u_k` (`F(x̂_k, u_k)`, one sample of the spec's integrator,
//!    for a spec with nonlinear `dynamics`), completes `r` into the equilibrium
//!    `(x_r, u_r)` and
//!    returns the requests for `x̂_{k+1}` with `seq = k+1` (sample indices count from
//!    0, so the first requests carry `seq = 1`).
//! 2. The driver (FMU or harness) sends them and collects what arrives in time.
//! 3. [`Controller::finish_step`] certifies the responses and decides `u_{k+1}`:
//!    * **assisted** (mode 1): the selected certified plan's first input, `β = 0`;
//!    * **transition** (mode 2): no certified plan this sample, but the last one still
//!      has inputs: `u = β(j) sat(u_lqr) + (1 - β(j)) u_mpc[j]`, `j` samples after the
//!      plan's first input, with `β(j) = 1 - exp(-j/τ)` ([`GradualConfig`]), unless
//!      the model's next state from that blend leaves the state bounds: then the
//!      nearest input that keeps it inside ([the one-step guard](guard));
//!    * **local** (mode 0): `u = sat(u_r - K (x̂_{k+1} - x_r))`, `β = 1`.
//!
//! The LQR part (local and transition) tracks the set-point limited to
//! `|r - x̂_{k+1,1}| <= setpoint_limit` (0 = no limit); the cloud always gets the full
//! set-point (for a spec with a robust terminal set, the nearest set-point of its safe
//! range, `plant_model::robust::RobustSet::setpoint_range`: beyond it the terminal set is
//! empty and no plan could be certified). For a spec with nonlinear dynamics the limited set-point then passes the
//! reference governor of its robust terminal set (`plant_model::Design::governed_setpoint`):
//! the nearest set-point whose set holds `x̂_{k+1}`, so that the LQR keeps every bound
//! of the nonlinear model (the argument is in `plant_model::robust`). The output is
//! saturated to the input bounds and always finite.
//!
//! # Requests
//!
//! With `cloud`, every configured horizon is asked each sample, one request per
//! horizon ([`Fanout::PerHorizon`]) or one for all ([`Fanout::Batch`]). For a spec with
//! nonlinear dynamics every request carries the rest of the plan in use, shifted, as
//! the SQP's start (`initial_inputs`); the answers do not depend on it beyond the
//! solver's tolerance. With `edge`, the
//! edge node gets one request per sample: the horizon in use while assisted, the
//! longest configured horizon otherwise (transition, local, start), because the edge
//! is the fallback that must stay feasible when the cloud is gone.
//!
//! # Certification: no plan is applied that the controller has not certified
//!
//! A response counts only if its `seq` is the one asked this sample (else
//! [`Stats::stale_seq`]), its `problem` is [`Config::problem_name`], its
//! `fingerprint`, when it has one, is the controller's own
//! ([`plant_model::ProblemSpec::fingerprint`]; every request carries it), and each
//! result's horizon was asked of that node. An `optimal` result, from the cloud or the
//! edge, is used only once [certified](certify) with the controller's own model and
//! design: well formed, its inputs within the input bounds, its first state the one
//! asked about, its states the model's roll-out of its inputs, that roll-out within
//! the state bounds and ending in the terminal set of the request's reference. The
//! state asked about is the prediction, with violations of a state bound smaller than
//! [`plant_model::tolerance::BOUND_TOL`] (solver rounding in the previous plan) snapped to the bound
//! ([`plant_model::tolerance::snap`]).
//! Everything else is discarded and counted by reason ([`Stats::discarded`]); the
//! discards of the last sample are in [`Controller::step_discards`]. The certificate's
//! guarantee, and what it does not cover, is in [`certify`]'s docs.
//!
//! # Observer
//!
//! `x̂ = y` when `C` is the identity; otherwise a steady-state Kalman filter with the
//! noise model of [`ObserverConfig`], started from `C⁺ y_0`. The observer always uses
//! the input actually applied (the previous output).
//!
//! # Numbers that are not finite
//!
//! The controller never acts on a number that is not finite, and never replaces one
//! silently. Finite inputs can still give one: a measurement near `f64::MAX` overflows
//! the estimate, `K x̂` overflows for an absurd estimate, a nonlinear model can be NaN
//! at a finite state (`sqrt` of a negative number). Each is a [`StepError::Numerical`]
//! whose message names what was not finite, with the numbers: the state estimate after
//! the measurement `y`; the model at `x`, `u` (the prediction, or the transition
//! mode's next state under its blended input); the equilibrium of a set-point; the local
//! set-point; the LQR input. [`Controller::begin_step`] refuses the sample then and
//! changes nothing. [`Controller::finish_step`] (the transition mode's next state) keeps
//! the output as it was and the controller has failed ([`Controller::failure`]), so that
//! the next `begin_step` says so. A plan from the network under which the model is not
//! finite is discarded ([`certify`]), not an error: the controller goes on without it.

pub mod certify;
mod config;
pub mod guard;
mod observer;
mod state;

#[cfg(test)]
mod tests;

use std::sync::Arc;

use mpc_protocol::{ProblemDims, SolveRequest, SolveResponse, Status};
use nalgebra::DVector;
use plant_model::{Design, Equilibrium, ReferenceError};

pub use certify::{Discard, DiscardCounts, DiscardReason};
pub use config::{
    Config, ConfigError, Fanout, GradualConfig, MAX_HORIZON, MAX_HORIZONS, Mode, Node,
    ObserverConfig, Selection, Settings, SettingsError, parse_horizons,
};
pub use state::StateError;

use certify::{Claim, Scratch};
use guard::Guarded;

use observer::Observer;

/// A request for one node, as [`Controller::begin_step`] makes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Where to send it.
    pub node: Node,
    /// The request; `seq` is `k+1`, the sample the answer is for.
    pub request: SolveRequest,
}

/// A response that arrived in time, from the node it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrived {
    /// Which node answered.
    pub node: Node,
    /// The answer as received (validated by [`Controller::finish_step`]).
    pub response: SolveResponse,
}

/// What the controller puts out for the coming sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Control input, one per input of the model; finite and within the bounds.
    pub u: Vec<f64>,
    /// Local, assisted or transition.
    pub mode: Mode,
    /// Horizon of the plan in use; 0 in local mode.
    pub horizon: u32,
    /// LQR weight of eq. (gradual): 0 assisted, 1 local.
    pub beta: f64,
    /// Estimated state for the sample `u` is applied in (`x̂_{k+1}`).
    pub x_hat: Vec<f64>,
}

/// Counters of what the controller did and what it received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stats {
    /// Samples begun ([`Controller::begin_step`] calls that succeeded).
    pub steps: u64,
    /// [`Controller::begin_step`] calls rejected (non-finite or mis-sized input).
    pub step_errors: u64,
    /// Requests made.
    pub requests: u64,
    /// Responses handed to [`Controller::finish_step`].
    pub responses: u64,
    /// `optimal` results that were certified.
    pub valid: u64,
    /// Results discarded, by reason (wrong problem or spec, horizon not asked, a plan
    /// that failed certification).
    pub discarded: DiscardCounts,
    /// Responses whose `seq` is not the one asked this sample.
    pub stale_seq: u64,
    /// Results with status `infeasible`.
    pub infeasible: u64,
    /// Results with status `skipped`.
    pub skipped: u64,
    /// Results with status `failed`.
    pub failed: u64,
    /// Samples decided in local mode.
    pub local: u64,
    /// Samples decided in assisted mode.
    pub assisted: u64,
    /// Samples decided in transition mode.
    pub transition: u64,
    /// Assisted samples whose plan came from the edge node.
    pub edge_used: u64,
    /// Transition samples whose blended input the one-step guard moved to keep the next
    /// state inside the bounds.
    pub guarded: u64,
}

/// Why [`Controller::begin_step`] rejected a sample; the output stays as it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// `y` has the wrong number of entries.
    #[error("y has {got} entries, the problem has {want} measured outputs")]
    Dimension {
        /// Entries given.
        got: usize,
        /// Rows of `C`.
        want: usize,
    },
    /// An input is NaN or infinite; the name is the FMU's (`y[1]` is the first output).
    #[error("{0} is not a finite number")]
    NonFinite(String),
    /// The set-point has no equilibrium.
    #[error("set-point r = {r}: {source}")]
    Reference {
        /// The set-point given.
        r: f64,
        /// Why it has no equilibrium.
        source: ReferenceError,
    },
    /// A number the controller computed from finite inputs is not finite, and the
    /// controller does not act on it: the state estimate after a measurement (it
    /// overflowed), the model's next state at a finite state and input (the model is not
    /// finite there, or overflows), the equilibrium of the set-point, the reference
    /// governor's set-point, the LQR input, the transition mode's next state. The
    /// message names which, with the numbers. [`Controller::begin_step`] commits nothing
    /// then; from [`Controller::finish_step`] it is the controller's
    /// [`failure`](Controller::failure).
    #[error("{0}")]
    Numerical(String),
    /// The last [`Controller::finish_step`] could not decide (its
    /// [`failure`](Controller::failure)): no sample begins until a state is restored.
    #[error(
        "the controller has failed: the decision of the previous sample could not be made ({0})"
    )]
    Failed(Box<StepError>),
}

impl StepError {
    /// Whether the controller's own arithmetic failed ([`StepError::Numerical`], or
    /// [`StepError::Failed`] after it) rather than an input being refused. The FMU
    /// answers the first with its error state and the second by refusing the step alone.
    #[must_use]
    pub fn is_failure(&self) -> bool {
        matches!(self, StepError::Numerical(_) | StepError::Failed(_))
    }
}

/// The request of the current sample, waiting for its answers.
#[derive(Debug, Clone, PartialEq)]
struct Pending {
    seq: u64,
    /// `x̂_{k+1}`, the state predicted.
    x_pred: DVector<f64>,
    /// The state asked about: `x_pred` with rounding-size bound violations snapped
    /// ([`plant_model::tolerance::snap`]).
    x_req: DVector<f64>,
    /// The set-point for the cloud and after limiting, for the LQR.
    r: f64,
    r_local: f64,
    eq_local: Equilibrium,
    /// The horizon asked of the edge node (0: none).
    edge_horizon: u32,
    /// `x_r` of the cloud's set-point `r`.
    x_ref: DVector<f64>,
    /// `h - G θ` of the cloud's set-point (empty without a terminal set).
    terminal_rhs: DVector<f64>,
    /// `terminal_rhs` widened by [`plant_model::tolerance::TERMINAL_TOL`].
    terminal_limit: Vec<f64>,
}

/// The open-loop sequence of the last valid plan.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    horizon: u32,
    /// The sample its first input was applied in.
    first_seq: u64,
    /// `inputs[j]`, row-major (`horizon` x m).
    inputs: Vec<f64>,
}

/// The assisted controller. Cheap to clone apart from its vectors; the design is shared.
#[derive(Debug, Clone)]
pub struct Controller {
    design: Arc<Design>,
    config: Config,
    /// The spec sent inline with every request ([`Config::inline_spec`]).
    spec_json: Option<serde_json::Value>,
    /// The spec's fingerprint, sent with every request and compared with every answer's.
    fingerprint: String,
    observer: Observer,
    dims: ProblemDims,
    outputs: usize,
    /// `seq` of the next sample (`k+1` of the next `begin_step`).
    next_seq: u64,
    /// `x̂_{k|k-1}` for the next measurement; `None` before the first.
    x_prior: Option<DVector<f64>>,
    pending: Option<Pending>,
    plan: Option<Plan>,
    output: Output,
    stats: Stats,
    /// The discards of the last [`Controller::finish_step`].
    discards: Vec<Discard>,
    /// Why the last [`Controller::finish_step`] could not decide, once it could not.
    failure: Option<StepError>,
    scratch: Scratch,
}

/// What [`Controller::finish_step`] decided, applied only when every number is finite.
struct Decision {
    u: DVector<f64>,
    mode: Mode,
    horizon: u32,
    beta: f64,
    plan: PlanUpdate,
    /// An assisted sample whose plan came from the edge node.
    from_edge: bool,
    /// A transition sample whose blend the one-step guard moved.
    guarded: bool,
}

/// The plan in use after a decision.
enum PlanUpdate {
    /// The newly certified plan (assisted).
    New(Plan),
    /// The one in use (transition).
    Keep,
    /// None (local).
    Clear,
}

impl Controller {
    /// A controller for `design` in local mode, with the output `sat(0)`.
    ///
    /// # Errors
    ///
    /// [`ConfigError`] for a bad field of `config`, or an observer that cannot be built
    /// from the problem's `C`.
    pub fn new(design: Arc<Design>, config: Config) -> Result<Controller, ConfigError> {
        config.check()?;
        let spec = &design.spec;
        let observer = Observer::new(spec, &config.observer)?;
        let dims = ProblemDims {
            states: spec.states(),
            inputs: spec.inputs(),
        };
        let outputs = spec.outputs();
        let u0 = design.saturate(&DVector::zeros(dims.inputs));
        let spec_json = if config.inline_spec {
            if spec.name != config.problem_name {
                return Err(ConfigError::Invalid {
                    field: "problem_name",
                    message: format!(
                        "is {:?}, but the inline spec is named {:?} (the function answers with the spec's name)",
                        config.problem_name, spec.name
                    ),
                });
            }
            let mut raw = spec.to_raw();
            raw.plant = None;
            Some(serde_json::to_value(raw).map_err(|e| ConfigError::Invalid {
                field: "inline_spec",
                message: e.to_string(),
            })?)
        } else {
            None
        };
        let output = Output {
            u: u0.iter().copied().collect(),
            mode: Mode::Local,
            horizon: 0,
            beta: 1.0,
            x_hat: vec![0.0; dims.states],
        };
        let fingerprint = spec.fingerprint();
        Ok(Controller {
            scratch: Scratch::new(&design),
            design,
            config,
            spec_json,
            fingerprint,
            observer,
            dims,
            outputs,
            next_seq: 1,
            x_prior: None,
            pending: None,
            plan: None,
            output,
            stats: Stats::default(),
            discards: Vec::new(),
            failure: None,
        })
    }

    /// The design the controller was built from.
    #[must_use]
    pub fn design(&self) -> &Arc<Design> {
        &self.design
    }

    /// Spectral radius of the observer's estimation error dynamics `(I - LC) A`; 0 when
    /// every state is measured. Below 1 for every controller that [`Controller::new`]
    /// accepts.
    #[must_use]
    pub fn observer_error_radius(&self) -> f64 {
        self.observer.error_spectral_radius(&self.design.spec.a)
    }

    /// The configuration the controller was built with.
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Sample k: measurement `y_k` (one per row of C), set-point `r` of the first state
    /// for k+1. Updates `x̂_k`, predicts `x̂_{k+1} = A x̂_k + B u_k` (or `F(x̂_k, u_k)`
    /// for nonlinear dynamics), returns the requests
    /// for k+1 (none without `cloud` and `edge`).
    ///
    /// # Errors
    ///
    /// [`StepError`] for a mis-sized or non-finite `y`, a non-finite `r`, a set-point
    /// without equilibrium, a number computed from them that is not finite
    /// ([`StepError::Numerical`]: the estimate, the model's prediction, an equilibrium,
    /// the LQR input), or a controller that has [failed](Controller::failure)
    /// ([`StepError::Failed`]). Nothing changes then: the output stays as it was.
    pub fn begin_step(&mut self, y: &[f64], r: f64) -> Result<Vec<Outgoing>, StepError> {
        let result = self.try_begin_step(y, r);
        if result.is_err() {
            self.stats.step_errors += 1;
        }
        result
    }

    fn try_begin_step(&mut self, y: &[f64], r: f64) -> Result<Vec<Outgoing>, StepError> {
        if let Some(failure) = &self.failure {
            return Err(StepError::Failed(Box::new(failure.clone())));
        }
        if y.len() != self.outputs {
            return Err(StepError::Dimension {
                got: y.len(),
                want: self.outputs,
            });
        }
        if let Some(i) = y.iter().position(|v| !v.is_finite()) {
            return Err(StepError::NonFinite(format!("y[{}]", i + 1)));
        }
        if !r.is_finite() {
            return Err(StepError::NonFinite("r".to_owned()));
        }
        let y = DVector::from_column_slice(y);
        let x_hat = match &self.x_prior {
            Some(prior) => self.observer.correct(prior, &y),
            None => self.observer.initial(&y),
        };
        if !all_finite(&x_hat) {
            return Err(StepError::Numerical(format!(
                "the state estimate is not finite after the measurement y = {:?}: x_hat = {:?}",
                y.as_slice(),
                x_hat.as_slice()
            )));
        }
        // `output.u` is finite (an invariant of every output, checked by restore_state).
        let u_now = DVector::from_column_slice(&self.output.u);
        let x_pred = self.design.spec.model_step(&x_hat, &u_now);
        if !all_finite(&x_pred) {
            return Err(self.model_not_finite(&x_hat, &u_now, &x_pred, "the prediction"));
        }
        // The function's MPC tracks the nearest set-point of a robust design's safe range.
        let eq_cloud = self.equilibrium(cloud_setpoint(&self.design, r))?;
        let mut r_local = limit_setpoint(r, x_pred[0], self.config.setpoint_limit);
        // A nonlinear spec's robust set: the reference governor of `plant_model::robust`
        // moves the local set-point only to one whose set holds the predicted state.
        if let Some(governed) = self.design.governed_setpoint(&x_pred, r_local) {
            r_local = governed;
        }
        if !r_local.is_finite() {
            return Err(StepError::Numerical(format!(
                "the local set-point (limited, governed) is not finite at the predicted state \
                 x_hat = {:?}: {r_local}",
                x_pred.as_slice()
            )));
        }
        let eq_local = if r_local == r {
            eq_cloud.clone()
        } else {
            self.equilibrium(r_local)?
        };
        // The LQR input of local and transition mode, checked here so that
        // `finish_step` has a finite one whatever arrives (it is recomputed there: the
        // same numbers, and the saved state stays as it is).
        self.lqr_input(&x_pred, &eq_local, r_local)?;

        // Accepted: commit.
        let seq = self.next_seq;
        self.next_seq += 1;
        self.stats.steps += 1;
        self.x_prior = Some(x_pred.clone());
        let longest = *self.config.horizons.last().unwrap_or(&1);
        let edge_horizon = if !self.config.edge {
            0
        } else if self.output.mode == Mode::Assisted && self.output.horizon > 0 {
            self.output.horizon
        } else {
            longest
        };
        let x_req = snap_to_bounds(&self.design, &x_pred);
        let (terminal_rhs, terminal_limit) = certify::terminal_rows(&self.design, &eq_cloud.theta);
        let outgoing = self.requests(seq, &x_req, &eq_cloud.x, edge_horizon);
        self.stats.requests += outgoing.len() as u64;
        self.pending = Some(Pending {
            seq,
            x_pred,
            x_req,
            r,
            r_local,
            eq_local,
            edge_horizon,
            x_ref: eq_cloud.x,
            terminal_limit,
            terminal_rhs,
        });
        Ok(outgoing)
    }

    fn equilibrium(&self, r: f64) -> Result<Equilibrium, StepError> {
        let eq = self
            .design
            .setpoint_equilibrium(r)
            .map_err(|source| StepError::Reference { r, source })?;
        if !(all_finite(&eq.x) && all_finite(&eq.u)) {
            return Err(StepError::Numerical(format!(
                "the equilibrium of the set-point r = {r:?} is not finite: x_r = {:?}, u_r = {:?}",
                eq.x.as_slice(),
                eq.u.as_slice()
            )));
        }
        Ok(eq)
    }

    /// The unsaturated LQR input `u_r - K (x - x_r)` at `x` for the equilibrium `eq` of
    /// the set-point `r`, or the error naming it when it is not finite.
    fn lqr_input(
        &self,
        x: &DVector<f64>,
        eq: &Equilibrium,
        r: f64,
    ) -> Result<DVector<f64>, StepError> {
        let u = self.design.lqr_input(x, eq);
        if all_finite(&u) {
            Ok(u)
        } else {
            Err(StepError::Numerical(format!(
                "the LQR input u_r - K (x_hat - x_r) is not finite at the predicted state \
                 x_hat = {:?} (set-point {r:?}): u = {:?}",
                x.as_slice(),
                u.as_slice()
            )))
        }
    }

    /// The error for a model whose next state `next` from the finite `x` under `u` is
    /// not finite; `what` says which step of the controller asked.
    fn model_not_finite(
        &self,
        x: &DVector<f64>,
        u: &DVector<f64>,
        next: &DVector<f64>,
        what: &str,
    ) -> StepError {
        let how = if self.design.spec.dynamics.is_some() {
            "one sample of its integrator gives"
        } else {
            "A x + B u overflows to"
        };
        StepError::Numerical(format!(
            "the model is not finite at x = {:?}, u = {:?} ({what}): {how} {:?}",
            x.as_slice(),
            u.as_slice(),
            next.as_slice()
        ))
    }

    /// For a spec with nonlinear dynamics, the start the function's SQP gets for sample
    /// `seq`: the rest of the plan in use (its inputs from `seq` on, the plan shifted),
    /// if it has any left. `None` for a linear spec, whose QP needs no start.
    fn initial_inputs(&self, seq: u64) -> Option<mpc_protocol::Rows> {
        self.design.spec.dynamics.as_ref()?;
        let plan = self.plan.as_ref()?;
        let m = self.dims.inputs;
        let j = usize::try_from(seq.checked_sub(plan.first_seq)?).ok()?;
        let rest = plan.inputs.get(j * m..).filter(|rest| !rest.is_empty())?;
        Some(mpc_protocol::Rows::from_row_major(rest.to_vec(), m))
    }

    fn requests(
        &self,
        seq: u64,
        x_req: &DVector<f64>,
        reference: &DVector<f64>,
        edge_horizon: u32,
    ) -> Vec<Outgoing> {
        let mut outgoing = Vec::new();
        let initial_inputs = self.initial_inputs(seq);
        let make = |horizons: Vec<u32>, tag: &str| SolveRequest {
            problem: self
                .spec_json
                .is_none()
                .then(|| self.config.problem_name.clone()),
            spec: self.spec_json.clone(),
            state: x_req.iter().copied().collect(),
            reference: if reference.iter().all(|&v| v == 0.0) {
                None
            } else {
                Some(reference.iter().copied().collect())
            },
            horizons,
            deadline_ms: Some(self.config.deadline_ms),
            request_id: Some(format!("{seq}-{tag}")),
            seq: Some(seq),
            fingerprint: Some(self.fingerprint.clone()),
            initial_inputs: initial_inputs.clone(),
        };
        if self.config.cloud {
            match self.config.fanout {
                Fanout::PerHorizon => {
                    outgoing.extend(self.config.horizons.iter().map(|&h| Outgoing {
                        node: Node::Cloud,
                        request: make(vec![h], &format!("c{h}")),
                    }));
                }
                Fanout::Batch => outgoing.push(Outgoing {
                    node: Node::Cloud,
                    request: make(self.config.horizons.clone(), "c"),
                }),
            }
        }
        if edge_horizon > 0 {
            outgoing.push(Outgoing {
                node: Node::Edge,
                request: make(vec![edge_horizon], &format!("e{edge_horizon}")),
            });
        }
        outgoing
    }

    /// The responses that arrived in time; decides `u_{k+1}` (selection, validation,
    /// gradual shift, local). Without a preceding [`Controller::begin_step`] it changes
    /// nothing (the responses are counted as stale).
    ///
    /// A decision that cannot be made with finite numbers (the transition mode's next
    /// state is not finite under the blended input; the LQR input of a restored pending
    /// sample is not finite) is not applied: the output keeps its last values, and the
    /// controller has failed ([`Controller::failure`]): every later
    /// [`Controller::begin_step`] is refused with [`StepError::Failed`] until
    /// [`Controller::restore_state`].
    pub fn finish_step(&mut self, arrived: Vec<Arrived>) -> &Output {
        self.stats.responses += arrived.len() as u64;
        self.discards.clear();
        let Some(pending) = self.pending.take() else {
            self.stats.stale_seq += arrived.len() as u64;
            return &self.output;
        };
        let best = self.select(&pending, arrived);
        match self.decide(&pending, best) {
            Ok(decision) => self.commit(&pending, decision),
            Err(failure) => self.failure = Some(failure),
        }
        &self.output
    }

    /// The input for the sample of `pending` from the selected plan `best`, the plan in
    /// use or the LQR, with every number finite (or the error naming the one that is not).
    fn decide(
        &self,
        pending: &Pending,
        best: Option<(Node, certify::CertifiedPlan)>,
    ) -> Result<Decision, StepError> {
        let m = self.dims.inputs;
        let lqr = || -> Result<DVector<f64>, StepError> {
            let u = self.lqr_input(&pending.x_pred, &pending.eq_local, pending.r_local)?;
            Ok(self.design.saturate(&u))
        };
        let in_use = self.plan.as_ref().and_then(|plan| {
            // Samples since the plan's first input; within the plan while j < horizon.
            let j = pending.seq.checked_sub(plan.first_seq)?;
            let j = usize::try_from(j).ok()?;
            (j < plan.horizon as usize && plan.inputs.len() >= (j + 1) * m).then_some((plan, j))
        });
        let decision = if let Some((node, plan)) = best {
            let horizon = plan.horizon();
            let u = self
                .design
                .saturate(&DVector::from_column_slice(plan.first_input()));
            Decision {
                u,
                mode: Mode::Assisted,
                horizon,
                beta: 0.0,
                plan: PlanUpdate::New(Plan {
                    horizon,
                    first_seq: pending.seq,
                    inputs: plan.into_inputs(),
                }),
                from_edge: node == Node::Edge,
                guarded: false,
            }
        } else if let Some((plan, j)) = in_use {
            let u_mpc = DVector::from_column_slice(&plan.inputs[j * m..(j + 1) * m]);
            let beta = self.config.gradual.beta(j);
            let blend = self
                .design
                .saturate(&(lqr()? * beta + self.design.saturate(&u_mpc) * (1.0 - beta)));
            let (u, guarded) = match guard::guard(&self.design, &pending.x_pred, &blend) {
                Guarded::Kept | Guarded::Impossible => (blend, false),
                Guarded::Moved(u) => (u, true),
                Guarded::NotFinite(next) => {
                    return Err(self.model_not_finite(
                        &pending.x_pred,
                        &blend,
                        &next,
                        "the next state of transition mode's blend of the LQR and the plan",
                    ));
                }
            };
            Decision {
                u,
                mode: Mode::Transition,
                horizon: plan.horizon,
                beta,
                plan: PlanUpdate::Keep,
                from_edge: false,
                guarded,
            }
        } else {
            Decision {
                u: lqr()?,
                mode: Mode::Local,
                horizon: 0,
                beta: 1.0,
                plan: PlanUpdate::Clear,
                from_edge: false,
                guarded: false,
            }
        };
        if all_finite(&decision.u) && decision.beta.is_finite() {
            Ok(decision)
        } else {
            // Not reached with the checks above (a certified plan is finite, the blend of
            // finite inputs is, the guard's input is checked); kept so that no NaN ever
            // reaches an actuator, and never silently.
            Err(StepError::Numerical(format!(
                "the {:?} mode's input u = {:?} (beta = {}) is not finite at the predicted state \
                 x_hat = {:?}",
                decision.mode,
                decision.u.as_slice(),
                decision.beta,
                pending.x_pred.as_slice()
            )))
        }
    }

    /// Applies a decision: the output, the plan and the counters.
    fn commit(&mut self, pending: &Pending, decision: Decision) {
        match decision.plan {
            PlanUpdate::New(plan) => self.plan = Some(plan),
            PlanUpdate::Keep => {}
            PlanUpdate::Clear => self.plan = None,
        }
        if decision.from_edge {
            self.stats.edge_used += 1;
        }
        if decision.guarded {
            self.stats.guarded += 1;
        }
        self.output.u.copy_from_slice(decision.u.as_slice());
        self.output.mode = decision.mode;
        self.output.horizon = decision.horizon;
        self.output.beta = decision.beta;
        match decision.mode {
            Mode::Local => self.stats.local += 1,
            Mode::Assisted => self.stats.assisted += 1,
            Mode::Transition => self.stats.transition += 1,
        }
        self.output.x_hat.copy_from_slice(pending.x_pred.as_slice());
    }

    /// Why the last [`Controller::finish_step`] could not decide an input, if it could
    /// not (a [`StepError::Numerical`]); `None` otherwise. The output kept its last values
    /// then, and every [`Controller::begin_step`] is refused with [`StepError::Failed`]
    /// until [`Controller::restore_state`] succeeds.
    #[must_use]
    pub fn failure(&self) -> Option<&StepError> {
        self.failure.as_ref()
    }

    /// Certifies every arrived result and returns the selected certified plan and the
    /// node it came from.
    fn select(
        &mut self,
        pending: &Pending,
        arrived: Vec<Arrived>,
    ) -> Option<(Node, certify::CertifiedPlan)> {
        let mut best: Option<(Node, certify::CertifiedPlan)> = None;
        let claim = Claim {
            x_req: &pending.x_req,
            x_ref: &pending.x_ref,
            terminal_rhs: &pending.terminal_rhs,
            terminal_limit: &pending.terminal_limit,
        };
        for Arrived { node, response } in arrived {
            if response.seq != Some(pending.seq) {
                self.stats.stale_seq += 1;
                continue;
            }
            let whole = response.results.len().max(1) as u64;
            if response.problem != self.config.problem_name {
                self.discard(
                    DiscardReason::Problem,
                    whole,
                    format!(
                        "{node:?} node answered for problem {:?}, this controller's is {:?}",
                        response.problem, self.config.problem_name
                    ),
                );
                continue;
            }
            if let Some(theirs) = &response.fingerprint {
                if *theirs != self.fingerprint {
                    self.discard(
                        DiscardReason::Fingerprint,
                        whole,
                        format!(
                            "{node:?} node answered for another spec of {:?}: its fingerprint \
                             is {theirs}, this controller's is {}",
                            response.problem, self.fingerprint
                        ),
                    );
                    continue;
                }
            }
            for result in response.results {
                let asked = match node {
                    Node::Cloud => {
                        self.config.cloud
                            && self.config.horizons.binary_search(&result.horizon).is_ok()
                    }
                    Node::Edge => {
                        pending.edge_horizon != 0 && result.horizon == pending.edge_horizon
                    }
                };
                if !asked {
                    self.discard(
                        DiscardReason::Horizon,
                        1,
                        format!(
                            "horizon {} was not asked of the {node:?} node",
                            result.horizon
                        ),
                    );
                    continue;
                }
                match result.status {
                    Status::Infeasible => self.stats.infeasible += 1,
                    Status::Skipped => self.stats.skipped += 1,
                    Status::Failed => self.stats.failed += 1,
                    Status::Optimal => {
                        let better = match (&best, self.config.selection) {
                            (None, _) => true,
                            (Some((_, p)), Selection::Shortest) => result.horizon < p.horizon(),
                            (Some((_, p)), Selection::Longest) => result.horizon > p.horizon(),
                        };
                        match certify::certify(
                            &self.design,
                            self.dims,
                            &claim,
                            result,
                            &mut self.scratch,
                        ) {
                            Ok(plan) => {
                                self.stats.valid += 1;
                                if better {
                                    best = Some((node, plan));
                                }
                            }
                            Err((reason, why)) => {
                                self.discard(reason, 1, format!("{node:?} node: {why}"));
                            }
                        }
                    }
                }
            }
        }
        best
    }

    fn discard(&mut self, reason: DiscardReason, count: u64, message: String) {
        self.stats.discarded.add(reason, count);
        self.discards.push(Discard { reason, message });
    }

    /// The output for the coming sample: always finite and within the input bounds.
    #[must_use]
    pub fn output(&self) -> &Output {
        &self.output
    }

    /// What the controller did and received so far.
    #[must_use]
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// What the last [`Controller::finish_step`] discarded, and why, in the order the
    /// results arrived (empty when it used or ignored everything for other reasons).
    #[must_use]
    pub fn step_discards(&self) -> &[Discard] {
        &self.discards
    }

    /// The fingerprint of the controller's spec, sent with every request
    /// ([`plant_model::ProblemSpec::fingerprint`]).
    #[must_use]
    pub fn fingerprint(&self) -> &str {
        &self.fingerprint
    }

    /// The controller's dynamic state (estimate, pending request, plan, output,
    /// counters) in a pointer-free byte format; the configuration is not included.
    #[must_use]
    pub fn save_state(&self) -> Vec<u8> {
        state::save(self)
    }

    /// Restores a state saved by [`Controller::save_state`] of a controller for a
    /// problem of the same dimensions.
    ///
    /// # Errors
    ///
    /// [`StateError`] for bytes that are not such a state (wrong tag or version,
    /// dimensions of another problem, truncated, trailing or non-finite data). The
    /// controller is unchanged then. A restored controller has not
    /// [failed](Controller::failure), whatever it had before.
    pub fn restore_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        state::restore(self, bytes)
    }
}

/// The set-point the function's MPC tracks for the set-point `r`: for a nonlinear
/// spec's robust design the nearest one of the safe range (beyond it the terminal set is
/// empty, so no plan could be certified, and every horizon would be infeasible), else
/// `r`. The one rule of a sample and of its saved state.
pub(super) fn cloud_setpoint(design: &Design, r: f64) -> f64 {
    match &design.robust {
        Some(robust) => r.clamp(robust.setpoint_range.0, robust.setpoint_range.1),
        None => r,
    }
}

/// `x` with entries outside their bounds by rounding snapped to the bound
/// ([`plant_model::tolerance::snap`]). A plan's predicted states meet the bounds only to
/// the solver's tolerance, so in assisted mode the next prediction can be outside by
/// 1e-11 or so; an MPC that checks `x_0` exactly would call that infeasible and break
/// recursive feasibility. A real violation (larger) is sent as is.
fn snap_to_bounds(design: &Design, x: &DVector<f64>) -> DVector<f64> {
    let spec = &design.spec;
    DVector::from_fn(x.len(), |i, _| {
        plant_model::tolerance::snap(x[i], spec.x_min[i], spec.x_max[i])
    })
}

/// `r` moved to within `limit` of `x1` (`limit = 0`: unchanged).
fn limit_setpoint(r: f64, x1: f64, limit: f64) -> f64 {
    if limit > 0.0 {
        r.clamp(x1 - limit, x1 + limit)
    } else {
        r
    }
}

/// Whether every entry of `v` is finite.
fn all_finite(v: &DVector<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}
