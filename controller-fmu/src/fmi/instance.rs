//! The safe FMU instance behind the C ABI: lifecycle (call-state machine), get/set and
//! `do_step`. Every `fmi2*` function of [`abi`](super::abi) is a thin shim over one
//! method here. The parameters and their translation into the controller's
//! configuration are in [`params`](super::params), the FMU states in
//! [`fmu_states`](super::fmu_states) and [`snapshot`](super::snapshot), the spec the FMU
//! is made for in [`resource`](super::resource).
//!
//! Errors are answered the FMI way: the method logs a message naming the function and
//! the problem, and returns [`Status::Error`]. Bad arguments (illegal call sequence,
//! unknown value reference, non-finite input, bad parameter value) are rejected without
//! any change; a failure of the model itself (initialization that cannot build the
//! controller, an internal error) moves the instance to [`Phase::Error`], from which
//! only reading, `fmi2Reset`, restoring an FMU state and freeing are allowed.

use std::ffi::CStr;
use std::sync::Arc;
use std::time::Duration;

use plant_model::{Design, catalog};

use super::calls::{Call, Phase};
use super::diagnostics::Diagnostics;
use super::fmu_states::StateStore;
use super::log::{Category, Logger, Status};
pub use super::params::MAX_DEADLINE_MS;
use super::params::Params;
use super::resource::FmuSpec;
use super::snapshot::Snapshot;
use super::variables::RESOURCE_PROBLEM;
use super::variables::{Dims, Param, Var, VarType, VariableTable};
use crate::core::{Controller, Mode, Output, Stats};
use crate::transport::{HttpConfig, HttpTransport, Transport};

/// Relative tolerance on `h = dt` and on the continuity of communication points.
pub const STEP_TOL: f64 = 1e-6;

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

/// The `fmuType` argument of `fmi2Instantiate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmuType {
    /// `fmi2ModelExchange` (not provided by this FMU).
    ModelExchange,
    /// `fmi2CoSimulation`.
    CoSimulation,
}

/// The `fmi2StatusKind` argument of `fmi2Get*Status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusKind {
    /// `fmi2DoStepStatus`.
    DoStepStatus,
    /// `fmi2PendingStatus`.
    PendingStatus,
    /// `fmi2LastSuccessfulTime`.
    LastSuccessfulTime,
    /// `fmi2Terminated`.
    Terminated,
}

impl StatusKind {
    /// The kind of an `fmi2StatusKind` integer.
    #[must_use]
    pub fn from_code(code: i32) -> Option<StatusKind> {
        match code {
            0 => Some(StatusKind::DoStepStatus),
            1 => Some(StatusKind::PendingStatus),
            2 => Some(StatusKind::LastSuccessfulTime),
            3 => Some(StatusKind::Terminated),
            _ => None,
        }
    }
}

/// Why `fmi2Instantiate` returns NULL.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstantiateError {
    /// `instanceName` is empty.
    #[error("fmi2Instantiate: instanceName must not be empty")]
    EmptyName,
    /// Model Exchange was asked for.
    #[error(
        "fmi2Instantiate: fmuType is fmi2ModelExchange; this FMU implements Co-Simulation only"
    )]
    ModelExchange,
    /// The GUID is not that of this binary and resource spec.
    #[error(
        "fmi2Instantiate: fmuGUID {got:?} does not match {want:?}, the GUID of this binary and the spec in the FMU's resources (modelDescription.xml, binary and resources are from different FMUs or builds)"
    )]
    Guid {
        /// The GUID given.
        got: String,
        /// The GUID of this build and spec.
        want: String,
    },
    /// The spec in the FMU's resources is missing or malformed.
    #[error("fmi2Instantiate: {0}")]
    Resources(String),
}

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
    name: String,
    /// The spec the FMU is made for (its variable table and GUID).
    fmu: FmuSpec,
    logger: Logger,
    phase: Phase,
    params: Params,
    start_time_s: f64,
    time_s: f64,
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
            .field("name", &self.name)
            .field("phase", &self.phase)
            .field("time_s", &self.time_s)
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
        let want = fmu.guid().to_owned();
        let check = if name.is_empty() {
            Err(InstantiateError::EmptyName)
        } else if fmu_type == FmuType::ModelExchange {
            Err(InstantiateError::ModelExchange)
        } else if guid != want {
            Err(InstantiateError::Guid {
                got: guid.to_owned(),
                want,
            })
        } else {
            Ok(())
        };
        if let Err(e) = check {
            logger.log(Status::Error, Category::StatusError, &e.to_string());
            return Err(e);
        }
        let table = fmu.table();
        let instance = Instance {
            name: name.to_owned(),
            logger,
            phase: Phase::Instantiated,
            params: Params::defaults(),
            start_time_s: 0.0,
            time_s: 0.0,
            y: vec![0.0; table.dims().outputs],
            r: 0.0,
            outputs: start_outputs(table),
            fmu,
            run: None,
            design_cache: None,
            states: StateStore::new(),
            transport_factory: default_transport_factory(),
        };
        instance.logger.log_with(Status::Ok, Category::Calls, || {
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
        &self.name
    }

    /// The current call-state phase.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.phase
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

    /// Logs `message` as an error of `call` and returns [`Status::Error`]; nothing
    /// changes. The ABI uses it for NULL arguments.
    pub fn reject(&self, call: Call, message: &str) -> Status {
        self.logger.log(
            Status::Error,
            Category::StatusError,
            &format!("{call}: {message}"),
        );
        Status::Error
    }

    /// Logs `message` as an error of `call` and moves the instance to the error state.
    fn fail(&mut self, call: Call, message: &str) -> Status {
        self.phase = Phase::Error;
        self.reject(
            call,
            &format!("{message}; the instance is now in the error state (fmi2Reset or fmi2SetFMUstate to go on)"),
        )
    }

    /// A panic caught at the ABI: logged, and the instance goes to the error state.
    pub fn on_panic(&mut self, call: Call, message: &str) {
        self.fail(call, &format!("internal error (panic: {message})"));
    }

    /// Logs the call when `logCalls` is on and checks the call-state machine.
    fn enter(&self, call: Call, args: impl FnOnce() -> String) -> Result<(), Status> {
        self.logger.log_with(Status::Ok, Category::Calls, || {
            format!("{call}({})", args())
        });
        if call.allowed_in(self.phase) {
            return Ok(());
        }
        let allowed: Vec<String> = call
            .allowed_phases()
            .iter()
            .map(ToString::to_string)
            .collect();
        let allowed = if allowed.is_empty() {
            "never in this FMU".to_owned()
        } else {
            format!("allowed in: {}", allowed.join(", "))
        };
        Err(self.reject(
            call,
            &format!(
                "illegal call sequence (the instance is in {}; {allowed})",
                self.phase
            ),
        ))
    }

    /// The functions this FMU does not provide: logged, `fmi2Error`, no change.
    pub fn unsupported(&self, call: Call) -> Status {
        let why = match call {
            Call::GetDirectionalDerivative => "providesDirectionalDerivative is false",
            Call::SetRealInputDerivatives => "canInterpolateInputs is false",
            Call::GetRealOutputDerivatives => "maxOutputDerivativeOrder is 0",
            _ => "this FMU implements FMI 2.0 Co-Simulation only, not Model Exchange",
        };
        self.reject(call, &format!("not supported: {why}"))
    }

    /// `fmi2SetDebugLogging`: no categories means all of them.
    pub fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Status {
        let call = Call::SetDebugLogging;
        if let Err(s) = self.enter(call, || {
            format!("loggingOn={on}, categories={categories:?}")
        }) {
            return s;
        }
        let mut parsed = Vec::with_capacity(categories.len());
        for name in categories {
            match Category::from_name(name) {
                Some(c) => parsed.push(c),
                None => {
                    let known: Vec<&str> = Category::ALL.iter().map(|c| c.name()).collect();
                    return self.reject(
                        call,
                        &format!(
                            "unknown log category {name:?} (known: {})",
                            known.join(", ")
                        ),
                    );
                }
            }
        }
        if parsed.is_empty() {
            self.logger.set_all(on);
        }
        for c in parsed {
            self.logger.set(c, on);
        }
        Status::Ok
    }

    /// `fmi2SetupExperiment`: the tolerance is not used (the controller is discrete).
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time_s: f64,
        stop_time_s: Option<f64>,
    ) -> Status {
        let call = Call::SetupExperiment;
        if let Err(s) = self.enter(call, || {
            format!("tolerance={tolerance:?}, startTime={start_time_s}, stopTime={stop_time_s:?}")
        }) {
            return s;
        }
        if !start_time_s.is_finite() {
            return self.reject(call, &format!("startTime = {start_time_s} is not finite"));
        }
        if let Some(stop) = stop_time_s {
            if !(stop.is_finite() && stop >= start_time_s) {
                return self.reject(
                    call,
                    &format!(
                        "stopTime = {stop} is not a finite time >= startTime = {start_time_s}"
                    ),
                );
            }
        }
        self.start_time_s = start_time_s;
        self.time_s = start_time_s;
        Status::Ok
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization_mode(&mut self) -> Status {
        if let Err(s) = self.enter(Call::EnterInitializationMode, String::new) {
            return s;
        }
        self.phase = Phase::InitializationMode;
        Status::Ok
    }

    /// `fmi2ExitInitializationMode`: resolves the problem, checks its dimensions, builds
    /// the controller and (with `cloud_url` or `edge_url`) its transport. A failure is
    /// logged and leaves the instance in the error state.
    pub fn exit_initialization_mode(&mut self) -> Status {
        let call = Call::ExitInitializationMode;
        if let Err(s) = self.enter(call, String::new) {
            return s;
        }
        let params = self.params.clone();
        match self.build(&params) {
            Ok(run) => {
                self.logger.log_with(Status::Ok, Category::Events, || {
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
                self.time_s = self.start_time_s;
                self.phase = Phase::StepComplete;
                Status::Ok
            }
            Err(message) => self.fail(call, &message),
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
        if let Err(s) = self.enter(Call::Terminate, String::new) {
            return s;
        }
        if let Some(stats) = self.stats() {
            self.logger.log_with(Status::Ok, Category::Events, || {
                format!(
                    "terminated at t = {} s; controller statistics: {stats:?}",
                    self.time_s
                )
            });
        }
        self.phase = Phase::Terminated;
        Status::Ok
    }

    /// `fmi2Reset`: back to the state after instantiation, parameters at their start
    /// values. FMU states taken before stay valid.
    pub fn reset(&mut self) -> Status {
        if let Err(s) = self.enter(Call::Reset, String::new) {
            return s;
        }
        self.phase = Phase::Instantiated;
        self.params = Params::defaults();
        self.start_time_s = 0.0;
        self.time_s = 0.0;
        self.y = vec![0.0; self.table().dims().outputs];
        self.r = 0.0;
        self.outputs = start_outputs(self.fmu.table());
        self.run = None;
        Status::Ok
    }

    fn lookup(&self, call: Call, vr: u32, ty: VarType) -> Result<Var, Status> {
        match self.table().get(vr) {
            Some(v) if v.ty == ty => Ok(v.var),
            Some(v) => Err(self.reject(
                call,
                &format!(
                    "value reference {vr} is {:?}, a {} variable, not {}",
                    v.name,
                    v.ty.as_str(),
                    ty.as_str()
                ),
            )),
            None => Err(self.reject(
                call,
                &format!(
                    "unknown value reference {vr} (this FMU has {} variables, 0..={})",
                    self.table().variables().len(),
                    self.table().variables().len().saturating_sub(1)
                ),
            )),
        }
    }

    fn real_of(&self, var: Var) -> f64 {
        match var {
            Var::Param(p) => self.params.real(p),
            Var::Y(i) => self.y[i],
            Var::R => self.r,
            Var::U(j) => self.outputs.u[j],
            Var::Beta => self.outputs.beta,
            Var::XHat(i) => self.outputs.x_hat[i],
            // Not Real: `lookup` checked the type.
            Var::Mode | Var::Horizon => f64::NAN,
        }
    }

    /// `fmi2GetReal`. `values` has one slot per value reference.
    pub fn get_real(&self, vrs: &[u32], values: &mut [f64]) -> Status {
        let call = Call::GetReal;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        for (vr, value) in vrs.iter().zip(values.iter_mut()) {
            match self.lookup(call, *vr, VarType::Real) {
                Ok(var) => *value = self.real_of(var),
                Err(s) => return s,
            }
        }
        Status::Ok
    }

    /// `fmi2GetInteger`.
    pub fn get_integer(&self, vrs: &[u32], values: &mut [i32]) -> Status {
        let call = Call::GetInteger;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        for (vr, value) in vrs.iter().zip(values.iter_mut()) {
            match self.lookup(call, *vr, VarType::Integer) {
                Ok(Var::Mode) => *value = self.outputs.mode,
                Ok(Var::Horizon) => *value = self.outputs.horizon,
                Ok(_) => return self.reject(call, &format!("value reference {vr} has no integer")),
                Err(s) => return s,
            }
        }
        Status::Ok
    }

    /// `fmi2GetBoolean`: this FMU has no Boolean variables, so any value reference is
    /// an error.
    pub fn get_boolean(&self, vrs: &[u32], _values: &mut [bool]) -> Status {
        let call = Call::GetBoolean;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        match vrs.first() {
            None => Status::Ok,
            Some(&vr) => self.no_boolean(call, vr),
        }
    }

    fn no_boolean(&self, call: Call, vr: u32) -> Status {
        match self.table().get(vr) {
            Some(v) => self.reject(
                call,
                &format!(
                    "value reference {vr} is {:?}, a {} variable; this FMU has no Boolean variables",
                    v.name,
                    v.ty.as_str()
                ),
            ),
            None => self.reject(call, &format!("unknown value reference {vr}")),
        }
    }

    /// `fmi2GetString`: the strings stay valid until the parameter is set again, the
    /// instance is reset or freed.
    pub fn get_string<'a>(&'a self, vrs: &[u32], values: &mut Vec<&'a CStr>) -> Status {
        let call = Call::GetString;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        values.clear();
        for vr in vrs {
            match self.lookup(call, *vr, VarType::String) {
                Ok(Var::Param(p)) => values.push(self.params.c_str(p)),
                Ok(_) => return self.reject(call, &format!("value reference {vr} has no string")),
                Err(s) => return s,
            }
        }
        Status::Ok
    }

    /// Whether `var` may be set now; the message says why not.
    fn settable(&self, var: Var, name: &str) -> Result<(), String> {
        match var {
            Var::Param(_) => {
                if matches!(self.phase, Phase::Instantiated | Phase::InitializationMode) {
                    Ok(())
                } else {
                    Err(format!(
                        "{name} is a fixed parameter; it can only be set before fmi2ExitInitializationMode"
                    ))
                }
            }
            Var::Y(_) | Var::R => Ok(()),
            Var::U(_) | Var::Mode | Var::Horizon | Var::Beta | Var::XHat(_) => {
                Err(format!("{name} is an output and cannot be set"))
            }
        }
    }

    fn checked_var(&self, call: Call, vr: u32, ty: VarType) -> Result<(Var, String), Status> {
        let var = self.lookup(call, vr, ty)?;
        let name = self
            .table()
            .get(vr)
            .map(|v| v.name.clone())
            .unwrap_or_default();
        self.settable(var, &name)
            .map_err(|m| self.reject(call, &m))?;
        Ok((var, name))
    }

    /// `fmi2SetReal`: all values are checked before any is stored, so a rejected call
    /// changes nothing. Inputs must be finite; `deadline_ms` in `[0, 600000]`,
    /// `setpoint_limit` finite and `>= 0`.
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Status {
        let call = Call::SetReal;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}, value={values:?}")) {
            return s;
        }
        // Parameters go to a copy that replaces them only when every value passed.
        let mut params = self.params.clone();
        let mut checked = Vec::with_capacity(vrs.len());
        for (&vr, &x) in vrs.iter().zip(values) {
            let (var, name) = match self.checked_var(call, vr, VarType::Real) {
                Ok(v) => v,
                Err(s) => return s,
            };
            let problem = match var {
                Var::Y(_) | Var::R if !x.is_finite() => Some(format!(
                    "{name} = {x} is not a finite number; the inputs and outputs keep their last values"
                )),
                Var::Param(p) => params.set_real(p, x).err(),
                _ => None,
            };
            if let Some(message) = problem {
                return self.reject(call, &message);
            }
            checked.push((var, x));
        }
        self.params = params;
        for (var, x) in checked {
            match var {
                Var::Param(_) => {}
                Var::Y(i) => self.y[i] = x,
                Var::R => self.r = x,
                // `settable` refused outputs.
                Var::U(_) | Var::Mode | Var::Horizon | Var::Beta | Var::XHat(_) => {}
            }
        }
        Status::Ok
    }

    /// `fmi2SetInteger`: this FMU has no Integer inputs or parameters.
    pub fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> Status {
        let call = Call::SetInteger;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}, value={values:?}")) {
            return s;
        }
        for &vr in vrs {
            if let Err(s) = self.checked_var(call, vr, VarType::Integer) {
                return s;
            }
        }
        Status::Ok
    }

    /// `fmi2SetBoolean`: this FMU has no Boolean variables.
    pub fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> Status {
        let call = Call::SetBoolean;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}, value={values:?}")) {
            return s;
        }
        match vrs.first() {
            None => Status::Ok,
            Some(&vr) => self.no_boolean(call, vr),
        }
    }

    /// `fmi2SetString`: checked like [`Instance::set_real`]; `horizons`, `selection` and
    /// `fanout` must parse, URLs must be empty or `http(s)://`, `problem` non-empty.
    pub fn set_string(&mut self, vrs: &[u32], values: &[&CStr]) -> Status {
        let call = Call::SetString;
        if let Err(s) = self.enter(call, || format!("vr={vrs:?}, value={values:?}")) {
            return s;
        }
        // Checked and stored into a copy that replaces the parameters only when every
        // value passed.
        let mut params = self.params.clone();
        for (&vr, value) in vrs.iter().zip(values) {
            let (var, name) = match self.checked_var(call, vr, VarType::String) {
                Ok(v) => v,
                Err(s) => return s,
            };
            let Var::Param(p) = var else {
                return self.reject(call, &format!("{name} is not a String parameter"));
            };
            let Ok(text) = value.to_str() else {
                return self.reject(call, &format!("{name}: the value is not valid UTF-8"));
            };
            if let Err(message) = params.set_str(p, text) {
                return self.reject(call, &message);
            }
        }
        self.params = params;
        Status::Ok
    }

    /// `fmi2DoStep(t, h)`: reads `y(t)` and `r(t)`, sends the requests for `t + h`,
    /// waits at most `deadline_ms` of wall time for the answers and sets the outputs for
    /// `t + h`. `h` must be the problem's sample period and `t` the end of the previous
    /// step. No answer, a late one or a bad one only means local or transition mode.
    pub fn do_step(&mut self, t: f64, h: f64, no_set_prior: bool) -> Status {
        let call = Call::DoStep;
        if let Err(s) = self.enter(call, || {
            format!("currentCommunicationPoint={t}, communicationStepSize={h}, noSetFMUStatePriorToCurrentPoint={no_set_prior}")
        }) {
            return s;
        }
        let Some(run) = self.run.as_ref() else {
            return self.fail(call, "no controller although initialized");
        };
        let dt = run.dt_s;
        if !(h.is_finite() && (h - dt).abs() <= STEP_TOL * dt) {
            return self.reject(
                call,
                &format!(
                    "communicationStepSize = {h} s must equal the problem's sample period dt = {dt} s \
                     (canHandleVariableCommunicationStepSize is false)"
                ),
            );
        }
        if !(t.is_finite() && (t - self.time_s).abs() <= STEP_TOL * dt) {
            return self.reject(
                call,
                &format!(
                    "currentCommunicationPoint = {t} s is not the end of the last step, {} s",
                    self.time_s
                ),
            );
        }
        let Some(run) = self.run.as_mut() else {
            return Status::Error;
        };
        let outgoing = match run.controller.begin_step(&self.y, self.r) {
            Ok(outgoing) => outgoing,
            Err(e) => {
                let message = format!("{e}; the outputs keep their last values");
                return self.reject(call, &message);
            }
        };
        let arrived = match run.transport.as_mut() {
            Some(transport) if !outgoing.is_empty() => transport.exchange(outgoing, run.deadline),
            _ => Vec::new(),
        };
        let outputs = outputs_of(run.controller.finish_step(arrived));
        if !(outputs
            .u
            .iter()
            .chain(&outputs.x_hat)
            .all(|x| x.is_finite())
            && outputs.beta.is_finite())
        {
            // The core guarantees finite outputs; never pass a NaN on regardless.
            let message = format!("the controller produced a non-finite output {outputs:?}");
            return self.fail(call, &message);
        }
        let old_mode = self.outputs.mode;
        self.outputs = outputs;
        self.time_s = t + h;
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
                self.time_s,
                run.controller.stats(),
                run.controller.step_discards(),
                failed,
                last_error,
            ) {
                self.logger
                    .log(Status::Warning, Category::StatusWarning, &message);
            }
        }
        let (mode, horizon, time_s) = (self.outputs.mode, self.outputs.horizon, self.time_s);
        if mode != old_mode {
            self.logger.log_with(Status::Ok, Category::Events, || {
                format!("t = {time_s} s: mode {old_mode} -> {mode} (horizon {horizon})")
            });
        }
    }

    /// `fmi2CancelStep`: never legal, as no step is ever in progress.
    pub fn cancel_step(&self) -> Status {
        let call = Call::CancelStep;
        match self.enter(call, String::new) {
            Err(s) => s,
            Ok(()) => Status::Error,
        }
    }

    fn status_unavailable(&self, call: Call, kind: StatusKind) -> Status {
        self.logger.log(
            Status::Discard,
            Category::StatusWarning,
            &format!("{call}: {kind:?} is not available (fmi2DoStep never returns fmi2Pending)"),
        );
        Status::Discard
    }

    fn status_kind(&self, call: Call, code: i32) -> Result<StatusKind, Status> {
        self.enter(call, || format!("s={code}"))?;
        StatusKind::from_code(code)
            .ok_or_else(|| self.reject(call, &format!("unknown fmi2StatusKind {code}")))
    }

    /// `fmi2GetStatus`: no status kind applies (steps are never pending).
    pub fn get_status(&self, kind: i32) -> Status {
        let call = Call::GetStatus;
        match self.status_kind(call, kind) {
            Ok(kind) => self.status_unavailable(call, kind),
            Err(s) => s,
        }
    }

    /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`: the end of the last successful step.
    pub fn get_real_status(&self, kind: i32, value: &mut f64) -> Status {
        let call = Call::GetRealStatus;
        match self.status_kind(call, kind) {
            Ok(StatusKind::LastSuccessfulTime) => {
                *value = self.time_s;
                Status::Ok
            }
            Ok(kind) => self.status_unavailable(call, kind),
            Err(s) => s,
        }
    }

    /// `fmi2GetIntegerStatus`: no integer status exists.
    pub fn get_integer_status(&self, kind: i32) -> Status {
        let call = Call::GetIntegerStatus;
        match self.status_kind(call, kind) {
            Ok(kind) => self.status_unavailable(call, kind),
            Err(s) => s,
        }
    }

    /// `fmi2GetBooleanStatus(fmi2Terminated)`: false, the FMU never asks to stop.
    pub fn get_boolean_status(&self, kind: i32, value: &mut bool) -> Status {
        let call = Call::GetBooleanStatus;
        match self.status_kind(call, kind) {
            Ok(StatusKind::Terminated) => {
                *value = false;
                Status::Ok
            }
            Ok(kind) => self.status_unavailable(call, kind),
            Err(s) => s,
        }
    }

    /// `fmi2GetStringStatus`: no string status exists.
    pub fn get_string_status(&self, kind: i32) -> Status {
        let call = Call::GetStringStatus;
        match self.status_kind(call, kind) {
            Ok(kind) => self.status_unavailable(call, kind),
            Err(s) => s,
        }
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot {
            phase: self.phase,
            start_time_s: self.start_time_s,
            time_s: self.time_s,
            y: self.y.clone(),
            r: self.r,
            params: self.params.clone(),
            core: self.run.as_ref().map(|r| r.controller.save_state()),
        }
    }

    /// `fmi2GetFMUstate`: a new state id, or `reuse` overwritten in place.
    ///
    /// # Errors
    ///
    /// The status to return (logged) for an illegal call or an unknown `reuse`.
    pub fn get_fmu_state(&mut self, reuse: Option<u64>) -> Result<u64, Status> {
        let call = Call::GetFMUstate;
        self.enter(call, || format!("FMUstate={reuse:?}"))?;
        let bytes = self.snapshot().to_bytes();
        self.states
            .put(bytes, reuse)
            .map_err(|m| self.reject(call, &m))
    }

    fn state_bytes(&self, call: Call, id: u64) -> Result<&[u8], Status> {
        self.states.get(id).map_err(|m| self.reject(call, &m))
    }

    /// `fmi2SetFMUstate`: restores everything, rebuilding the controller when the
    /// state was taken with other parameters (or before this instance initialized).
    pub fn set_fmu_state(&mut self, id: u64) -> Status {
        let call = Call::SetFMUstate;
        if let Err(s) = self.enter(call, || format!("FMUstate={id:#x}")) {
            return s;
        }
        let snapshot = match self.state_bytes(call, id).map(Snapshot::from_bytes) {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => return self.reject(call, &e.to_string()),
            Err(s) => return s,
        };
        match self.restore(snapshot) {
            Ok(()) => Status::Ok,
            Err(message) => self.reject(call, &message),
        }
    }

    fn restore(&mut self, s: Snapshot) -> Result<(), String> {
        let dims = self.table().dims();
        if s.y.len() != dims.outputs {
            return Err(format!("the state is not for an FMU with {dims}"));
        }
        let consistent = match s.phase {
            Phase::Instantiated | Phase::InitializationMode => s.core.is_none(),
            Phase::StepComplete | Phase::Terminated => s.core.is_some(),
            // An error before or after initialization.
            Phase::Error => true,
        };
        if !consistent {
            return Err(format!(
                "the state's phase ({}) and controller do not match",
                s.phase
            ));
        }
        let run = match &s.core {
            None => None,
            Some(core) => {
                // Keep the running controller (and its connections) when the parameters
                // are the same; it is put back if the restore fails.
                let reuse = self.run.as_ref().is_some_and(|r| r.params == s.params);
                let mut run = match self.run.take() {
                    Some(run) if reuse => run,
                    other => {
                        self.run = other;
                        self.build(&s.params)?
                    }
                };
                let mut controller = run.controller.clone();
                if let Err(e) = controller.restore_state(core) {
                    if reuse {
                        self.run = Some(run);
                    }
                    return Err(format!("controller state: {e}"));
                }
                run.controller = controller;
                Some(run)
            }
        };
        // The outputs are the restored controller's own (validated by its restore: within
        // the input bounds, a known mode); before initialization the start values.
        self.outputs = match &run {
            Some(run) => outputs_of(run.controller.output()),
            None => start_outputs(self.fmu.table()),
        };
        self.run = run;
        self.phase = s.phase;
        self.start_time_s = s.start_time_s;
        self.time_s = s.time_s;
        self.y = s.y;
        self.r = s.r;
        self.params = s.params;
        Ok(())
    }

    /// `fmi2FreeFMUstate`.
    pub fn free_fmu_state(&mut self, id: u64) -> Status {
        let call = Call::FreeFMUstate;
        if let Err(s) = self.enter(call, || format!("FMUstate={id:#x}")) {
            return s;
        }
        match self.states.free(id) {
            Ok(()) => Status::Ok,
            Err(m) => self.reject(call, &m),
        }
    }

    /// `fmi2SerializedFMUstateSize`.
    ///
    /// # Errors
    ///
    /// The status to return for an illegal call or unknown state.
    pub fn serialized_fmu_state_size(&self, id: u64) -> Result<usize, Status> {
        let call = Call::SerializedFMUstateSize;
        self.enter(call, || format!("FMUstate={id:#x}"))?;
        self.state_bytes(call, id).map(<[u8]>::len)
    }

    /// `fmi2SerializeFMUstate`: `out` must have exactly the size of
    /// [`Instance::serialized_fmu_state_size`].
    pub fn serialize_fmu_state(&self, id: u64, out: &mut [u8]) -> Status {
        let call = Call::SerializeFMUstate;
        if let Err(s) = self.enter(call, || format!("FMUstate={id:#x}, size={}", out.len())) {
            return s;
        }
        match self.state_bytes(call, id) {
            Ok(bytes) if bytes.len() == out.len() => {
                out.copy_from_slice(bytes);
                Status::Ok
            }
            Ok(bytes) => self.reject(
                call,
                &format!(
                    "size = {} is not the serialized size {} (from fmi2SerializedFMUstateSize)",
                    out.len(),
                    bytes.len()
                ),
            ),
            Err(s) => s,
        }
    }

    /// `fmi2DeSerializeFMUstate`: checks the bytes and stores them as a new state, or
    /// in place of `reuse`.
    ///
    /// # Errors
    ///
    /// The status to return for an illegal call, an unknown `reuse` or bytes that are
    /// no state of this FMU.
    pub fn deserialize_fmu_state(
        &mut self,
        bytes: &[u8],
        reuse: Option<u64>,
    ) -> Result<u64, Status> {
        let call = Call::DeSerializeFMUstate;
        self.enter(call, || format!("size={}, FMUstate={reuse:?}", bytes.len()))?;
        if let Err(e) = Snapshot::from_bytes(bytes) {
            return Err(self.reject(call, &e.to_string()));
        }
        self.states
            .put(bytes.to_vec(), reuse)
            .map_err(|m| self.reject(call, &m))
    }

    /// `fmi2FreeInstance`: logs the call; dropping the instance frees everything.
    pub fn free(&self) {
        self.logger.log_with(Status::Ok, Category::Calls, || {
            format!("fmi2FreeInstance: instance {:?}", self.name)
        });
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
