//! `fmi2GetFMUstate` and its siblings: an instance's state saved to and restored from
//! the pointer-free bytes of the instance's state store ([`Snapshot`]).

use crate::fmi::calls::{Call, Phase};
use crate::fmi::log::Status;
use crate::fmi::snapshot::Snapshot;

use super::{Instance, outputs_of, start_outputs};

impl Instance {
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            phase: self.life.phase,
            start_time_s: self.life.start_time_s,
            time_s: self.life.time_s,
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
        self.life.enter(call, || format!("FMUstate={reuse:?}"))?;
        let bytes = self.snapshot().to_bytes();
        self.states
            .put(bytes, reuse)
            .map_err(|m| self.life.reject(call, &m))
    }

    fn state_bytes(&self, call: Call, id: u64) -> Result<&[u8], Status> {
        self.states.get(id).map_err(|m| self.life.reject(call, &m))
    }

    /// `fmi2SetFMUstate`: restores everything, rebuilding the controller when the
    /// state was taken with other parameters (or before this instance initialized).
    pub fn set_fmu_state(&mut self, id: u64) -> Status {
        let call = Call::SetFMUstate;
        if let Err(s) = self.life.enter(call, || format!("FMUstate={id:#x}")) {
            return s;
        }
        let snapshot = match self.state_bytes(call, id).map(Snapshot::from_bytes) {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => return self.life.reject(call, &e.to_string()),
            Err(s) => return s,
        };
        match self.restore(snapshot) {
            Ok(()) => Status::Ok,
            Err(message) => self.life.reject(call, &message),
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
        self.life.phase = s.phase;
        self.life.start_time_s = s.start_time_s;
        self.life.time_s = s.time_s;
        self.y = s.y;
        self.r = s.r;
        self.params = s.params;
        Ok(())
    }

    /// `fmi2FreeFMUstate`.
    pub fn free_fmu_state(&mut self, id: u64) -> Status {
        let call = Call::FreeFMUstate;
        if let Err(s) = self.life.enter(call, || format!("FMUstate={id:#x}")) {
            return s;
        }
        match self.states.free(id) {
            Ok(()) => Status::Ok,
            Err(m) => self.life.reject(call, &m),
        }
    }

    /// `fmi2SerializedFMUstateSize`.
    ///
    /// # Errors
    ///
    /// The status to return for an illegal call or unknown state.
    pub fn serialized_fmu_state_size(&self, id: u64) -> Result<usize, Status> {
        let call = Call::SerializedFMUstateSize;
        self.life.enter(call, || format!("FMUstate={id:#x}"))?;
        self.state_bytes(call, id).map(<[u8]>::len)
    }

    /// `fmi2SerializeFMUstate`: `out` must have exactly the size of
    /// [`Instance::serialized_fmu_state_size`].
    pub fn serialize_fmu_state(&self, id: u64, out: &mut [u8]) -> Status {
        let call = Call::SerializeFMUstate;
        if let Err(s) = self
            .life
            .enter(call, || format!("FMUstate={id:#x}, size={}", out.len()))
        {
            return s;
        }
        match self.state_bytes(call, id) {
            Ok(bytes) if bytes.len() == out.len() => {
                out.copy_from_slice(bytes);
                Status::Ok
            }
            Ok(bytes) => self.life.reject(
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
        self.life
            .enter(call, || format!("size={}, FMUstate={reuse:?}", bytes.len()))?;
        if let Err(e) = Snapshot::from_bytes(bytes) {
            return Err(self.life.reject(call, &e.to_string()));
        }
        self.states
            .put(bytes.to_vec(), reuse)
            .map_err(|m| self.life.reject(call, &m))
    }
}
