//! What the exported `fmi2*` functions drive: a [`Component`], the controller's
//! [`Instance`] or a plant's [`PlantInstance`], chosen at `fmi2Instantiate` by the
//! FMU's resources (`resources/plant.json` makes a plant, `resources/problem.json` a
//! controller). One shared library serves both kinds of FMU.

use std::ffi::CStr;

use super::calls::Call;
use super::instance::{FmuType, Instance};
use super::lifecycle::Lifecycle;
use super::log::{Logger, Status};
use super::plant::{PlantFmuSpec, PlantInstance};

macro_rules! component {
    ($(
        $(#[$doc:meta])*
        fn $name:ident $(<$lt:lifetime>)? (& $($slt:lifetime)? [$($mut:ident)?] self $(, $arg:ident: $ty:ty)*) $(-> $ret:ty)?;
    )*) => {
        /// One FMU instance as the C ABI sees it: every method is the `fmi2*` function
        /// of its name. Those that depend on nothing but the [`Lifecycle`] are
        /// provided; each kind of instance implements the others.
        pub trait Component {
            /// Name, logger, phase and time.
            fn life(&self) -> &Lifecycle;

            /// The same, to change.
            fn life_mut(&mut self) -> &mut Lifecycle;

            $(
                $(#[$doc])*
                fn $name $(<$lt>)? (& $($slt)? $($mut)? self $(, $arg: $ty)*) $(-> $ret)?;
            )*

            /// Logs `message` as an error of `call`; nothing changes (the ABI's NULL
            /// checks use it).
            fn reject(&self, call: Call, message: &str) -> Status {
                self.life().reject(call, message)
            }

            /// A panic caught at the ABI: logged, the instance goes to the error state.
            fn on_panic(&mut self, call: Call, message: &str) {
                self.life_mut().on_panic(call, message);
            }

            /// A function this FMU does not provide: logged, `fmi2Error`, no change.
            fn unsupported(&self, call: Call) -> Status {
                self.life().unsupported(call)
            }

            /// `fmi2SetDebugLogging`: no categories means all of them.
            fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> Status {
                self.life_mut().set_debug_logging(on, categories)
            }

            /// `fmi2SetupExperiment`: the tolerance is not used (every model of this
            /// library has a fixed step).
            fn setup_experiment(
                &mut self,
                tolerance: Option<f64>,
                start_time_s: f64,
                stop_time_s: Option<f64>,
            ) -> Status {
                self.life_mut()
                    .setup_experiment(tolerance, start_time_s, stop_time_s)
            }

            /// `fmi2EnterInitializationMode`.
            fn enter_initialization_mode(&mut self) -> Status {
                self.life_mut().enter_initialization_mode()
            }

            /// `fmi2CancelStep`: never legal, as no step is ever in progress.
            fn cancel_step(&self) -> Status {
                self.life().cancel_step()
            }

            /// `fmi2GetStatus`: no status kind applies (steps are never pending).
            fn get_status(&self, kind: i32) -> Status {
                self.life().get_status(kind)
            }

            /// `fmi2GetRealStatus(fmi2LastSuccessfulTime)`: the end of the last
            /// successful step.
            fn get_real_status(&self, kind: i32, value: &mut f64) -> Status {
                self.life().get_real_status(kind, value)
            }

            /// `fmi2GetIntegerStatus`: no integer status exists.
            fn get_integer_status(&self, kind: i32) -> Status {
                self.life().get_integer_status(kind)
            }

            /// `fmi2GetBooleanStatus(fmi2Terminated)`: false, the FMU never asks to stop.
            fn get_boolean_status(&self, kind: i32, value: &mut bool) -> Status {
                self.life().get_boolean_status(kind, value)
            }

            /// `fmi2GetStringStatus`: no string status exists.
            fn get_string_status(&self, kind: i32) -> Status {
                self.life().get_string_status(kind)
            }

            /// `fmi2FreeInstance`: logs the call; dropping the instance frees it.
            fn free(&self) {
                self.life().free();
            }
        }

        impl Component for Instance {
            fn life(&self) -> &Lifecycle {
                Instance::life(self)
            }

            fn life_mut(&mut self) -> &mut Lifecycle {
                Instance::life_mut(self)
            }

            $(
                fn $name $(<$lt>)? (& $($slt)? $($mut)? self $(, $arg: $ty)*) $(-> $ret)? {
                    Instance::$name(self $(, $arg)*)
                }
            )*
        }

        impl Component for PlantInstance {
            fn life(&self) -> &Lifecycle {
                PlantInstance::life(self)
            }

            fn life_mut(&mut self) -> &mut Lifecycle {
                PlantInstance::life_mut(self)
            }

            $(
                fn $name $(<$lt>)? (& $($slt)? $($mut)? self $(, $arg: $ty)*) $(-> $ret)? {
                    PlantInstance::$name(self $(, $arg)*)
                }
            )*
        }
    };
}

component! {
    /// `fmi2ExitInitializationMode`.
    fn exit_initialization_mode(&[mut] self) -> Status;
    /// `fmi2Terminate`.
    fn terminate(&[mut] self) -> Status;
    /// `fmi2Reset`.
    fn reset(&[mut] self) -> Status;
    /// `fmi2GetReal`.
    fn get_real(&[] self, vrs: &[u32], values: &mut [f64]) -> Status;
    /// `fmi2GetInteger`.
    fn get_integer(&[] self, vrs: &[u32], values: &mut [i32]) -> Status;
    /// `fmi2GetBoolean`.
    fn get_boolean(&[] self, vrs: &[u32], values: &mut [bool]) -> Status;
    /// `fmi2GetString`.
    fn get_string<'a>(&'a [] self, vrs: &[u32], values: &mut Vec<&'a CStr>) -> Status;
    /// `fmi2SetReal`.
    fn set_real(&[mut] self, vrs: &[u32], values: &[f64]) -> Status;
    /// `fmi2SetInteger`.
    fn set_integer(&[mut] self, vrs: &[u32], values: &[i32]) -> Status;
    /// `fmi2SetBoolean`.
    fn set_boolean(&[mut] self, vrs: &[u32], values: &[bool]) -> Status;
    /// `fmi2SetString`.
    fn set_string(&[mut] self, vrs: &[u32], values: &[&CStr]) -> Status;
    /// `fmi2GetFMUstate`.
    fn get_fmu_state(&[mut] self, reuse: Option<u64>) -> Result<u64, Status>;
    /// `fmi2SetFMUstate`.
    fn set_fmu_state(&[mut] self, id: u64) -> Status;
    /// `fmi2FreeFMUstate`.
    fn free_fmu_state(&[mut] self, id: u64) -> Status;
    /// `fmi2SerializedFMUstateSize`.
    fn serialized_fmu_state_size(&[] self, id: u64) -> Result<usize, Status>;
    /// `fmi2SerializeFMUstate`.
    fn serialize_fmu_state(&[] self, id: u64, out: &mut [u8]) -> Status;
    /// `fmi2DeSerializeFMUstate`.
    fn deserialize_fmu_state(&[mut] self, bytes: &[u8], reuse: Option<u64>) -> Result<u64, Status>;
    /// `fmi2DoStep`.
    fn do_step(&[mut] self, t: f64, h: f64, no_set_prior: bool) -> Status;
}

/// `fmi2Instantiate`: a plant when the resources folder holds `plant.json`, else the
/// controller (which reads `problem.json`); `None` with the reason logged.
#[must_use]
pub fn instantiate(
    name: &str,
    fmu_type: FmuType,
    guid: &str,
    resource_location: Option<&str>,
    logger: Logger,
) -> Option<Box<dyn Component>> {
    match resource_location.and_then(PlantFmuSpec::from_resource_location) {
        Some(Ok(fmu)) => PlantInstance::new(name, fmu_type, guid, fmu, logger)
            .ok()
            .map(|i| Box::new(i) as Box<dyn Component>),
        Some(Err(message)) => {
            logger.log(
                Status::Error,
                super::log::Category::StatusError,
                &format!("fmi2Instantiate: {message}"),
            );
            None
        }
        None => Instance::instantiate(name, fmu_type, guid, resource_location, logger)
            .ok()
            .map(|i| Box::new(i) as Box<dyn Component>),
    }
}
