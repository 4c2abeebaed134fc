//! Scenarios: plant, problem, reference schedule, controller configuration, nodes and
//! duration, as TOML files. The paper's eight (section VI) and the three of
//! its section IV.E example are built in; their files are in `harness/scenarios/`.
//!
//! ```toml
//! name = "assisted-badnet-b"
//! description = "Fig. 5-IV blue"
//! problem = "ball-and-beam"        # catalog name or spec file (relative to this file)
//! duration_s = 12.0
//! # seed = 7                       # default seed of `harness run` (--seed wins)
//!
//! [plant]                          # all optional
//! # problem = "..."                # true plant; default: `problem` (with its `plant` override)
//! x0 = [0.0, 0.0, 0.0]             # default: the origin
//! noise_std = []                   # per measured output
//! input_disturbance = []           # constant, per input
//! input_noise_std = []             # white, per input
//! # fmu = "plant.fmu"              # an FMI 2.0 Co-Simulation FMU as the true plant
//! #                                # (relative to this file; see `plant_fmu`), with
//! # step_s = 0.01                  # its communication step (default: the spec's dt),
//! # inputs = ["u[1]"]              # variables (default: the spec's names, else u[j],
//! # outputs = ["y[1]", "y[2]"]     # y[i], x[i]; states optional), and start values:
//! # states = ["x[1]", "x[2]", "x[3]"]
//! # start = { "x0[1]" = 0.1 }
//!
//! [reference]                      # set-point of the first state
//! initial = 0.0
//! steps = [{ t_s = 0.5, value = 0.52 }, { t_s = 4.0, value = -0.52 }]
//!
//! [controller]                     # all optional; defaults as the FMU's
//! horizons = "6-22"
//! selection = "shortest"           # or "longest"
//! fanout = "per-horizon"           # or "batch"
//! setpoint_limit = 0.4             # 0 = none
//! deadline_ms = 45.0               # copied into the requests
//! gradual_tau_samples = 4.0        # inf = open loop
//!
//! [timing]
//! # accept_ms = 50.0               # a response counts if it arrives within this of its
//!                                  # request (default and maximum: the sample period)
//!
//! [cloud]                          # absent: no cloud; see `node::NodeConfig`
//! latency = { kind = "lognormal", offset_ms = 14.0, mu = 4.0, sigma = 0.5 }
//! exec = { kind = "paper" }
//! request_loss = 0.0
//! response_loss = 0.0
//! cold_start = { probability = 0.01, extra_ms = 250.0 }
//! outages = [{ start_s = 3.2, end_s = 5.0 }]
//! # wrong answers per invocation (see `wrong::WrongAnswers`; all default 0):
//! # wrong_answers = { bound = 0.05, lying_states = 0.05, no_terminal = 0.05,
//! #                   skewed_model = 0.05, skew_gain = 1.3 }
//!
//! [edge]                           # absent: no edge node
//! latency = { kind = "fixed", ms = 40.0 }
//! ```

use std::path::{Path, PathBuf};

use controller_fmu::core::{Config, Settings};
use serde::{Deserialize, Serialize};

use crate::node::NodeConfig;

/// The paper's scenarios, in the order of Table I and Fig. 5.
pub const PAPER_SCENARIOS: [&str; 8] = [
    "lqr-full",
    "lqr-limited",
    "assisted-longest",
    "assisted-shortest",
    "assisted-netdown",
    "assisted-lambda-a",
    "assisted-badnet-b",
    "assisted-badnet-b-edge",
];

/// Scenarios beyond the paper that `harness paper` runs after its eight, each with a
/// row of its own in the report: a wrong cloud ([`crate::wrong`]).
pub const EXTRA_SCENARIOS: [&str; 1] = ["assisted-wrong-cloud"];

/// Scenarios on the ball and beam's nonlinear physics (`ball-and-beam-nonlinear`), which
/// `harness paper` runs in a section of their own beside the paper's.
pub const NONLINEAR_SCENARIOS: [&str; 5] = [
    "nonlinear-lqr-limited",
    "nonlinear-assisted-linear-mpc",
    "nonlinear-assisted-shortest",
    "nonlinear-assisted-badnet-b",
    "nonlinear-assisted-wrong-cloud",
];

/// The section IV.E connection-loss scenarios (Fig. openloop and finale).
pub const EXAMPLE_SCENARIOS: [&str; 3] =
    ["example-continuous", "example-gradual", "example-open-loop"];

const BUILTIN: [(&str, &str); 17] = [
    ("lqr-full", include_str!("../scenarios/lqr-full.toml")),
    ("lqr-limited", include_str!("../scenarios/lqr-limited.toml")),
    (
        "assisted-longest",
        include_str!("../scenarios/assisted-longest.toml"),
    ),
    (
        "assisted-shortest",
        include_str!("../scenarios/assisted-shortest.toml"),
    ),
    (
        "assisted-netdown",
        include_str!("../scenarios/assisted-netdown.toml"),
    ),
    (
        "assisted-lambda-a",
        include_str!("../scenarios/assisted-lambda-a.toml"),
    ),
    (
        "assisted-badnet-b",
        include_str!("../scenarios/assisted-badnet-b.toml"),
    ),
    (
        "assisted-badnet-b-edge",
        include_str!("../scenarios/assisted-badnet-b-edge.toml"),
    ),
    (
        "assisted-wrong-cloud",
        include_str!("../scenarios/assisted-wrong-cloud.toml"),
    ),
    (
        "example-continuous",
        include_str!("../scenarios/example-continuous.toml"),
    ),
    (
        "example-gradual",
        include_str!("../scenarios/example-gradual.toml"),
    ),
    (
        "example-open-loop",
        include_str!("../scenarios/example-open-loop.toml"),
    ),
    (
        "nonlinear-lqr-limited",
        include_str!("../scenarios/nonlinear-lqr-limited.toml"),
    ),
    (
        "nonlinear-assisted-linear-mpc",
        include_str!("../scenarios/nonlinear-assisted-linear-mpc.toml"),
    ),
    (
        "nonlinear-assisted-shortest",
        include_str!("../scenarios/nonlinear-assisted-shortest.toml"),
    ),
    (
        "nonlinear-assisted-badnet-b",
        include_str!("../scenarios/nonlinear-assisted-badnet-b.toml"),
    ),
    (
        "nonlinear-assisted-wrong-cloud",
        include_str!("../scenarios/nonlinear-assisted-wrong-cloud.toml"),
    ),
];

/// The TOML text of a built-in scenario.
pub fn builtin_text(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of every built-in scenario.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

/// The `[plant]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// The true plant's problem (default: the scenario's `problem`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
    /// Initial state (default: the origin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x0: Option<Vec<f64>>,
    /// Measurement noise standard deviation per output.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub noise_std: Vec<f64>,
    /// Constant input disturbance per input.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub input_disturbance: Vec<f64>,
    /// White input disturbance standard deviation per input.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub input_noise_std: Vec<f64>,
    /// A plant FMU as the true plant (FMI 2.0 Co-Simulation), relative to the scenario
    /// file; see [`crate::plant_fmu`]. Excludes `problem` and `x0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fmu: Option<String>,
    /// The FMU's communication step, s (default: the spec's `dt`; must divide it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_s: Option<f64>,
    /// The FMU's variables for the spec's inputs (default: `input_names`, else `u[j]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<Vec<String>>,
    /// The FMU's variables for the measured outputs (default: `output_names`, else `y[i]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outputs: Option<Vec<String>>,
    /// The FMU's variables for the true states (default: `state_names`, else `x[i]`,
    /// when the FMU has all of them; else the outputs stand in for the states).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub states: Option<Vec<String>>,
    /// Start values of the FMU's variables (parameters, initial states), by name.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub start: std::collections::BTreeMap<String, f64>,
}

/// One reference step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// When, s.
    pub t_s: f64,
    /// New set-point of the first state.
    pub value: f64,
}

/// The `[reference]` table: a piecewise-constant set-point of the first state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSection {
    /// Set-point before the first step.
    #[serde(default)]
    pub initial: f64,
    /// Steps, in time order.
    #[serde(default)]
    pub steps: Vec<Step>,
}

impl ReferenceSection {
    /// The set-point in force at `t_s` (a step at exactly `t_s` is in force).
    pub fn at(&self, t_s: f64) -> f64 {
        // Steps are compared on a 1 ns grid so that 0.5 s and 10 x 0.05 s agree.
        let t_ns = (t_s * 1e9).round();
        self.steps
            .iter()
            .rev()
            .find(|s| (s.t_s * 1e9).round() <= t_ns)
            .map_or(self.initial, |s| s.value)
    }
}

/// The `[timing]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingSection {
    /// Acceptance window of a response after its request, ms (default: the period).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accept_ms: Option<f64>,
}

/// A scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Name, used in file names and tables.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// The controller's problem: catalog name or spec file.
    pub problem: String,
    /// Simulated time, s (samples at 0, dt, ..., duration).
    pub duration_s: f64,
    /// Default seed of `harness run`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The true plant.
    #[serde(default)]
    pub plant: PlantSection,
    /// The set-point schedule.
    #[serde(default)]
    pub reference: ReferenceSection,
    /// The `[controller]` table: the controller's [`Settings`], the same the FMU's
    /// parameters stand for; a key left out takes [`Settings::default`].
    #[serde(default)]
    pub controller: Settings,
    /// Response acceptance.
    #[serde(default)]
    pub timing: TimingSection,
    /// The cloud node (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloud: Option<NodeConfig>,
    /// The edge node (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge: Option<NodeConfig>,
}

/// Why a scenario cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Neither a built-in name nor a readable file.
    #[error("unknown scenario {name:?}: not a built-in ({known}) and no such file")]
    Unknown {
        /// What was asked for.
        name: String,
        /// The built-in names.
        known: String,
    },
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {message}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        message: String,
    },
    /// Not valid TOML or wrong shape.
    #[error("scenario {source_name}: {message}")]
    Parse {
        /// File or built-in name.
        source_name: String,
        /// The parser's message (naming the key).
        message: String,
    },
    /// A field with a bad value.
    #[error("scenario {scenario:?}: {field}: {message}")]
    Field {
        /// The scenario's name.
        scenario: String,
        /// The field, e.g. `controller.horizons`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// A parsed scenario, with where relative paths in it are resolved from.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The document.
    pub file: ScenarioFile,
    /// The TOML table it was parsed from (for sweeps, which override fields).
    pub table: toml::Table,
    /// Directory of the file (the working directory for built-ins).
    pub base_dir: PathBuf,
}

impl Scenario {
    /// A built-in scenario by name.
    pub fn builtin(name: &str) -> Option<Scenario> {
        let text = BUILTIN.iter().find(|(n, _)| *n == name)?.1;
        // Built-ins are valid by construction (tested).
        Scenario::from_toml(text, name, Path::new(".")).ok()
    }

    /// A built-in name, or a path to a scenario TOML file.
    pub fn resolve(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        if let Some(s) = Scenario::builtin(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
            let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
            let base = if base.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                base
            };
            return Scenario::from_toml(&text, &path.display().to_string(), &base);
        }
        Err(ScenarioError::Unknown {
            name: name_or_path.to_string(),
            known: builtin_names().join(", "),
        })
    }

    /// Parses and checks a scenario document.
    pub fn from_toml(
        text: &str,
        source_name: &str,
        base_dir: &Path,
    ) -> Result<Scenario, ScenarioError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            source_name: source_name.to_string(),
            message: flatten(&e.to_string()),
        })?;
        Scenario::from_table(table, source_name, base_dir)
    }

    /// Checks a scenario given as a TOML table.
    pub fn from_table(
        table: toml::Table,
        source_name: &str,
        base_dir: &Path,
    ) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile = ScenarioFile::deserialize(toml::Value::Table(table.clone()))
            .map_err(|e| ScenarioError::Parse {
                source_name: source_name.to_string(),
                message: flatten(&e.to_string()),
            })?;
        let scenario = Scenario {
            file,
            table,
            base_dir: base_dir.to_path_buf(),
        };
        scenario.check()?;
        Ok(scenario)
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        &self.file.name
    }

    fn field(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError::Field {
            scenario: self.file.name.clone(),
            field: field.to_string(),
            message: message.into(),
        }
    }

    fn check(&self) -> Result<(), ScenarioError> {
        let f = &self.file;
        if f.name.trim().is_empty()
            || !f
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        {
            return Err(self.field(
                "name",
                "must be non-empty and use only letters, digits, '-', '_' and '.' (it names files)",
            ));
        }
        if !(f.duration_s.is_finite() && f.duration_s > 0.0 && f.duration_s <= 86_400.0) {
            return Err(self.field(
                "duration_s",
                format!("must be in (0, 86400] seconds, got {}", f.duration_s),
            ));
        }
        if !f.reference.initial.is_finite() {
            return Err(self.field("reference.initial", "must be finite"));
        }
        for (i, s) in f.reference.steps.iter().enumerate() {
            if !(s.t_s.is_finite() && s.t_s >= 0.0 && s.value.is_finite()) {
                return Err(self.field(
                    &format!("reference.steps[{i}]"),
                    "t_s must be finite and >= 0, value finite",
                ));
            }
            if i > 0 && s.t_s <= f.reference.steps[i - 1].t_s {
                return Err(self.field(
                    &format!("reference.steps[{i}]"),
                    "steps must be in increasing time order",
                ));
            }
        }
        if let Some(a) = f.timing.accept_ms {
            if !(a.is_finite() && a >= 0.0) {
                return Err(self.field(
                    "timing.accept_ms",
                    format!("must be a finite number >= 0, got {a}"),
                ));
            }
        }
        self.controller_config("check")?;
        for (name, node) in [("cloud", &f.cloud), ("edge", &f.edge)] {
            if let Some(node) = node {
                node.prepare(&self.base_dir)
                    .map_err(|e| self.field(name, e.to_string()))?;
            }
        }
        Ok(())
    }

    /// The controller configuration, with `problem_name` as the function knows it.
    pub fn controller_config(&self, problem_name: &str) -> Result<Config, ScenarioError> {
        self.file
            .controller
            .to_config(
                problem_name,
                self.file.cloud.is_some(),
                self.file.edge.is_some(),
            )
            .map_err(|e| match e.field {
                "horizons" => self.field("controller.horizons", e.source.to_string()),
                "selection" => self.field("controller.selection", e.source.to_string()),
                "fanout" => self.field("controller.fanout", e.source.to_string()),
                _ => self.field("controller", e.source.to_string()),
            })
    }

    /// Resolves a problem reference of this scenario: a catalog name as is, a relative
    /// file path against the scenario's directory.
    pub fn resolve_problem_path(&self, problem: &str) -> String {
        if plant_model::catalog::get(problem).is_some() {
            return problem.to_string();
        }
        let p = Path::new(problem);
        if p.is_absolute() {
            problem.to_string()
        } else {
            self.base_dir.join(p).display().to_string()
        }
    }

    /// The same scenario on the nominal plant: its `[plant] problem` replaced by the
    /// controller's problem and its name by `<name>-nominal`. `None` when the scenario
    /// names no plant of its own.
    pub fn on_nominal_plant(&self) -> Result<Option<Scenario>, ScenarioError> {
        let f = &self.file;
        if f.plant.problem.as_ref().is_none_or(|p| *p == f.problem) {
            return Ok(None);
        }
        let text = |s: String| toml::Value::String(s);
        self.with_override("plant.problem", text(f.problem.clone()))?
            .with_override("name", text(format!("{}-nominal", f.name)))?
            .with_override(
                "description",
                text(format!(
                    "{} on the nominal plant: the controller's own model {} as the true plant",
                    f.name, f.problem
                )),
            )
            .map(Some)
    }

    /// A copy with the value at a dotted path (e.g. `cloud.latency.offset_ms`) replaced,
    /// checked again. Missing intermediate tables are created.
    pub fn with_override(&self, path: &str, value: toml::Value) -> Result<Scenario, ScenarioError> {
        let mut table = self.table.clone();
        let keys: Vec<&str> = path.split('.').collect();
        if keys.iter().any(|k| k.trim().is_empty()) {
            return Err(self.field(path, "not a dotted path of keys"));
        }
        let mut cur = &mut table;
        for k in &keys[..keys.len() - 1] {
            let entry = cur
                .entry((*k).to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            cur = entry
                .as_table_mut()
                .ok_or_else(|| self.field(path, format!("{k} is not a table")))?;
        }
        cur.insert(keys[keys.len() - 1].to_string(), value);
        Scenario::from_table(table, &self.file.name, &self.base_dir)
    }
}

fn flatten(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use controller_fmu::core::{Fanout, Selection};

    use super::*;

    #[test]
    fn an_empty_controller_table_takes_the_controllers_defaults() {
        let section: Settings = toml::from_str("").unwrap();
        assert_eq!(section, Settings::default());
        let section: Settings = toml::from_str("setpoint_limit = 0.4").unwrap();
        assert_eq!(section.setpoint_limit, 0.4);
        assert_eq!(section.horizons, Settings::default().horizons);
        assert!(toml::from_str::<Settings>("horizon = \"6-8\"").is_err());
    }

    #[test]
    fn every_builtin_parses_and_names_itself() {
        for (name, _) in BUILTIN {
            let s = Scenario::builtin(name).unwrap_or_else(|| {
                panic!(
                    "{name}: {:?}",
                    Scenario::from_toml(
                        BUILTIN.iter().find(|b| b.0 == name).unwrap().1,
                        name,
                        Path::new(".")
                    )
                )
            });
            assert_eq!(s.name(), name);
        }
        for name in PAPER_SCENARIOS.iter().chain(EXAMPLE_SCENARIOS.iter()) {
            assert!(builtin_names().contains(name));
        }
    }

    #[test]
    fn paper_scenarios_follow_the_paper_setup() {
        for name in PAPER_SCENARIOS {
            let s = Scenario::builtin(name).unwrap();
            assert_eq!(s.file.problem, "ball-and-beam");
            assert_eq!(s.file.duration_s, 12.0);
            let r = &s.file.reference;
            assert_eq!(r.at(0.0), 0.0);
            assert_eq!(r.at(0.45), 0.0);
            assert_eq!(r.at(0.5), 0.52);
            assert_eq!(r.at(10.0 * 0.05), 0.52);
            assert_eq!(r.at(4.0), -0.52);
            assert_eq!(r.at(6.5), 0.52);
            assert_eq!(r.at(9.0), -0.52);
            assert_eq!(r.at(12.0), -0.52);
            let c = s.controller_config("ball-and-beam").unwrap();
            assert_eq!(c.horizons, (6..=22).collect::<Vec<u32>>(), "{name}");
            let assisted = name.starts_with("assisted");
            assert_eq!(c.cloud, assisted, "{name}");
            assert_eq!(c.edge, name == "assisted-badnet-b-edge");
            let limit = if name == "lqr-full" { 0.0 } else { 0.4 };
            assert_eq!(c.setpoint_limit, limit, "{name}");
            if assisted {
                assert_eq!(c.fanout, Fanout::PerHorizon);
                let want = if name == "assisted-longest" {
                    Selection::Longest
                } else {
                    Selection::Shortest
                };
                assert_eq!(c.selection, want);
            }
        }
        let down = Scenario::builtin("assisted-netdown").unwrap();
        let cloud = down.file.cloud.unwrap();
        assert_eq!(cloud.outages.len(), 1);
        assert_eq!(
            (cloud.outages[0].start_s, cloud.outages[0].end_s),
            (3.2, 5.0)
        );
    }

    #[test]
    fn bad_fields_are_named() {
        let base = include_str!("../scenarios/assisted-shortest.toml");
        let cases = [
            (
                "horizons = \"6-22\"",
                "horizons = \"22-6\"",
                "controller.horizons",
            ),
            (
                "selection = \"shortest\"",
                "selection = \"best\"",
                "controller.selection",
            ),
            (
                "fanout = \"per-horizon\"",
                "fanout = \"all\"",
                "controller.fanout",
            ),
            ("duration_s = 12.0", "duration_s = -1.0", "duration_s"),
            (
                "{ t_s = 4.0, value = -0.52 }",
                "{ t_s = 0.1, value = -0.52 }",
                "reference.steps[1]",
            ),
            (
                "kind = \"fixed\", ms = 0.0",
                "kind = \"fixed\", ms = -3.0",
                "cloud",
            ),
            (
                "kind = \"fixed\", ms = 0.0",
                "kind = \"normal\", ms = 3.0",
                "kind",
            ),
            ("name = \"assisted-shortest\"", "name = \"a b\"", "name"),
            (
                "setpoint_limit = 0.4",
                "setpoint_limit = 0.4\nbogus = 1",
                "bogus",
            ),
        ];
        for (from, to, needle) in cases {
            assert!(base.contains(from), "{from}");
            let text = base.replacen(from, to, 1);
            let e = Scenario::from_toml(&text, "t.toml", Path::new(".")).unwrap_err();
            assert!(e.to_string().contains(needle), "{needle}: {e}");
        }
        let e = Scenario::resolve("no-such-scenario").unwrap_err();
        assert!(e.to_string().contains("assisted-badnet-b"), "{e}");
    }

    proptest::proptest! {
        #[test]
        fn reference_is_the_last_step_not_after_t(
            times in proptest::collection::btree_set(0u32..1000, 0..8),
            t in 0u32..1100,
        ) {
            let steps: Vec<Step> = times
                .iter()
                .map(|&ms| Step { t_s: f64::from(ms) / 100.0, value: f64::from(ms) })
                .collect();
            let r = ReferenceSection { initial: -1.0, steps };
            let t_s = f64::from(t) / 100.0;
            let want = times.iter().rev().find(|&&ms| ms <= t).map_or(-1.0, |&ms| f64::from(ms));
            proptest::prop_assert_eq!(r.at(t_s), want);
        }
    }

    #[test]
    fn overrides_change_one_field_and_are_checked() {
        let s = Scenario::builtin("assisted-badnet-b").unwrap();
        let t = s
            .with_override("cloud.latency.offset_ms", toml::Value::Float(20.0))
            .unwrap();
        let cloud = t.file.cloud.unwrap();
        assert!(
            matches!(cloud.latency, crate::latency::LatencyModel::Lognormal(c) if c.offset_ms == 20.0)
        );
        let t = s
            .with_override("cloud.request_loss", toml::Value::Float(0.25))
            .unwrap();
        assert_eq!(t.file.cloud.unwrap().request_loss, 0.25);
        assert!(
            s.with_override("cloud.request_loss", toml::Value::Float(2.0))
                .is_err()
        );
        assert!(
            s.with_override("controller.horizons", toml::Value::String("x".into()))
                .is_err()
        );
        let t = s
            .with_override("controller.horizons", toml::Value::String("6-10".into()))
            .unwrap();
        assert_eq!(
            t.controller_config("p").unwrap().horizons,
            vec![6, 7, 8, 9, 10]
        );
    }
}
