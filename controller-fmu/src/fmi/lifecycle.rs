//! What every FMU instance of this library has, whatever it simulates: its name, its
//! logger, its place in the call-state machine and its time, with the calls that
//! depend on nothing else (the checks of the call sequence, `fmi2SetDebugLogging`,
//! `fmi2SetupExperiment`, `fmi2EnterInitializationMode`, the status queries,
//! `fmi2CancelStep`). The controller's [`Instance`](super::Instance) and the plant's
//! [`PlantInstance`](super::plant::PlantInstance) each hold one.

use super::calls::{Call, Phase};
use super::log::{Category, Logger, Status};

/// Relative tolerance on `h = dt` and on the continuity of communication points.
pub const STEP_TOL: f64 = 1e-6;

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

/// The part of an instance that is the same for every FMU of this library.
#[derive(Debug)]
pub struct Lifecycle {
    /// The instance name given at instantiation.
    pub name: String,
    /// The master's logger.
    pub logger: Logger,
    /// The call-state machine's state.
    pub phase: Phase,
    /// `startTime` of `fmi2SetupExperiment`, s.
    pub start_time_s: f64,
    /// The end of the last step (the start time before the first), s.
    pub time_s: f64,
}

impl Lifecycle {
    /// A new instance named `name`, in [`Phase::Instantiated`] at time 0.
    #[must_use]
    pub fn new(name: &str, logger: Logger) -> Lifecycle {
        Lifecycle {
            name: name.to_owned(),
            logger,
            phase: Phase::Instantiated,
            start_time_s: 0.0,
            time_s: 0.0,
        }
    }

    /// The checks of `fmi2Instantiate` common to every FMU of this library: a name,
    /// Co-Simulation, and `guid` the FMU's own (`want`). Gives the logger back.
    ///
    /// # Errors
    ///
    /// [`InstantiateError`], also sent to `logger`.
    pub fn check_instantiate(
        name: &str,
        fmu_type: FmuType,
        guid: &str,
        want: &str,
        logger: Logger,
    ) -> Result<Logger, InstantiateError> {
        let check = if name.is_empty() {
            Err(InstantiateError::EmptyName)
        } else if fmu_type == FmuType::ModelExchange {
            Err(InstantiateError::ModelExchange)
        } else if guid != want {
            Err(InstantiateError::Guid {
                got: guid.to_owned(),
                want: want.to_owned(),
            })
        } else {
            Ok(())
        };
        match check {
            Ok(()) => Ok(logger),
            Err(e) => {
                logger.log(Status::Error, Category::StatusError, &e.to_string());
                Err(e)
            }
        }
    }

    /// Back to the state after instantiation (`fmi2Reset`).
    pub fn reset(&mut self) {
        self.phase = Phase::Instantiated;
        self.start_time_s = 0.0;
        self.time_s = 0.0;
    }

    /// Logs `message` as an error of `call` and returns [`Status::Error`]; nothing
    /// changes.
    pub fn reject(&self, call: Call, message: &str) -> Status {
        self.logger.log(
            Status::Error,
            Category::StatusError,
            &format!("{call}: {message}"),
        );
        Status::Error
    }

    /// Logs `message` as an error of `call` and moves the instance to the error state.
    pub fn fail(&mut self, call: Call, message: &str) -> Status {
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
    ///
    /// # Errors
    ///
    /// [`Status::Error`], logged, when `call` is not allowed in the current phase.
    pub fn enter(&self, call: Call, args: impl FnOnce() -> String) -> Result<(), Status> {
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

    /// The functions no FMU of this library provides: logged, `fmi2Error`, no change.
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

    /// `fmi2SetupExperiment`: the tolerance is not used (every model of this library
    /// is integrated with a fixed step).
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

    /// The checks of `fmi2DoStep(t, h)` for a model sampled every `dt`: `h` is `dt` and
    /// `t` the end of the last step.
    ///
    /// # Errors
    ///
    /// [`Status::Error`], logged, naming the argument; nothing changes.
    pub fn check_step(&self, t: f64, h: f64, dt: f64) -> Result<(), Status> {
        let call = Call::DoStep;
        if !(h.is_finite() && (h - dt).abs() <= STEP_TOL * dt) {
            return Err(self.reject(
                call,
                &format!(
                    "communicationStepSize = {h} s must equal the problem's sample period dt = {dt} s \
                     (canHandleVariableCommunicationStepSize is false)"
                ),
            ));
        }
        if !(t.is_finite() && (t - self.time_s).abs() <= STEP_TOL * dt) {
            return Err(self.reject(
                call,
                &format!(
                    "currentCommunicationPoint = {t} s is not the end of the last step, {} s",
                    self.time_s
                ),
            ));
        }
        Ok(())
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

    /// `fmi2FreeInstance`: logs the call; dropping the instance frees everything.
    pub fn free(&self) {
        self.logger.log_with(Status::Ok, Category::Calls, || {
            format!("fmi2FreeInstance: instance {:?}", self.name)
        });
    }
}
