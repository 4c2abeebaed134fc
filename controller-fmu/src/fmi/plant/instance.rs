//! [`PlantInstance`]: one instance of a plant FMU, behind the same exported `fmi2*`
//! functions as the controller's [`Instance`](crate::fmi::Instance).
//!
//! Errors are answered the FMI way, as the controller's are: a logged message naming
//! the function and the problem, and [`Status::Error`]. A bad argument changes nothing;
//! a state that is no longer finite after a step moves the instance to the error state.
//! FMU states are not provided (`canGetAndSetFMUstate` is false).

use std::ffi::CStr;

use nalgebra::DVector;
use plant_model::{Plant, PlantConfig};

use super::{PlantFmuSpec, Role};
use crate::fmi::calls::{Call, Phase};
use crate::fmi::instance::{FmuType, InstantiateError};
use crate::fmi::lifecycle::Lifecycle;
use crate::fmi::log::{Category, Logger, Status};

/// One plant FMU instance.
#[derive(Debug)]
pub struct PlantInstance {
    life: Lifecycle,
    fmu: PlantFmuSpec,
    /// Inputs `u` as last set.
    u: Vec<f64>,
    /// Parameters `x0`.
    x0: Vec<f64>,
    /// The plant, from `fmi2ExitInitializationMode` on.
    plant: Option<Plant>,
    /// Outputs `x` and `y` at the current time.
    x: Vec<f64>,
    y: Vec<f64>,
}

impl PlantInstance {
    /// `fmi2Instantiate` of a plant FMU whose resources hold `fmu`.
    ///
    /// # Errors
    ///
    /// [`InstantiateError`], also sent to `logger`: empty name, Model Exchange, or a
    /// GUID that is not `fmu`'s.
    pub fn new(
        name: &str,
        fmu_type: FmuType,
        guid: &str,
        fmu: PlantFmuSpec,
        logger: Logger,
    ) -> Result<PlantInstance, InstantiateError> {
        let logger = Lifecycle::check_instantiate(name, fmu_type, guid, fmu.guid(), logger)?;
        let spec = fmu.spec();
        let (n, m, p) = (spec.states(), spec.inputs(), spec.outputs());
        let instance = PlantInstance {
            life: Lifecycle::new(name, logger),
            fmu,
            u: vec![0.0; m],
            x0: vec![0.0; n],
            plant: None,
            x: vec![0.0; n],
            y: vec![0.0; p],
        };
        instance
            .life
            .logger
            .log_with(Status::Ok, Category::Calls, || {
                format!("fmi2Instantiate: plant instance {name:?} created")
            });
        Ok(instance)
    }

    /// Name, logger, phase and time.
    pub(crate) fn life(&self) -> &Lifecycle {
        &self.life
    }

    /// The same, to change.
    pub(crate) fn life_mut(&mut self) -> &mut Lifecycle {
        &mut self.life
    }

    /// The call-state phase.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.life.phase
    }

    /// The spec the FMU is made for.
    #[must_use]
    pub fn fmu(&self) -> &PlantFmuSpec {
        &self.fmu
    }

    /// `fmi2ExitInitializationMode`: the plant starts at `x0`.
    pub fn exit_initialization_mode(&mut self) -> Status {
        let call = Call::ExitInitializationMode;
        if let Err(s) = self.life.enter(call, String::new) {
            return s;
        }
        match Plant::new(self.fmu.spec(), &PlantConfig::at(self.x0.clone())) {
            Ok(mut plant) => {
                self.x = plant.state().iter().copied().collect();
                self.y = plant.measure().iter().copied().collect();
                self.plant = Some(plant);
                self.life.time_s = self.life.start_time_s;
                self.life.phase = Phase::StepComplete;
                Status::Ok
            }
            Err(e) => self.life.fail(call, &e.to_string()),
        }
    }

    /// `fmi2Terminate`.
    pub fn terminate(&mut self) -> Status {
        if let Err(s) = self.life.enter(Call::Terminate, String::new) {
            return s;
        }
        self.life.phase = Phase::Terminated;
        Status::Ok
    }

    /// `fmi2Reset`: back to the state after instantiation, `x0` and `u` at 0.
    pub fn reset(&mut self) -> Status {
        if let Err(s) = self.life.enter(Call::Reset, String::new) {
            return s;
        }
        self.life.reset();
        self.u.fill(0.0);
        self.x0.fill(0.0);
        self.x.fill(0.0);
        self.y.fill(0.0);
        self.plant = None;
        Status::Ok
    }

    /// `fmi2DoStep(t, h)`: one sample of the plant with `u` held; `h` must be `dt`.
    pub fn do_step(&mut self, t: f64, h: f64, no_set_prior: bool) -> Status {
        let call = Call::DoStep;
        if let Err(s) = self.life.enter(call, || {
            format!("currentCommunicationPoint={t}, communicationStepSize={h}, noSetFMUStatePriorToCurrentPoint={no_set_prior}")
        }) {
            return s;
        }
        if let Err(s) = self.life.check_step(t, h, self.fmu.spec().dt_s) {
            return s;
        }
        let Some(plant) = self.plant.as_mut() else {
            return self.life.fail(call, "no plant although initialized");
        };
        plant.advance(&DVector::from_column_slice(&self.u));
        let x: Vec<f64> = plant.state().iter().copied().collect();
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            let message = format!(
                "x[{}] is {} after the step from t = {t} s with u = {:?} (the model left its domain)",
                i + 1,
                x[i],
                self.u
            );
            return self.life.fail(call, &message);
        }
        self.y = plant.measure().iter().copied().collect();
        self.x = x;
        self.life.time_s = t + h;
        Status::Ok
    }

    fn role(&self, call: Call, vr: u32) -> Result<Role, Status> {
        let vars = self.fmu.variables();
        usize::try_from(vr)
            .ok()
            .and_then(|i| vars.get(i))
            .map(|v| v.role)
            .ok_or_else(|| {
                self.life.reject(
                    call,
                    &format!(
                        "unknown value reference {vr} (this FMU has {} variables, 0..={})",
                        vars.len(),
                        vars.len().saturating_sub(1)
                    ),
                )
            })
    }

    /// `fmi2GetReal`.
    pub fn get_real(&self, vrs: &[u32], values: &mut [f64]) -> Status {
        let call = Call::GetReal;
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        for (vr, value) in vrs.iter().zip(values.iter_mut()) {
            *value = match self.role(call, *vr) {
                Ok(Role::Input(j)) => self.u[j],
                Ok(Role::Output(i)) => self.y[i],
                Ok(Role::State(i)) => self.x[i],
                Ok(Role::InitialState(i)) => self.x0[i],
                Err(s) => return s,
            };
        }
        Status::Ok
    }

    /// `fmi2SetReal`: inputs in every phase that allows setting, `x0` before the end
    /// of initialization; finite values only. Nothing is set unless all are accepted.
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Status {
        let call = Call::SetReal;
        if let Err(s) = self
            .life
            .enter(call, || format!("vr={vrs:?}, value={values:?}"))
        {
            return s;
        }
        let mut roles = Vec::with_capacity(vrs.len());
        for (&vr, &value) in vrs.iter().zip(values) {
            let role = match self.role(call, vr) {
                Ok(r) => r,
                Err(s) => return s,
            };
            let name = &self.fmu.variables()[vr as usize].name;
            match role {
                Role::Output(_) | Role::State(_) => {
                    return self
                        .life
                        .reject(call, &format!("{name} is an output; it cannot be set"));
                }
                Role::InitialState(_) if self.life.phase == Phase::StepComplete => {
                    return self.life.reject(
                        call,
                        &format!(
                            "{name} is a fixed parameter; set it before fmi2ExitInitializationMode"
                        ),
                    );
                }
                _ => {}
            }
            if !value.is_finite() {
                return self
                    .life
                    .reject(call, &format!("{name} = {value} is not finite"));
            }
            roles.push((role, value));
        }
        for (role, value) in roles {
            match role {
                Role::Input(j) => self.u[j] = value,
                Role::InitialState(i) => self.x0[i] = value,
                Role::Output(_) | Role::State(_) => {}
            }
        }
        Status::Ok
    }

    /// Every variable is Real: a non-Real get or set names the variable.
    fn not_real(&self, call: Call, vrs: &[u32], ty: &str) -> Status {
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        match vrs.first() {
            None => Status::Ok,
            Some(&vr) => match self.role(call, vr) {
                Ok(_) => self.life.reject(
                    call,
                    &format!(
                        "value reference {vr} is {:?}, a Real variable, not {ty}",
                        self.fmu.variables()[vr as usize].name
                    ),
                ),
                Err(s) => s,
            },
        }
    }

    /// `fmi2GetInteger`: the plant has no Integer variable.
    pub fn get_integer(&self, vrs: &[u32], _values: &mut [i32]) -> Status {
        self.not_real(Call::GetInteger, vrs, "Integer")
    }

    /// `fmi2GetBoolean`: the plant has no Boolean variable.
    pub fn get_boolean(&self, vrs: &[u32], _values: &mut [bool]) -> Status {
        self.not_real(Call::GetBoolean, vrs, "Boolean")
    }

    /// `fmi2GetString`: the plant has no String variable.
    pub fn get_string<'a>(&'a self, vrs: &[u32], _values: &mut Vec<&'a CStr>) -> Status {
        self.not_real(Call::GetString, vrs, "String")
    }

    /// `fmi2SetInteger`.
    pub fn set_integer(&mut self, vrs: &[u32], _values: &[i32]) -> Status {
        self.not_real(Call::SetInteger, vrs, "Integer")
    }

    /// `fmi2SetBoolean`.
    pub fn set_boolean(&mut self, vrs: &[u32], _values: &[bool]) -> Status {
        self.not_real(Call::SetBoolean, vrs, "Boolean")
    }

    /// `fmi2SetString`.
    pub fn set_string(&mut self, vrs: &[u32], _values: &[&CStr]) -> Status {
        self.not_real(Call::SetString, vrs, "String")
    }

    fn no_states(&self, call: Call) -> Status {
        self.life.reject(
            call,
            "not supported: canGetAndSetFMUstate is false for a plant FMU",
        )
    }

    /// `fmi2GetFMUstate`: not provided.
    ///
    /// # Errors
    ///
    /// Always [`Status::Error`].
    pub fn get_fmu_state(&mut self, _reuse: Option<u64>) -> Result<u64, Status> {
        Err(self.no_states(Call::GetFMUstate))
    }

    /// `fmi2SetFMUstate`: not provided.
    pub fn set_fmu_state(&mut self, _id: u64) -> Status {
        self.no_states(Call::SetFMUstate)
    }

    /// `fmi2FreeFMUstate`: not provided.
    pub fn free_fmu_state(&mut self, _id: u64) -> Status {
        self.no_states(Call::FreeFMUstate)
    }

    /// `fmi2SerializedFMUstateSize`: not provided.
    ///
    /// # Errors
    ///
    /// Always [`Status::Error`].
    pub fn serialized_fmu_state_size(&self, _id: u64) -> Result<usize, Status> {
        Err(self.no_states(Call::SerializedFMUstateSize))
    }

    /// `fmi2SerializeFMUstate`: not provided.
    pub fn serialize_fmu_state(&self, _id: u64, _out: &mut [u8]) -> Status {
        self.no_states(Call::SerializeFMUstate)
    }

    /// `fmi2DeSerializeFMUstate`: not provided.
    ///
    /// # Errors
    ///
    /// Always [`Status::Error`].
    pub fn deserialize_fmu_state(
        &mut self,
        _bytes: &[u8],
        _reuse: Option<u64>,
    ) -> Result<u64, Status> {
        Err(self.no_states(Call::DeSerializeFMUstate))
    }
}
