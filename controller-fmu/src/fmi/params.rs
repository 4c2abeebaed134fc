//! The FMU's parameters: their values as the master set them, their checks, their
//! saved form, and their translation into the controller's configuration (through
//! [`Settings`], the same translation the harness's scenario files use).

use std::ffi::{CStr, CString};
use std::time::Duration;

use super::variables::{Param, Start};
use crate::codec::{Reader, StateError, Writer};
use crate::core::{Config, Fanout, Selection, Settings, parse_horizons};
use crate::transport::HttpConfig;

/// Largest `deadline_ms` accepted: 10 minutes; a longer budget is a unit mistake.
pub const MAX_DEADLINE_MS: f64 = 600_000.0;

/// The parameter values (strings are valid UTF-8 without NUL; each value checked).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    strings: [CString; Param::ALL.len()],
    reals: [f64; Param::ALL.len()],
}

impl Default for Params {
    fn default() -> Self {
        Params::defaults()
    }
}

impl Params {
    /// The start values of every parameter.
    #[must_use]
    pub fn defaults() -> Params {
        let mut params = Params {
            strings: Default::default(),
            reals: [0.0; Param::ALL.len()],
        };
        for p in Param::ALL {
            match p.start() {
                // Start strings are literals without NUL.
                Start::String(s) => {
                    params.strings[p as usize] = CString::new(s).unwrap_or_default()
                }
                Start::Real(x) => params.reals[p as usize] = x,
                Start::Integer(i) => params.reals[p as usize] = f64::from(i),
            }
        }
        params
    }

    /// A String parameter as a C string (the storage `fmi2GetString` points into).
    #[must_use]
    pub fn c_str(&self, p: Param) -> &CStr {
        &self.strings[p as usize]
    }

    /// A String parameter.
    #[must_use]
    pub fn str(&self, p: Param) -> &str {
        // Only valid UTF-8 is ever stored (checked by the setter and the reader).
        self.strings[p as usize].to_str().unwrap_or_default()
    }

    /// A Real parameter.
    #[must_use]
    pub fn real(&self, p: Param) -> f64 {
        self.reals[p as usize]
    }

    /// Checks and stores a String parameter.
    ///
    /// # Errors
    ///
    /// A message naming the parameter; nothing is stored then.
    pub fn set_str(&mut self, p: Param, text: &str) -> Result<(), String> {
        check_string(p, text)?;
        self.strings[p as usize] =
            CString::new(text).map_err(|_| format!("{}: the value contains NUL", p.name()))?;
        Ok(())
    }

    /// Checks and stores a Real parameter.
    ///
    /// # Errors
    ///
    /// A message naming the parameter; nothing is stored then.
    pub fn set_real(&mut self, p: Param, x: f64) -> Result<(), String> {
        check_real(p, x)?;
        self.reals[p as usize] = x;
        Ok(())
    }

    fn non_empty(&self, p: Param) -> Option<String> {
        let s = self.str(p).trim();
        (!s.is_empty()).then(|| s.to_owned())
    }

    /// The endpoints and key of the transport.
    #[must_use]
    pub fn endpoints(&self) -> HttpConfig {
        HttpConfig {
            cloud_url: self.non_empty(Param::CloudUrl),
            edge_url: self.non_empty(Param::EdgeUrl),
            api_key: self.non_empty(Param::ApiKey),
        }
    }

    /// The wall-time budget of one step.
    #[must_use]
    pub fn deadline(&self) -> Duration {
        // Checked to be in [0, MAX_DEADLINE_MS] when set.
        Duration::try_from_secs_f64(self.real(Param::DeadlineMs) / 1e3).unwrap_or_default()
    }

    /// The controller settings these parameters stand for (the gradual shift, which
    /// has no parameter, at its default).
    #[must_use]
    pub fn settings(&self) -> Settings {
        Settings {
            horizons: self.str(Param::Horizons).to_owned(),
            selection: self.str(Param::Selection).to_owned(),
            fanout: self.str(Param::Fanout).to_owned(),
            setpoint_limit: self.real(Param::SetpointLimit),
            deadline_ms: self.real(Param::DeadlineMs),
            ..Settings::default()
        }
    }

    /// The controller's configuration for the problem named `problem_name`; its spec
    /// is sent inline with the requests when `inline_spec`.
    ///
    /// # Errors
    ///
    /// A message naming the parameter.
    pub fn config(&self, problem_name: &str, inline_spec: bool) -> Result<Config, String> {
        let endpoints = self.endpoints();
        let mut config = self
            .settings()
            .to_config(
                problem_name,
                endpoints.cloud_url.is_some(),
                endpoints.edge_url.is_some(),
            )
            .map_err(|e| e.to_string())?;
        config.inline_spec = inline_spec;
        Ok(config)
    }

    /// Appends the values (each parameter by its type only).
    pub(crate) fn write(&self, w: &mut Writer) {
        for p in Param::ALL {
            match p.start() {
                Start::String(_) => w.bytes(self.strings[p as usize].as_bytes()),
                Start::Real(_) | Start::Integer(_) => w.f64(self.reals[p as usize]),
            }
        }
    }

    /// Reads values written by [`Params::write`], checking each as its setter does.
    pub(crate) fn read(r: &mut Reader<'_>) -> Result<Params, StateError> {
        let mut params = Params::defaults();
        for p in Param::ALL {
            let stored = match p.start() {
                Start::String(_) => params.set_str(p, r.text(p.name())?),
                Start::Real(_) | Start::Integer(_) => params.set_real(p, r.f64(p.name())?),
            };
            stored.map_err(|_| StateError::Invalid(p.name()))?;
        }
        Ok(params)
    }
}

/// The range check of a Real parameter, as `fmi2SetReal` and a restored state apply it.
fn check_real(p: Param, x: f64) -> Result<(), String> {
    match p {
        Param::DeadlineMs if !(x.is_finite() && (0.0..=MAX_DEADLINE_MS).contains(&x)) => {
            Err(format!(
                "deadline_ms = {x}: expected a number of milliseconds in [0, {MAX_DEADLINE_MS}]"
            ))
        }
        Param::SetpointLimit if !(x.is_finite() && x >= 0.0) => Err(format!(
            "setpoint_limit = {x}: expected a finite number >= 0 (0 = no limit)"
        )),
        _ if !x.is_finite() => Err(format!("{} = {x}: expected a finite number", p.name())),
        _ => Ok(()),
    }
}

/// The check of a String parameter; the message names the parameter.
fn check_string(p: Param, text: &str) -> Result<(), String> {
    match p {
        Param::Problem if text.trim().is_empty() => Err(
            "problem must be resources/problem.json, a catalog problem or a spec file".to_owned(),
        ),
        Param::CloudUrl | Param::EdgeUrl => {
            let t = text.trim();
            if t.is_empty() || t.starts_with("http://") || t.starts_with("https://") {
                Ok(())
            } else {
                Err(format!(
                    "{} = {text:?}: expected an http:// or https:// URL, or empty for none",
                    p.name()
                ))
            }
        }
        Param::Horizons => parse_horizons(text).map(|_| ()).map_err(|e| e.to_string()),
        Param::Selection => text
            .parse::<Selection>()
            .map(|_| ())
            .map_err(|e| e.to_string()),
        Param::Fanout => text
            .parse::<Fanout>()
            .map(|_| ())
            .map_err(|e| e.to_string()),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_settings_defaults() {
        let p = Params::defaults();
        assert_eq!(p.str(Param::Problem), "resources/problem.json");
        assert_eq!(p.settings(), Settings::default());
        assert_eq!(p.real(Param::DeadlineMs), 45.0);
        assert_eq!(p.endpoints(), HttpConfig::default());
        let config = p.config("ball-and-beam", false).unwrap();
        assert_eq!(config, Config::new("ball-and-beam"));
    }

    #[test]
    fn bad_values_are_refused_with_the_name() {
        let mut p = Params::defaults();
        for (param, text, needle) in [
            (Param::Horizons, "6-", "horizons"),
            (Param::Selection, "best", "selection"),
            (Param::Fanout, "all", "fanout"),
            (Param::CloudUrl, "ftp://x", "cloud_url"),
            (Param::Problem, " ", "problem"),
        ] {
            let e = p.set_str(param, text).unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
        assert!(p.set_real(Param::DeadlineMs, 6e5 + 1.0).is_err());
        assert!(p.set_real(Param::SetpointLimit, f64::NAN).is_err());
        assert_eq!(p, Params::defaults());
    }

    #[test]
    fn saved_values_round_trip_and_are_checked() {
        let mut p = Params::defaults();
        p.set_str(Param::CloudUrl, "http://127.0.0.1:9").unwrap();
        p.set_real(Param::SetpointLimit, 0.4).unwrap();
        let mut w = Writer::default();
        p.write(&mut w);
        let mut r = Reader::new(&w.0);
        assert_eq!(Params::read(&mut r).unwrap(), p);
        r.finish().unwrap();
        let mut bad = Params::defaults();
        bad.strings[Param::Fanout as usize] = CString::new("all").unwrap();
        let mut w = Writer::default();
        bad.write(&mut w);
        assert_eq!(
            Params::read(&mut Reader::new(&w.0)),
            Err(StateError::Invalid("fanout"))
        );
    }
}
