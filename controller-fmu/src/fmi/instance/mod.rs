//! The safe FMU instance behind the C ABI: lifecycle (call-state machine) and `do_step`
//! here, get/set in `access`, FMU states in `states`. Every `fmi2*` function of [`abi`](super::abi) is a thin shim over one
//! method here. The parameters and their translation into the controller's
//! configuration are in [`params`](super::params), the FMU states in
//! [`fmu_states`](super::fmu_states) and [`snapshot`](super::snapshot), the spec the FMU
//! is made for in [`resource`](super::resource).
//!
//! Errors are answered the FMI way: the method logs a message naming the function and
//! the problem, and returns [`Status::Error`]. Bad arguments (illegal call sequence,
//! unknown value reference, non-finite input, bad parameter value, a set-point without
//! equilibrium) are rejected without any change; a failure of the model itself
//! (initialization that cannot build the controller, a number of the controller that is
//! not finite in `fmi2DoStep`, an internal error) moves the instance to [`Phase::Error`],
//! from which only reading, `fmi2Reset`, restoring an FMU state and freeing are allowed.
//! The outputs keep their last values in both cases: never a non-finite one.

use std::sync::Arc;
use std::time::Duration;

use plant_model::{Design, catalog};

use super::calls::{Call, Phase};
use super::diagnostics::Diagnostics;
use super::fmu_states::StateStore;
use super::lifecycle::Lifecycle;
pub use super::lifecycle::{FmuType, InstantiateError, STEP_TOL, StatusKind};
use super::log::{Category, Logger, Status};
pub use super::params::MAX_DEADLINE_MS;
use super::params::Params;
use super::resource::FmuSpec;
use super::variables::RESOURCE_PROBLEM;
use super::variables::{Dims, Param, VariableTable};
use crate::core::{Controller, Mode, Output, Stats};
use crate::transport::{HttpConfig, HttpTransport, Transport};

mod access;
mod states;

/// The outputs of the FMU as the master reads them.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// `u[j]`.
    pub u: Vec<f64>,
    /// `mode`.
    pub mode: i32,
    /// `horizon`.
    pub horizon: i32,
    /// `beta`.
    pub beta: f64,
    /// `x_hat[i]`.
    pub x_hat: Vec<f64>,
}

/// Makes the transport of an instance from its endpoints (HTTP by default; tests and
/// other drivers may substitute their own).
pub type TransportFactory = Box<dyn Fn(&HttpConfig) -> Result<Box<dyn Transport>, String>>;

/// The controller and its transport, built at `fmi2ExitInitializationMode`.
struct Running {
    /// The parameters it was built from.
    params: Params,
    controller: Controller,
    transport: Option<Box<dyn Transport>>,
    deadline: Duration,
    dt_s: f64,
    /// What the controller discarded, told to the master without flooding it.
    diagnostics: Diagnostics,
}

/// One FMU instance.
pub struct Instance {
    /// Name, logger, phase and time.
    life: Lifecycle,
    /// The spec the FMU is made for (its variable table and GUID).
    fmu: FmuSpec,
    params: Params,
    y: Vec<f64>,
    r: f64,
    outputs: Outputs,
    run: Option<Running>,
    /// The last design built, by `problem` value: a reset or restored state with the
    /// same problem does not recompute the terminal set.
    design_cache: Option<(String, Arc<Design>)>,
    states: StateStore,
    transport_factory: TransportFactory,
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.life.name)
            .field("phase", &self.life.phase)
            .field("time_s", &self.life.time_s)
            .field("outputs", &self.outputs)
            .finish_non_exhaustive()
    }
}

fn start_outputs(table: &VariableTable) -> Outputs {
    let dims = table.dims();
    Outputs {
        u: vec![0.0; dims.inputs],
        mode: Mode::Local.as_i32(),
        horizon: 0,
        beta: 1.0,
        x_hat: vec![0.0; dims.states],
    }
}

fn default_transport_factory() -> TransportFactory {
    Box::new(|config: &HttpConfig| {
        HttpTransport::new(config.clone())
            .map(|t| Box::new(t) as Box<dyn Transport>)
            .map_err(|e| e.to_string())
    })
}

impl Instance {
    /// `fmi2Instantiate`: reads the spec from the FMU's resources folder
    /// (`fmuResourceLocation`), then as [`Instance::new`].
    ///
    /// # Errors
    ///
    /// [`InstantiateError`], also sent to `logger`.
    pub fn instantiate(
        name: &str,
        fmu_type: FmuType,
        guid: &str,
        resource_location: Option<&str>,
        logger: Logger,
    ) -> Result<Instance, InstantiateError> {
        match FmuSpec::from_resource_location(resource_location) {
            Ok(fmu) => Instance::new(name, fmu_type, guid, fmu, logger),
            Err(message) => {
                let e = InstantiateError::Resources(message);
                logger.log(Status::Error, Category::StatusError, &e.to_string());
                Err(e)
            }
        }
    }

    /// An instance of the FMU for `fmu`, after checking the arguments (logging why it
    /// refuses): `guid` must be [`FmuSpec::guid`].
    ///
    /// # Errors
    ///
    /// [`InstantiateError`], also sent to `logger`.
    pub fn new(
        name: &str,
        fmu_type: FmuType,
        guid: &str,
        fmu: FmuSpec,
        logger: Logger,
    ) -> Result<Instance, InstantiateError> {
        let logger = Lifecycle::check_instantiate(name, fmu_type, guid, fmu.guid(), logger)?;
        let table = fmu.table();
        let instance = Instance {
            life: Lifecycle::new(name, logger),
            params: Params::defaults(),
            y: vec![0.0; table.dims().outputs],
            r: 0.0,
            outputs: start_outputs(table),
            fmu,
            run: None,
            design_cache: None,
            states: StateStore::new(),
            transport_factory: default_transport_factory(),
        };
        instance
            .life
            .logger
            .log_with(Status::Ok, Category::Calls, || {
                format!("fmi2Instantiate: instance {name:?} created")
            });
        Ok(instance)
    }

    /// Replaces how the transport is made at initialization (default: HTTP).
    pub fn set_transport_factory(&mut self, factory: TransportFactory) {
        self.transport_factory = factory;
    }

    /// The instance name given at instantiation.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.life.name
    }

    /// Name, logger, phase and time.
    pub(crate) fn life(&self) -> &Lifecycle {
        &self.life
    }

    /// The same, to change.
    pub(crate) fn life_mut(&mut self) -> &mut Lifecycle {
        &mut self.life
    }

    /// The current call-state phase.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.life.phase
    }

    /// The variable table.
    #[must_use]
    pub fn table(&self) -> &VariableTable {
        self.fmu.table()
    }

    /// The spec the FMU is made for.
    #[must_use]
    pub fn fmu(&self) -> &FmuSpec {
        &self.fmu
    }

    /// The controller's counters, once initialized.
    #[must_use]
    pub fn stats(&self) -> Option<Stats> {
        self.run.as_ref().map(|r| *r.controller.stats())
    }

    /// `fmi2ExitInitializationMode`: resolves the problem, checks its dimensions, builds
    /// the controller and (with `cloud_url` or `edge_url`) its transport. A failure is
    /// logged and leaves the instance in the error state.
    pub fn exit_initialization_mode(&mut self) -> Status {
        let call = Call::ExitInitializationMode;
        if let Err(s) = self.life.enter(call, String::new) {
            return s;
        }
        let params = self.params.clone();
        match self.build(&params) {
            Ok(run) => {
                self.life.logger.log_with(Status::Ok, Category::Events, || {
                    format!(
                        "controller ready: problem {:?}, dt = {} s, cloud {:?}, edge {:?}, horizons {:?}, deadline {} ms",
                        params.str(Param::Problem),
                        run.dt_s,
                        params.str(Param::CloudUrl),
                        params.str(Param::EdgeUrl),
                        params.str(Param::Horizons),
                        params.real(Param::DeadlineMs)
                    )
                });
                self.outputs = outputs_of(run.controller.output());
                self.run = Some(run);
                self.life.time_s = self.life.start_time_s;
                self.life.phase = Phase::StepComplete;
                Status::Ok
            }
            Err(message) => self.life.fail(call, &message),
        }
    }

    /// The design of `problem` (cached), and whether its spec goes inline with the
    /// requests: the FMU's own spec and spec files do, catalog problems are named.
    fn design_for(&mut self, problem: &str) -> Result<(Arc<Design>, bool), String> {
        let inline = !catalog::NAMES.contains(&problem);
        if let Some((cached, design)) = &self.design_cache {
            if cached == problem {
                return Ok((Arc::clone(design), inline));
            }
        }
        let spec = if problem == RESOURCE_PROBLEM {
            self.fmu.spec().as_ref().clone()
        } else {
            catalog::resolve(problem).map_err(|e| format!("problem {problem:?}: {e}"))?
        };
        let dims = self.table().dims();
        let got = Dims {
            states: spec.states(),
            inputs: spec.inputs(),
            outputs: spec.outputs(),
        };
        if got != dims {
            return Err(format!(
                "problem {problem:?} has {got}, but this FMU's modelDescription.xml declares \
                 {dims} (those of {:?}, the spec it was made for); use a problem of these \
                 dimensions or package an FMU for it with `fmu-package --problem`",
                self.fmu.spec().name
            ));
        }
        let design = Arc::new(Design::new(spec).map_err(|e| format!("problem {problem:?}: {e}"))?);
        self.design_cache = Some((problem.to_owned(), Arc::clone(&design)));
        Ok((design, inline))
    }

    fn build(&mut self, params: &Params) -> Result<Running, String> {
        let (design, inline) = self.design_for(params.str(Param::Problem))?;
        let dt_s = design.spec.dt_s;
        let config = params.config(&design.spec.name, inline)?;
        let controller = Controller::new(design, config).map_err(|e| e.to_string())?;
        let endpoints = params.endpoints();
        let transport = if endpoints.cloud_url.is_some() || endpoints.edge_url.is_some() {
            Some((self.transport_factory)(&endpoints)?)
        } else {
            None
        };
        Ok(Running {
            params: params.clone(),
            controller,
            transport,
            deadline: params.deadline(),
            dt_s,
            diagnostics: Diagnostics::default(),
        })
    }

    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Status {
        if let Err(s) = self.life.enter(Call::Terminate, String::new) {
            return s;
        }
        if let Some(stats) = self.stats() {
            self.life.logger.log_with(Status::Ok, Category::Events, || {
                format!(
                    "terminated at t = {} s; controller statistics: {stats:?}",
                    self.life.time_s
                )
            });
        }
        self.life.phase = Phase::Terminated;
        Status::Ok
    }

    /// `fmi2Reset`: back to the state after instantiation, parameters at their start
    /// values. FMU states taken before stay valid.
    pub fn reset(&mut self) -> Status {
        if let Err(s) = self.life.enter(Call::Reset, String::new) {
            return s;
        }
        self.life.reset();
        self.params = Params::defaults();
        self.y = vec![0.0; self.table().dims().outputs];
        self.r = 0.0;
        self.outputs = start_outputs(self.fmu.table());
        self.run = None;
        Status::Ok
    }

    /// `fmi2DoStep(t, h)`: reads `y(t)` and `r(t)`, sends the requests for `t + h`,
    /// waits at most `deadline_ms` of wall time for the answers and sets the outputs for
    /// `t + h`. `h` must be the problem's sample period and `t` the end of the previous
    /// step. No answer, a late one or a bad one only means local or transition mode.
    /// A number of the controller that is not finite (the state estimate, the model's
    /// prediction, the LQR input, the transition mode's next state: see
    /// [`StepError::Numerical`](crate::core::StepError::Numerical)) is the error state,
    /// with a message naming it; the outputs keep their last values.
    pub fn do_step(&mut self, t: f64, h: f64, no_set_prior: bool) -> Status {
        let call = Call::DoStep;
        if let Err(s) = self.life.enter(call, || {
            format!("currentCommunicationPoint={t}, communicationStepSize={h}, noSetFMUStatePriorToCurrentPoint={no_set_prior}")
        }) {
            return s;
        }
        let Some(run) = self.run.as_ref() else {
            return self.life.fail(call, "no controller although initialized");
        };
        if let Err(s) = self.life.check_step(t, h, run.dt_s) {
            return s;
        }
        let Some(run) = self.run.as_mut() else {
            return Status::Error;
        };
        let outgoing = match run.controller.begin_step(&self.y, self.r) {
            Ok(outgoing) => outgoing,
            Err(e) => {
                let message = format!("{e}; the outputs keep their last values");
                // A number the controller computed is not finite: the model failed, as
                // the plant FMU's non-finite state does. A refused input changes nothing.
                return if e.is_failure() {
                    self.life.fail(call, &message)
                } else {
                    self.life.reject(call, &message)
                };
            }
        };
        let arrived = match run.transport.as_mut() {
            Some(transport) if !outgoing.is_empty() => transport.exchange(outgoing, run.deadline),
            _ => Vec::new(),
        };
        let outputs = outputs_of(run.controller.finish_step(arrived));
        if let Some(failure) = run.controller.failure() {
            let message = format!("{failure}; the outputs keep their last values");
            return self.life.fail(call, &message);
        }
        if !(outputs
            .u
            .iter()
            .chain(&outputs.x_hat)
            .all(|x| x.is_finite())
            && outputs.beta.is_finite())
        {
            // The core guarantees finite outputs; never pass a NaN on regardless.
            let message = format!("the controller produced a non-finite output {outputs:?}");
            return self.life.fail(call, &message);
        }
        let old_mode = self.outputs.mode;
        self.outputs = outputs;
        self.life.time_s = t + h;
        self.report_step(old_mode);
        Status::Ok
    }

    /// After a successful `do_step`: what the controller and the transport did in it,
    /// through the logger. Discarded plans and failed requests are warnings
    /// ([`Diagnostics`]: the first of each kind, then a summary now and then); mode
    /// changes are events (sent only when debug logging is on). The place for every
    /// per-step controller diagnostic.
    fn report_step(&mut self, old_mode: i32) {
        if let Some(run) = self.run.as_mut() {
            let (failed, last_error) = run
                .transport
                .as_ref()
                .map_or((0, None), |tr| (tr.failed_requests(), tr.last_error()));
            for message in run.diagnostics.after_step(
                self.life.time_s,
                run.controller.stats(),
                run.controller.step_discards(),
                failed,
                last_error,
            ) {
                self.life
                    .logger
                    .log(Status::Warning, Category::StatusWarning, &message);
            }
        }
        let (mode, horizon, time_s) = (self.outputs.mode, self.outputs.horizon, self.life.time_s);
        if mode != old_mode {
            self.life.logger.log_with(Status::Ok, Category::Events, || {
                format!("t = {time_s} s: mode {old_mode} -> {mode} (horizon {horizon})")
            });
        }
    }
}

fn outputs_of(out: &Output) -> Outputs {
    Outputs {
        u: out.u.clone(),
        mode: out.mode.as_i32(),
        horizon: i32::try_from(out.horizon).unwrap_or(i32::MAX),
        beta: out.beta,
        x_hat: out.x_hat.clone(),
    }
}
