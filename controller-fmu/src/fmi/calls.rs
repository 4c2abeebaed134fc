//! The 44 functions of FMI 2.0 and the Co-Simulation call-state machine.
//!
//! The states and which function may be called in which are those of the FMI 2.0
//! standard's Co-Simulation state table. `stepInProgress`, `stepFailed` and
//! `stepCanceled` never occur: `fmi2DoStep` is synchronous and either completes or
//! fails with `fmi2Error`.

use std::fmt;

/// The state of an instance in the FMI 2.0 Co-Simulation state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// After `fmi2Instantiate` or `fmi2Reset`: parameters may be set.
    Instantiated,
    /// Between `fmi2EnterInitializationMode` and `fmi2ExitInitializationMode`.
    InitializationMode,
    /// Initialized; `fmi2DoStep` may be called.
    StepComplete,
    /// After `fmi2Terminate`: outputs may still be read.
    Terminated,
    /// A call failed with `fmi2Error`; only reading, resetting, restoring a state and
    /// freeing are allowed.
    Error,
}

impl Phase {
    /// Every phase.
    pub const ALL: [Phase; 5] = [
        Phase::Instantiated,
        Phase::InitializationMode,
        Phase::StepComplete,
        Phase::Terminated,
        Phase::Error,
    ];

    fn bit(self) -> u8 {
        1 << (self as u8)
    }

    pub(crate) fn to_byte(self) -> u8 {
        self as u8
    }

    pub(crate) fn from_byte(b: u8) -> Option<Phase> {
        Phase::ALL.into_iter().find(|p| p.to_byte() == b)
    }
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Phase::Instantiated => "instantiated",
            Phase::InitializationMode => "initialization mode",
            Phase::StepComplete => "step complete",
            Phase::Terminated => "terminated",
            Phase::Error => "error",
        })
    }
}

const INSTANTIATED: u8 = 1 << 0;
const INIT: u8 = 1 << 1;
const STEP_COMPLETE: u8 = 1 << 2;
const TERMINATED: u8 = 1 << 3;
const ERROR: u8 = 1 << 4;
const ANY_INSTANCE: u8 = INSTANTIATED | INIT | STEP_COMPLETE | TERMINATED | ERROR;
const READABLE: u8 = INIT | STEP_COMPLETE | TERMINATED | ERROR;

macro_rules! calls {
    ($($variant:ident = $name:literal, $mask:expr;)*) => {
        /// One of the 44 functions of the FMI 2.0 C API.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Call {
            $(
                #[doc = concat!("`", $name, "`.")]
                $variant,
            )*
        }

        impl Call {
            /// All 44 functions, in the order of `fmi2Functions.h`.
            pub const ALL: [Call; 44] = [$(Call::$variant),*];

            /// The C name, e.g. `fmi2DoStep`.
            #[must_use]
            pub fn name(self) -> &'static str {
                match self {
                    $(Call::$variant => $name,)*
                }
            }

            fn mask(self) -> u8 {
                match self {
                    $(Call::$variant => $mask,)*
                }
            }
        }
    };
}

calls! {
    GetTypesPlatform = "fmi2GetTypesPlatform", ANY_INSTANCE;
    GetVersion = "fmi2GetVersion", ANY_INSTANCE;
    SetDebugLogging = "fmi2SetDebugLogging", ANY_INSTANCE;
    Instantiate = "fmi2Instantiate", 0;
    FreeInstance = "fmi2FreeInstance", ANY_INSTANCE;
    SetupExperiment = "fmi2SetupExperiment", INSTANTIATED;
    EnterInitializationMode = "fmi2EnterInitializationMode", INSTANTIATED;
    ExitInitializationMode = "fmi2ExitInitializationMode", INIT;
    Terminate = "fmi2Terminate", STEP_COMPLETE;
    Reset = "fmi2Reset", ANY_INSTANCE;
    GetReal = "fmi2GetReal", READABLE;
    GetInteger = "fmi2GetInteger", READABLE;
    GetBoolean = "fmi2GetBoolean", READABLE;
    GetString = "fmi2GetString", READABLE;
    SetReal = "fmi2SetReal", INSTANTIATED | INIT | STEP_COMPLETE;
    SetInteger = "fmi2SetInteger", INSTANTIATED | INIT | STEP_COMPLETE;
    SetBoolean = "fmi2SetBoolean", INSTANTIATED | INIT | STEP_COMPLETE;
    SetString = "fmi2SetString", INSTANTIATED | INIT | STEP_COMPLETE;
    GetFMUstate = "fmi2GetFMUstate", ANY_INSTANCE;
    SetFMUstate = "fmi2SetFMUstate", ANY_INSTANCE;
    FreeFMUstate = "fmi2FreeFMUstate", ANY_INSTANCE;
    SerializedFMUstateSize = "fmi2SerializedFMUstateSize", ANY_INSTANCE;
    SerializeFMUstate = "fmi2SerializeFMUstate", ANY_INSTANCE;
    DeSerializeFMUstate = "fmi2DeSerializeFMUstate", ANY_INSTANCE;
    GetDirectionalDerivative = "fmi2GetDirectionalDerivative", READABLE;
    EnterEventMode = "fmi2EnterEventMode", 0;
    NewDiscreteStates = "fmi2NewDiscreteStates", 0;
    EnterContinuousTimeMode = "fmi2EnterContinuousTimeMode", 0;
    CompletedIntegratorStep = "fmi2CompletedIntegratorStep", 0;
    SetTime = "fmi2SetTime", 0;
    SetContinuousStates = "fmi2SetContinuousStates", 0;
    GetDerivatives = "fmi2GetDerivatives", 0;
    GetEventIndicators = "fmi2GetEventIndicators", 0;
    GetContinuousStates = "fmi2GetContinuousStates", 0;
    GetNominalsOfContinuousStates = "fmi2GetNominalsOfContinuousStates", 0;
    SetRealInputDerivatives = "fmi2SetRealInputDerivatives", INSTANTIATED | INIT | STEP_COMPLETE;
    GetRealOutputDerivatives = "fmi2GetRealOutputDerivatives", STEP_COMPLETE | TERMINATED | ERROR;
    DoStep = "fmi2DoStep", STEP_COMPLETE;
    // Only while a step is in progress, which never happens here.
    CancelStep = "fmi2CancelStep", 0;
    GetStatus = "fmi2GetStatus", STEP_COMPLETE | TERMINATED;
    GetRealStatus = "fmi2GetRealStatus", STEP_COMPLETE | TERMINATED;
    GetIntegerStatus = "fmi2GetIntegerStatus", STEP_COMPLETE | TERMINATED;
    GetBooleanStatus = "fmi2GetBooleanStatus", STEP_COMPLETE | TERMINATED;
    GetStringStatus = "fmi2GetStringStatus", STEP_COMPLETE | TERMINATED;
}

impl Call {
    /// True when the standard allows this call in `phase`.
    #[must_use]
    pub fn allowed_in(self, phase: Phase) -> bool {
        self.mask() & phase.bit() != 0
    }

    /// True for the functions this Co-Simulation FMU does not provide: Model Exchange,
    /// directional derivatives and input/output derivatives. They log and return
    /// `fmi2Error` in every state.
    #[must_use]
    pub fn is_unsupported(self) -> bool {
        matches!(
            self,
            Call::GetDirectionalDerivative
                | Call::EnterEventMode
                | Call::NewDiscreteStates
                | Call::EnterContinuousTimeMode
                | Call::CompletedIntegratorStep
                | Call::SetTime
                | Call::SetContinuousStates
                | Call::GetDerivatives
                | Call::GetEventIndicators
                | Call::GetContinuousStates
                | Call::GetNominalsOfContinuousStates
                | Call::SetRealInputDerivatives
                | Call::GetRealOutputDerivatives
        )
    }

    /// The phases in which this call is allowed, for messages.
    #[must_use]
    pub fn allowed_phases(self) -> Vec<Phase> {
        Phase::ALL
            .into_iter()
            .filter(|&p| self.allowed_in(p))
            .collect()
    }
}

impl fmt::Display for Call {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    #[test]
    fn forty_four_distinct_names() {
        let names: HashSet<&str> = Call::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names.len(), 44);
        assert!(names.iter().all(|n| n.starts_with("fmi2")));
    }

    #[test]
    fn the_standard_sequence_is_allowed() {
        use Phase::*;
        assert!(Call::SetupExperiment.allowed_in(Instantiated));
        assert!(Call::EnterInitializationMode.allowed_in(Instantiated));
        assert!(Call::SetString.allowed_in(InitializationMode));
        assert!(Call::ExitInitializationMode.allowed_in(InitializationMode));
        assert!(Call::DoStep.allowed_in(StepComplete));
        assert!(Call::GetRealStatus.allowed_in(StepComplete));
        assert!(Call::Terminate.allowed_in(StepComplete));
        assert!(Call::GetReal.allowed_in(Terminated));
        assert!(Call::FreeInstance.allowed_in(Terminated));
    }

    #[test]
    fn illegal_sequences_are_refused() {
        use Phase::*;
        assert!(!Call::DoStep.allowed_in(Instantiated));
        assert!(!Call::DoStep.allowed_in(InitializationMode));
        assert!(!Call::DoStep.allowed_in(Terminated));
        assert!(!Call::DoStep.allowed_in(Error));
        assert!(!Call::ExitInitializationMode.allowed_in(Instantiated));
        assert!(!Call::EnterInitializationMode.allowed_in(StepComplete));
        assert!(!Call::SetupExperiment.allowed_in(StepComplete));
        assert!(!Call::Terminate.allowed_in(Terminated));
        assert!(!Call::GetReal.allowed_in(Instantiated));
        assert!(!Call::SetReal.allowed_in(Terminated));
        assert!(!Call::CancelStep.allowed_in(StepComplete));
        // The error state allows reading, resetting, restoring and freeing only.
        let in_error: HashSet<Call> = Call::ALL
            .into_iter()
            .filter(|c| c.allowed_in(Error) && !c.is_unsupported())
            .collect();
        let expected: HashSet<Call> = [
            Call::GetTypesPlatform,
            Call::GetVersion,
            Call::SetDebugLogging,
            Call::FreeInstance,
            Call::Reset,
            Call::GetReal,
            Call::GetInteger,
            Call::GetBoolean,
            Call::GetString,
            Call::GetFMUstate,
            Call::SetFMUstate,
            Call::FreeFMUstate,
            Call::SerializedFMUstateSize,
            Call::SerializeFMUstate,
            Call::DeSerializeFMUstate,
        ]
        .into_iter()
        .collect();
        assert_eq!(in_error, expected);
    }

    #[test]
    fn phases_round_trip_through_bytes() {
        for p in Phase::ALL {
            assert_eq!(Phase::from_byte(p.to_byte()), Some(p));
        }
        assert_eq!(Phase::from_byte(200), None);
    }
}
