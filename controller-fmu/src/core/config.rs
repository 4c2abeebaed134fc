//! Configuration of the assisted controller: horizons, selection, fan-out, set-point
//! limit, gradual shift and observer noise, with their parsers and checks.

use std::fmt;
use std::str::FromStr;

/// Largest horizon [`parse_horizons`] accepts (the function's default limit).
pub const MAX_HORIZON: u32 = mpc_protocol::Limits::DEFAULT_MAX_HORIZON;

/// Most horizons one configuration may list (the function's default per-request limit).
pub const MAX_HORIZONS: usize = mpc_protocol::Limits::DEFAULT_MAX_HORIZONS;

/// Why a configuration (or the spec it is for) cannot make a controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `horizons` is not a list like `6-22`, `6,8,10` or `6-10,15`.
    #[error("horizons {text:?}: {message}")]
    Horizons {
        /// The text given.
        text: String,
        /// What is wrong with it.
        message: String,
    },
    /// `selection` is not `shortest` or `longest`.
    #[error("selection {0:?}: expected \"shortest\" or \"longest\"")]
    Selection(String),
    /// `fanout` is not `per-horizon` or `batch`.
    #[error("fanout {0:?}: expected \"per-horizon\" or \"batch\"")]
    Fanout(String),
    /// A numeric field is out of its range.
    #[error("{field} is {value}, expected {expected}")]
    Value {
        /// The field, e.g. `setpoint_limit`.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range.
        expected: &'static str,
    },
    /// A field must be set for the configuration to make sense.
    #[error("{field}: {message}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The problem's measured outputs do not allow a state estimate.
    #[error("observer: {0}")]
    Observer(String),
}

/// Which of the valid `optimal` results in time is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Selection {
    /// The shortest horizon (default): it reaches the terminal set soonest, so the local
    /// LQR can take over early after a connection loss (paper section V-A).
    #[default]
    Shortest,
    /// The longest horizon.
    Longest,
}

impl Selection {
    /// `shortest` or `longest`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Shortest => "shortest",
            Self::Longest => "longest",
        }
    }
}

impl fmt::Display for Selection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Selection {
    type Err = ConfigError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "shortest" => Ok(Self::Shortest),
            "longest" => Ok(Self::Longest),
            _ => Err(ConfigError::Selection(s.to_owned())),
        }
    }
}

/// How the horizons of one sample are sent to the cloud node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Fanout {
    /// One request per horizon (default), sent in parallel, as the paper does so that a
    /// FaaS runs them on separate instances.
    #[default]
    PerHorizon,
    /// One request holding every horizon.
    Batch,
}

impl Fanout {
    /// `per-horizon` or `batch`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::PerHorizon => "per-horizon",
            Self::Batch => "batch",
        }
    }
}

impl fmt::Display for Fanout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Fanout {
    type Err = ConfigError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "per-horizon" => Ok(Self::PerHorizon),
            "batch" => Ok(Self::Batch),
            _ => Err(ConfigError::Fanout(s.to_owned())),
        }
    }
}

/// Where a request goes (or a response came from).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// The cloud function: every configured horizon, every sample.
    Cloud,
    /// The edge node: one horizon per sample (the edge strategy).
    Edge,
}

/// Operating mode of the controller (the FMU's `mode` output).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Mode {
    /// Local LQR only (beta = 1).
    #[default]
    Local = 0,
    /// A valid MPC response arrived for this sample; its first input is applied (beta = 0).
    Assisted = 1,
    /// No valid response: walking the last open-loop sequence while beta rises.
    Transition = 2,
}

impl Mode {
    /// The integer of the FMU's `mode` output.
    #[must_use]
    pub fn as_i32(self) -> i32 {
        self as i32
    }

    /// The mode of a `mode` integer, if it is one.
    #[must_use]
    pub fn from_u8(value: u8) -> Option<Self> {
        match value {
            0 => Some(Self::Local),
            1 => Some(Self::Assisted),
            2 => Some(Self::Transition),
            _ => None,
        }
    }
}

/// The gradual shift of eq. (gradual): `u = β u_lqr + (1 - β) u_mpc` while the stored
/// open-loop sequence is walked, with `β(j) = 1 - exp(-j / τ)` at `j` samples after the
/// plan's first input (`β(0) = 0`: a fresh plan is applied as is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradualConfig {
    /// `τ` in samples: how fast the weight moves from the stored plan to the local LQR.
    /// `f64::INFINITY` walks the plan in pure open loop (β stays 0 until it is
    /// exhausted); `0` hands over to the LQR one sample after the last response.
    pub time_constant_samples: f64,
}

impl GradualConfig {
    /// Default of [`GradualConfig::time_constant_samples`]: 32 samples, chosen by
    /// measurement (`cargo bench -p controller-fmu --bench gradual_shift`): on the
    /// paper's example with model error (`paper-example-model-error` from (3.0, 0.15),
    /// cloud lost after the first answer, N = 10) the LQR alone leaves the state bounds by
    /// 0.18, pure open loop keeps them but drifts 0.33 from the closed-loop path, and the
    /// gradual shift keeps them from τ = 16 on (τ = 4: 0.087 over, τ = 8: 0.057 over;
    /// τ = 16 and 32 inside by 0.0017 and 0.0020, drifting 0.030 and 0.080 from the
    /// closed-loop path). With an input disturbance of ±0.1 instead (same bench) even the
    /// connected loop leaves the bounds, by 0.046: τ = 32 by no more than that, τ = 16 by
    /// 0.071. 32 is the shortest τ that holds in both cases. A short τ hands over to the
    /// LQR while the state is still outside the region where the LQR is safe
    /// (`controller-fmu/tests/gradual_shift.rs` pins the model-error figures).
    pub const DEFAULT_TIME_CONSTANT_SAMPLES: f64 = 32.0;

    /// Pure open loop: the plan is followed unchanged until it is exhausted.
    pub const OPEN_LOOP: GradualConfig = GradualConfig {
        time_constant_samples: f64::INFINITY,
    };

    /// `β(j)`, the LQR weight `j` samples after the plan's first input, in `[0, 1]`.
    #[must_use]
    pub fn beta(&self, j: usize) -> f64 {
        if j == 0 {
            return 0.0;
        }
        let tau = self.time_constant_samples;
        if tau <= 0.0 {
            return 1.0;
        }
        // j is at most a horizon (<= MAX_HORIZON), exact in f64.
        #[allow(clippy::cast_precision_loss)]
        let j = j as f64;
        (1.0 - (-j / tau).exp()).clamp(0.0, 1.0)
    }

    fn check(&self) -> Result<(), ConfigError> {
        let tau = self.time_constant_samples;
        if tau.is_nan() || tau < 0.0 {
            return Err(ConfigError::Value {
                field: "gradual.time_constant_samples",
                value: tau,
                expected: "a number >= 0 (infinity: open loop)",
            });
        }
        Ok(())
    }
}

impl Default for GradualConfig {
    fn default() -> Self {
        Self {
            time_constant_samples: Self::DEFAULT_TIME_CONSTANT_SAMPLES,
        }
    }
}

/// Noise model of the steady-state Kalman observer, used when `C` is not the identity.
///
/// Standard deviations are fractions of each quantity's range, so that the defaults
/// mean the same for any units: process noise `W = diag((process_std_frac · range(x_i))²)`
/// per sample, measurement noise `V = diag((measurement_std_frac · range(y_i))²)`, with
/// `range(x_i) = x_max_i - x_min_i` (2 for an unbounded state) and
/// `range(y_i) = Σ_j |C_ij| range(x_j)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverConfig {
    /// Process noise standard deviation per sample, as a fraction of each state's range.
    pub process_std_frac: f64,
    /// Measurement noise standard deviation, as a fraction of each output's range.
    pub measurement_std_frac: f64,
}

impl ObserverConfig {
    /// Default of [`ObserverConfig::process_std_frac`]: 1 % of the range per sample.
    pub const DEFAULT_PROCESS_STD_FRAC: f64 = 0.01;
    /// Default of [`ObserverConfig::measurement_std_frac`]: 0.1 % of the range (a 1 mm
    /// ball-position sensor on the 1.1 m beam). Trusting the sensors ten times more than
    /// the model makes the unmeasured ball velocity of the ball and beam converge within
    /// a few samples (error dynamics spectral radius about 0.4) instead of the second it
    /// takes with equal weights on every state.
    pub const DEFAULT_MEASUREMENT_STD_FRAC: f64 = 0.001;

    fn check(&self) -> Result<(), ConfigError> {
        for (field, value) in [
            ("observer.process_std_frac", self.process_std_frac),
            ("observer.measurement_std_frac", self.measurement_std_frac),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::Value {
                    field,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            process_std_frac: Self::DEFAULT_PROCESS_STD_FRAC,
            measurement_std_frac: Self::DEFAULT_MEASUREMENT_STD_FRAC,
        }
    }
}

/// Everything that shapes the controller besides the problem's design.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Horizons sent to the cloud every sample, ascending and distinct
    /// ([`parse_horizons`]).
    pub horizons: Vec<u32>,
    /// Which valid result is applied.
    pub selection: Selection,
    /// One request per horizon or one for all.
    pub fanout: Fanout,
    /// Local-mode limit on `|r - x_hat_1|` (paper section V); 0 means none.
    pub setpoint_limit: f64,
    /// Send requests to a cloud node at all.
    pub cloud: bool,
    /// An edge node exists (the edge strategy).
    pub edge: bool,
    /// Copied into the requests' `deadline_ms`.
    pub deadline_ms: f64,
    /// The gradual shift after a lost response.
    pub gradual: GradualConfig,
    /// The observer's noise model (when `C` is not the identity).
    pub observer: ObserverConfig,
    /// Sent as `SolveRequest.problem`, and expected back in every response.
    pub problem_name: String,
    /// Send the design's spec inline (`SolveRequest.spec`, without its simulation-only
    /// `plant` section) instead of `problem_name`, so that a function that has not
    /// loaded the problem solves it all the same and one that has a different problem
    /// under that name cannot answer for it. For problems given as spec files; the
    /// spec's `name` must equal `problem_name` (the function answers with it).
    pub inline_spec: bool,
}

impl Config {
    /// Default of [`Config::deadline_ms`].
    pub const DEFAULT_DEADLINE_MS: f64 = 45.0;
    /// Default horizons, as text.
    pub const DEFAULT_HORIZONS: &str = "6-22";
    /// Default of [`Config::setpoint_limit`]: none.
    pub const DEFAULT_SETPOINT_LIMIT: f64 = 0.0;

    /// A local-only configuration for `problem_name` with the defaults: horizons 6-22,
    /// shortest, per-horizon, no set-point limit, deadline 45 ms.
    #[must_use]
    pub fn new(problem_name: impl Into<String>) -> Self {
        Self {
            // A constant list that parses (tested).
            horizons: parse_horizons(Self::DEFAULT_HORIZONS).unwrap_or_default(),
            selection: Selection::default(),
            fanout: Fanout::default(),
            setpoint_limit: Self::DEFAULT_SETPOINT_LIMIT,
            cloud: false,
            edge: false,
            deadline_ms: Self::DEFAULT_DEADLINE_MS,
            gradual: GradualConfig::default(),
            observer: ObserverConfig::default(),
            problem_name: problem_name.into(),
            inline_spec: false,
        }
    }

    /// Checks every field; the horizons must be ascending, distinct and in
    /// `1..=MAX_HORIZON`.
    ///
    /// # Errors
    ///
    /// The first [`ConfigError`] found.
    pub fn check(&self) -> Result<(), ConfigError> {
        let text = || {
            self.horizons
                .iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(",")
        };
        if self.horizons.is_empty() {
            return Err(ConfigError::Horizons {
                text: String::new(),
                message: "at least one horizon is needed".to_owned(),
            });
        }
        if self.horizons.len() > MAX_HORIZONS {
            return Err(ConfigError::Horizons {
                text: text(),
                message: format!("{} horizons, at most {MAX_HORIZONS}", self.horizons.len()),
            });
        }
        if let Some(&bad) = self.horizons.iter().find(|&&h| h == 0 || h > MAX_HORIZON) {
            return Err(ConfigError::Horizons {
                text: text(),
                message: format!("horizon {bad} is outside 1..={MAX_HORIZON}"),
            });
        }
        if self.horizons.windows(2).any(|w| w[0] >= w[1]) {
            return Err(ConfigError::Horizons {
                text: text(),
                message: "horizons must be ascending and distinct".to_owned(),
            });
        }
        if !(self.setpoint_limit.is_finite() && self.setpoint_limit >= 0.0) {
            return Err(ConfigError::Value {
                field: "setpoint_limit",
                value: self.setpoint_limit,
                expected: "a finite number >= 0 (0 = none)",
            });
        }
        if !(self.deadline_ms.is_finite() && self.deadline_ms >= 0.0) {
            return Err(ConfigError::Value {
                field: "deadline_ms",
                value: self.deadline_ms,
                expected: "a finite number >= 0",
            });
        }
        if (self.cloud || self.edge) && self.problem_name.trim().is_empty() {
            return Err(ConfigError::Invalid {
                field: "problem_name",
                message: "must name the problem the cloud/edge node solves".to_owned(),
            });
        }
        self.gradual.check()?;
        self.observer.check()
    }
}

impl Default for Config {
    /// [`Config::new`] for the FMU's default problem, `ball-and-beam`.
    fn default() -> Self {
        Self::new("ball-and-beam")
    }
}

/// The controller's settings as a user writes them (the FMU's parameters, a harness
/// scenario's `[controller]` table, read with serde under the same names): text for the
/// lists and choices, numbers for the rest. [`Settings::default`] is the one set of
/// defaults (of every key left out) and [`Settings::to_config`] the one translation into
/// a [`Config`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Horizon list, e.g. `6-22` ([`parse_horizons`]).
    pub horizons: String,
    /// `shortest` or `longest`.
    pub selection: String,
    /// `per-horizon` or `batch`.
    pub fanout: String,
    /// Local-mode limit on `|r - x_hat_1|`; 0 = none.
    pub setpoint_limit: f64,
    /// Copied into the requests' `deadline_ms`.
    pub deadline_ms: f64,
    /// Time constant of the gradual shift in samples (infinity, `inf` in TOML: open loop).
    pub gradual_tau_samples: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            horizons: Config::DEFAULT_HORIZONS.to_owned(),
            selection: Selection::default().as_str().to_owned(),
            fanout: Fanout::default().as_str().to_owned(),
            setpoint_limit: Config::DEFAULT_SETPOINT_LIMIT,
            deadline_ms: Config::DEFAULT_DEADLINE_MS,
            gradual_tau_samples: GradualConfig::DEFAULT_TIME_CONSTANT_SAMPLES,
        }
    }
}

/// A setting that cannot make a [`Config`]: which one, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {source}")]
pub struct SettingsError {
    /// The setting's name (`horizons`, `selection`, ...; `config` for a check of the
    /// whole configuration).
    pub field: &'static str,
    /// What is wrong.
    pub source: ConfigError,
}

impl Settings {
    /// The configuration for `problem_name`, asking a cloud node when `cloud` and an
    /// edge node when `edge`; checked ([`Config::check`]).
    ///
    /// # Errors
    ///
    /// [`SettingsError`] naming the setting.
    pub fn to_config(
        &self,
        problem_name: &str,
        cloud: bool,
        edge: bool,
    ) -> Result<Config, SettingsError> {
        let err = |field: &'static str| move |source: ConfigError| SettingsError { field, source };
        let mut config = Config::new(problem_name);
        config.horizons = parse_horizons(&self.horizons).map_err(err("horizons"))?;
        config.selection = self.selection.parse().map_err(err("selection"))?;
        config.fanout = self.fanout.parse().map_err(err("fanout"))?;
        config.setpoint_limit = self.setpoint_limit;
        config.deadline_ms = self.deadline_ms;
        config.gradual = GradualConfig {
            time_constant_samples: self.gradual_tau_samples,
        };
        config.cloud = cloud;
        config.edge = edge;
        config.check().map_err(err("config"))?;
        Ok(config)
    }
}

/// Parses a horizon list: single horizons and inclusive ranges separated by commas,
/// e.g. `6-22`, `6,8,10` or `6-10,15`. The result is sorted and without repeats.
///
/// # Errors
///
/// [`ConfigError::Horizons`] naming the bad part: empty list, a part that is not a
/// number or range, a reversed range, a horizon outside `1..=MAX_HORIZON`, or more than
/// [`MAX_HORIZONS`] horizons.
pub fn parse_horizons(s: &str) -> Result<Vec<u32>, ConfigError> {
    let err = |message: String| ConfigError::Horizons {
        text: s.to_owned(),
        message,
    };
    let number = |part: &str| -> Result<u32, ConfigError> {
        let h: u32 = part.trim().parse().map_err(|_| {
            err(format!(
                "{:?} is not a horizon (a whole number)",
                part.trim()
            ))
        })?;
        if h == 0 || h > MAX_HORIZON {
            return Err(err(format!("horizon {h} is outside 1..={MAX_HORIZON}")));
        }
        Ok(h)
    };
    let mut horizons = Vec::new();
    for part in s.split(',') {
        if part.trim().is_empty() {
            return Err(err("empty entry".to_owned()));
        }
        if let Some((lo, hi)) = part.split_once('-') {
            let (lo, hi) = (number(lo)?, number(hi)?);
            if lo > hi {
                return Err(err(format!("range {lo}-{hi} is reversed")));
            }
            horizons.extend(lo..=hi);
        } else {
            horizons.push(number(part)?);
        }
        if horizons.len() > MAX_HORIZON as usize {
            break;
        }
    }
    horizons.sort_unstable();
    horizons.dedup();
    if horizons.len() > MAX_HORIZONS {
        return Err(err(format!(
            "{} horizons, at most {MAX_HORIZONS}",
            horizons.len()
        )));
    }
    Ok(horizons)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_settings_make_the_default_config() {
        let config = Settings::default().to_config("p", false, false).unwrap();
        assert_eq!(config, Config::new("p"));
        assert_eq!(config.horizons, (6..=22).collect::<Vec<u32>>());
        let bad = Settings {
            fanout: "parallel".into(),
            ..Settings::default()
        };
        let e = bad.to_config("p", true, false).unwrap_err();
        assert_eq!(e.field, "fanout");
        let bad = Settings {
            deadline_ms: -1.0,
            ..Settings::default()
        };
        assert_eq!(bad.to_config("p", true, false).unwrap_err().field, "config");
    }

    #[test]
    fn horizon_lists_parse() {
        assert_eq!(
            parse_horizons("6-22").unwrap(),
            (6..=22).collect::<Vec<_>>()
        );
        assert_eq!(parse_horizons("6,8,10").unwrap(), vec![6, 8, 10]);
        assert_eq!(
            parse_horizons(" 6-10, 15 ").unwrap(),
            vec![6, 7, 8, 9, 10, 15]
        );
        assert_eq!(parse_horizons("10,6,8-9,6").unwrap(), vec![6, 8, 9, 10]);
        assert_eq!(parse_horizons("7").unwrap(), vec![7]);
    }

    #[test]
    fn bad_horizon_lists_name_the_problem() {
        for (text, needle) in [
            ("", "empty entry"),
            ("6,,8", "empty entry"),
            ("six", "\"six\" is not a horizon"),
            ("0-5", "horizon 0 is outside"),
            ("10-6", "range 10-6 is reversed"),
            ("1-201", "horizon 201 is outside"),
            ("1-65", "65 horizons, at most 64"),
            ("-5", "\"\" is not a horizon"),
            ("5.5", "\"5.5\" is not a horizon"),
        ] {
            let message = parse_horizons(text).unwrap_err().to_string();
            assert!(message.contains(needle), "{text:?}: {message}");
            assert!(message.starts_with("horizons "), "{message}");
        }
    }

    #[test]
    fn selection_and_fanout_parse_their_spellings_only() {
        assert_eq!(
            "shortest".parse::<Selection>().unwrap(),
            Selection::Shortest
        );
        assert_eq!("longest".parse::<Selection>().unwrap(), Selection::Longest);
        assert!("Shortest".parse::<Selection>().is_err());
        assert_eq!("per-horizon".parse::<Fanout>().unwrap(), Fanout::PerHorizon);
        assert_eq!("batch".parse::<Fanout>().unwrap(), Fanout::Batch);
        let err = "parallel".parse::<Fanout>().unwrap_err().to_string();
        assert!(err.contains("\"parallel\""), "{err}");
        for s in [Selection::Shortest, Selection::Longest] {
            assert_eq!(s.to_string().parse::<Selection>().unwrap(), s);
        }
        for f in [Fanout::PerHorizon, Fanout::Batch] {
            assert_eq!(f.to_string().parse::<Fanout>().unwrap(), f);
        }
    }

    #[test]
    fn beta_rises_from_zero_to_one() {
        let g = GradualConfig::default();
        assert_eq!(g.beta(0), 0.0);
        let mut last = 0.0;
        for j in 1..50 {
            let b = g.beta(j);
            assert!(b > last && b < 1.0, "beta({j}) = {b}");
            last = b;
        }
        assert!((g.beta(32) - (1.0 - (-1.0f64).exp())).abs() < 1e-15);
        assert_eq!(GradualConfig::OPEN_LOOP.beta(10), 0.0);
        let immediate = GradualConfig {
            time_constant_samples: 0.0,
        };
        assert_eq!(immediate.beta(0), 0.0);
        assert_eq!(immediate.beta(1), 1.0);
    }

    #[test]
    fn config_check_rejects_bad_fields() {
        assert!(Config::new("ball-and-beam").check().is_ok());
        let cases: Vec<(Config, &str)> = vec![
            (
                Config {
                    horizons: vec![],
                    ..Config::new("p")
                },
                "at least one horizon",
            ),
            (
                Config {
                    horizons: vec![8, 6],
                    ..Config::new("p")
                },
                "ascending",
            ),
            (
                Config {
                    setpoint_limit: -0.1,
                    ..Config::new("p")
                },
                "setpoint_limit",
            ),
            (
                Config {
                    deadline_ms: f64::NAN,
                    ..Config::new("p")
                },
                "deadline_ms",
            ),
            (
                Config {
                    cloud: true,
                    ..Config::new(" ")
                },
                "problem_name",
            ),
            (
                Config {
                    gradual: GradualConfig {
                        time_constant_samples: -1.0,
                    },
                    ..Config::new("p")
                },
                "gradual.time_constant_samples",
            ),
            (
                Config {
                    observer: ObserverConfig {
                        measurement_std_frac: 0.0,
                        ..ObserverConfig::default()
                    },
                    ..Config::new("p")
                },
                "observer.measurement_std_frac",
            ),
        ];
        for (config, needle) in cases {
            let message = config.check().unwrap_err().to_string();
            assert!(message.contains(needle), "{needle}: {message}");
        }
    }
}
