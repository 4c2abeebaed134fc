//! `fmi2Get*` and `fmi2Set*`: the variables of an instance by value reference, with
//! their checks (type, causality, the phase that allows setting them, finite values).

use std::ffi::CStr;

use crate::fmi::calls::{Call, Phase};
use crate::fmi::log::Status;
use crate::fmi::variables::{Var, VarType};

use super::Instance;

impl Instance {
    fn lookup(&self, call: Call, vr: u32, ty: VarType) -> Result<Var, Status> {
        match self.table().get(vr) {
            Some(v) if v.ty == ty => Ok(v.var),
            Some(v) => Err(self.life.reject(
                call,
                &format!(
                    "value reference {vr} is {:?}, a {} variable, not {}",
                    v.name,
                    v.ty.as_str(),
                    ty.as_str()
                ),
            )),
            None => Err(self.life.reject(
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
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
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
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        for (vr, value) in vrs.iter().zip(values.iter_mut()) {
            match self.lookup(call, *vr, VarType::Integer) {
                Ok(Var::Mode) => *value = self.outputs.mode,
                Ok(Var::Horizon) => *value = self.outputs.horizon,
                Ok(_) => {
                    return self
                        .life
                        .reject(call, &format!("value reference {vr} has no integer"));
                }
                Err(s) => return s,
            }
        }
        Status::Ok
    }

    /// `fmi2GetBoolean`: this FMU has no Boolean variables, so any value reference is
    /// an error.
    pub fn get_boolean(&self, vrs: &[u32], _values: &mut [bool]) -> Status {
        let call = Call::GetBoolean;
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        match vrs.first() {
            None => Status::Ok,
            Some(&vr) => self.no_boolean(call, vr),
        }
    }

    fn no_boolean(&self, call: Call, vr: u32) -> Status {
        match self.table().get(vr) {
            Some(v) => self.life.reject(
                call,
                &format!(
                    "value reference {vr} is {:?}, a {} variable; this FMU has no Boolean variables",
                    v.name,
                    v.ty.as_str()
                ),
            ),
            None => self.life.reject(call, &format!("unknown value reference {vr}")),
        }
    }

    /// `fmi2GetString`: the strings stay valid until the parameter is set again, the
    /// instance is reset or freed.
    pub fn get_string<'a>(&'a self, vrs: &[u32], values: &mut Vec<&'a CStr>) -> Status {
        let call = Call::GetString;
        if let Err(s) = self.life.enter(call, || format!("vr={vrs:?}")) {
            return s;
        }
        values.clear();
        for vr in vrs {
            match self.lookup(call, *vr, VarType::String) {
                Ok(Var::Param(p)) => values.push(self.params.c_str(p)),
                Ok(_) => {
                    return self
                        .life
                        .reject(call, &format!("value reference {vr} has no string"));
                }
                Err(s) => return s,
            }
        }
        Status::Ok
    }

    /// Whether `var` may be set now; the message says why not.
    fn settable(&self, var: Var, name: &str) -> Result<(), String> {
        match var {
            Var::Param(_) => {
                if matches!(
                    self.life.phase,
                    Phase::Instantiated | Phase::InitializationMode
                ) {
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
            .map_err(|m| self.life.reject(call, &m))?;
        Ok((var, name))
    }

    /// `fmi2SetReal`: all values are checked before any is stored, so a rejected call
    /// changes nothing. Inputs must be finite; `deadline_ms` in `[0, 600000]`,
    /// `setpoint_limit` finite and `>= 0`.
    pub fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> Status {
        let call = Call::SetReal;
        if let Err(s) = self
            .life
            .enter(call, || format!("vr={vrs:?}, value={values:?}"))
        {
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
                return self.life.reject(call, &message);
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
        if let Err(s) = self
            .life
            .enter(call, || format!("vr={vrs:?}, value={values:?}"))
        {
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
        if let Err(s) = self
            .life
            .enter(call, || format!("vr={vrs:?}, value={values:?}"))
        {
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
        if let Err(s) = self
            .life
            .enter(call, || format!("vr={vrs:?}, value={values:?}"))
        {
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
                return self
                    .life
                    .reject(call, &format!("{name} is not a String parameter"));
            };
            let Ok(text) = value.to_str() else {
                return self
                    .life
                    .reject(call, &format!("{name}: the value is not valid UTF-8"));
            };
            if let Err(message) = params.set_str(p, text) {
                return self.life.reject(call, &message);
            }
        }
        self.params = params;
        Status::Ok
    }
}
