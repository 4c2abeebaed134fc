//! The one variable table of an FMU, made for the dimensions (and names) of its spec.
//!
//! `modelDescription.xml`, `fmi2Get*`/`fmi2Set*` and the FMU's documentation all read
//! this table; nothing else lists the variables. The value reference of a
//! variable is its index in the table, so a lookup is an index, and value references
//! are unique across all types.
//!
//! The documentation of the default FMU's variables below is generated from this table
//! ([`variables_markdown`](super::package::variables_markdown), committed as
//! `controller-fmu/docs/variables.md`; `fmu-package --problem SPEC --variables-md`
//! prints it for any spec), and a test checks it against the packaged
//! `modelDescription.xml`.
//!
#![doc = include_str!("../../docs/variables.md")]

use std::fmt;

use plant_model::ProblemSpec;

use crate::core::{Config, Fanout, Selection};

/// The `problem` parameter's start value: the spec inside the FMU (its
/// `resources/` folder holds it as `problem.json`, see `resource.rs`).
pub const RESOURCE_PROBLEM: &str = "resources/problem.json";

/// Sizes the table is built for: states `n`, control inputs `m` and measured outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Number of states `n` (`x_hat[1..n]`).
    pub states: usize,
    /// Number of control inputs `m` (`u[1..m]`).
    pub inputs: usize,
    /// Number of measured outputs, the rows of `C` (`y[1..p]`).
    pub outputs: usize,
}

impl fmt::Display for Dims {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let count = |n: usize, what: &str| {
            if n == 1 {
                format!("1 {what}")
            } else {
                format!("{n} {what}s")
            }
        };
        write!(
            f,
            "{}, {} and {}",
            count(self.states, "state"),
            count(self.outputs, "measured output"),
            count(self.inputs, "control input")
        )
    }
}

/// FMI base type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// `fmi2Real`.
    Real,
    /// `fmi2Integer`.
    Integer,
    /// `fmi2String`.
    String,
}

impl VarType {
    /// The XML element name (`Real`, `Integer`, `String`).
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            VarType::Real => "Real",
            VarType::Integer => "Integer",
            VarType::String => "String",
        }
    }
}

/// FMI causality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// Set before initialization, fixed afterwards.
    Parameter,
    /// Set by the master before every step.
    Input,
    /// Computed by the FMU.
    Output,
}

impl Causality {
    /// The XML attribute value.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Causality::Parameter => "parameter",
            Causality::Input => "input",
            Causality::Output => "output",
        }
    }
}

/// FMI variability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// Fixed after initialization (every parameter).
    Fixed,
    /// Changes only at communication points (every output: the controller is sampled).
    Discrete,
    /// May change continuously (the measured plant outputs and the set-point).
    Continuous,
}

impl Variability {
    /// The XML attribute value.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Variability::Fixed => "fixed",
            Variability::Discrete => "discrete",
            Variability::Continuous => "continuous",
        }
    }
}

/// A start value (parameters and outputs have `initial="exact"`; inputs need one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// Of a Real variable.
    Real(f64),
    /// Of an Integer variable.
    Integer(i32),
    /// Of a String variable.
    String(&'static str),
}

impl Start {
    /// The XML `start` attribute value.
    #[must_use]
    pub fn to_xml_value(&self) -> String {
        match self {
            Start::Real(x) => format_real(*x),
            Start::Integer(i) => i.to_string(),
            Start::String(s) => (*s).to_owned(),
        }
    }
}

/// The shortest decimal that reads back as `x` (`45`, `0.05`, `1e-7`).
fn format_real(x: f64) -> String {
    format!("{x}")
}

/// A parameter of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Param {
    /// `problem`: the spec inside the FMU, a catalog name or path to a spec file.
    Problem,
    /// `cloud_url`: base URL of the MPC function; empty = local LQR only.
    CloudUrl,
    /// `edge_url`: base URL of an edge node; empty = none.
    EdgeUrl,
    /// `horizons`: e.g. `6-22`.
    Horizons,
    /// `deadline_ms`: wall-time budget of one step for the answers, in milliseconds.
    DeadlineMs,
    /// `selection`: `shortest` or `longest`.
    Selection,
    /// `fanout`: `per-horizon` or `batch`.
    Fanout,
    /// `setpoint_limit`: local-mode limit on `|r - x_hat_1|`, 0 = none.
    SetpointLimit,
    /// `api_key`: sent to the function, empty = none.
    ApiKey,
}

impl Param {
    /// Every parameter, in table order.
    pub const ALL: [Param; 9] = [
        Param::Problem,
        Param::CloudUrl,
        Param::EdgeUrl,
        Param::Horizons,
        Param::DeadlineMs,
        Param::Selection,
        Param::Fanout,
        Param::SetpointLimit,
        Param::ApiKey,
    ];

    /// The variable name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Param::Problem => "problem",
            Param::CloudUrl => "cloud_url",
            Param::EdgeUrl => "edge_url",
            Param::Horizons => "horizons",
            Param::DeadlineMs => "deadline_ms",
            Param::Selection => "selection",
            Param::Fanout => "fanout",
            Param::SetpointLimit => "setpoint_limit",
            Param::ApiKey => "api_key",
        }
    }

    /// The start value: the controller's defaults ([`crate::core::Settings`]), and the
    /// spec inside the FMU for `problem`.
    #[must_use]
    pub fn start(self) -> Start {
        match self {
            Param::Problem => Start::String(RESOURCE_PROBLEM),
            Param::CloudUrl | Param::EdgeUrl | Param::ApiKey => Start::String(""),
            Param::Horizons => Start::String(Config::DEFAULT_HORIZONS),
            Param::DeadlineMs => Start::Real(Config::DEFAULT_DEADLINE_MS),
            Param::Selection => Start::String(Selection::default().as_str()),
            Param::Fanout => Start::String(Fanout::default().as_str()),
            Param::SetpointLimit => Start::Real(Config::DEFAULT_SETPOINT_LIMIT),
        }
    }

    fn description(self) -> &'static str {
        match self {
            Param::Problem => {
                "Control problem: resources/problem.json (the spec this FMU is made for), \
                 a catalog name (paper-example, paper-example-model-error, ball-and-beam, \
                 ball-and-beam-nonlinear) or \
                 the path of a JSON/TOML spec file with the dimensions of this FMU"
            }
            Param::CloudUrl => {
                "Base URL of the MPC function, e.g. http://127.0.0.1:8080; empty = local LQR only"
            }
            Param::EdgeUrl => "Base URL of an edge MPC node; empty = none",
            Param::Horizons => "MPC horizons asked for every sample, e.g. 6-22, 6,8,10 or 6-10,15",
            Param::DeadlineMs => {
                "Wall-time budget in milliseconds that fmi2DoStep waits for MPC answers \
                 (also sent as the requests' deadline_ms)"
            }
            Param::Selection => "Which optimal horizon is applied: shortest or longest",
            Param::Fanout => {
                "per-horizon (one request per horizon, in parallel) or batch (one request \
                 with every horizon)"
            }
            Param::SetpointLimit => {
                "Local-mode limit on |r - x_hat[1]| (paper section V), in the unit of the \
                 first state; 0 = none"
            }
            Param::ApiKey => "API key sent to the MPC function; empty = none",
        }
    }
}

/// What a value reference stands for inside the instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    /// A parameter.
    Param(Param),
    /// Measured output `y[i + 1]`.
    Y(usize),
    /// Set-point of the first state.
    R,
    /// Control signal `u[j + 1]`.
    U(usize),
    /// Operating mode (0 local, 1 assisted, 2 transition).
    Mode,
    /// Horizon in use (0 when none).
    Horizon,
    /// LQR weight of the gradual shift.
    Beta,
    /// Estimated state `x_hat[i + 1]`.
    XHat(usize),
}

/// One scalar variable of the FMU.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    /// FMI name, structured naming with 1-based indices (`y[1]`).
    pub name: String,
    /// Value reference: the index in the table.
    pub value_reference: u32,
    /// What it stands for.
    pub var: Var,
    /// Base type.
    pub ty: VarType,
    /// Causality.
    pub causality: Causality,
    /// Variability.
    pub variability: Variability,
    /// Start value (`initial="exact"`).
    pub start: Start,
    /// One-line description.
    pub description: String,
}

/// The variables of the FMU, indexed by value reference.
#[derive(Debug, Clone, PartialEq)]
pub struct VariableTable {
    dims: Dims,
    vars: Vec<Variable>,
}

impl VariableTable {
    /// The table for `spec`: its dimensions, and its names in the descriptions.
    #[must_use]
    pub fn for_spec(spec: &ProblemSpec) -> VariableTable {
        let dims = Dims {
            states: spec.states(),
            inputs: spec.inputs(),
            outputs: spec.outputs(),
        };
        let names = &spec.names;
        let named = |text: String, name: Option<&str>| match name {
            Some(name) => format!("{text}: {name}"),
            None => text,
        };
        let mut vars = Vec::new();
        let mut push = |name: String,
                        var: Var,
                        ty: VarType,
                        causality: Causality,
                        variability: Variability,
                        start: Start,
                        description: String| {
            // The table has a few dozen entries; a u32 index cannot overflow.
            let value_reference = u32::try_from(vars.len()).unwrap_or(u32::MAX);
            vars.push(Variable {
                name,
                value_reference,
                var,
                ty,
                causality,
                variability,
                start,
                description,
            });
        };
        for p in Param::ALL {
            let ty = match p.start() {
                Start::Real(_) => VarType::Real,
                Start::Integer(_) => VarType::Integer,
                Start::String(_) => VarType::String,
            };
            push(
                p.name().to_owned(),
                Var::Param(p),
                ty,
                Causality::Parameter,
                Variability::Fixed,
                p.start(),
                p.description().to_owned(),
            );
        }
        for i in 0..dims.outputs {
            push(
                format!("y[{}]", i + 1),
                Var::Y(i),
                VarType::Real,
                Causality::Input,
                Variability::Continuous,
                Start::Real(0.0),
                named(
                    format!(
                        "Measured output {} of the plant (row {} of C)",
                        i + 1,
                        i + 1
                    ),
                    names.output(i),
                ),
            );
        }
        push(
            "r".to_owned(),
            Var::R,
            VarType::Real,
            Causality::Input,
            Variability::Continuous,
            Start::Real(0.0),
            named(
                "Set-point of the first state (the controller completes it into an equilibrium)"
                    .to_owned(),
                names.state(0),
            ),
        );
        for j in 0..dims.inputs {
            push(
                format!("u[{}]", j + 1),
                Var::U(j),
                VarType::Real,
                Causality::Output,
                Variability::Discrete,
                Start::Real(0.0),
                named(
                    format!(
                        "Control signal {} for the next communication interval, within the input bounds",
                        j + 1
                    ),
                    names.input(j),
                ),
            );
        }
        push(
            "mode".to_owned(),
            Var::Mode,
            VarType::Integer,
            Causality::Output,
            Variability::Discrete,
            Start::Integer(0),
            "Operating mode: 0 local LQR, 1 assisted (MPC), 2 transition (gradual shift)"
                .to_owned(),
        );
        push(
            "horizon".to_owned(),
            Var::Horizon,
            VarType::Integer,
            Causality::Output,
            Variability::Discrete,
            Start::Integer(0),
            "MPC horizon in use; 0 when none".to_owned(),
        );
        push(
            "beta".to_owned(),
            Var::Beta,
            VarType::Real,
            Causality::Output,
            Variability::Discrete,
            Start::Real(1.0),
            "LQR weight of the gradual shift: u = beta u_lqr + (1 - beta) u_mpc".to_owned(),
        );
        for i in 0..dims.states {
            push(
                format!("x_hat[{}]", i + 1),
                Var::XHat(i),
                VarType::Real,
                Causality::Output,
                Variability::Discrete,
                Start::Real(0.0),
                named(format!("Estimated state {}", i + 1), names.state(i)),
            );
        }
        VariableTable { dims, vars }
    }

    /// The dimensions the table was built for.
    #[must_use]
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Every variable, in value-reference order.
    #[must_use]
    pub fn variables(&self) -> &[Variable] {
        &self.vars
    }

    /// The variable with value reference `vr`.
    #[must_use]
    pub fn get(&self, vr: u32) -> Option<&Variable> {
        self.vars.get(usize::try_from(vr).ok()?)
    }

    /// The variable named `name`.
    #[must_use]
    pub fn by_name(&self, name: &str) -> Option<&Variable> {
        self.vars.iter().find(|v| v.name == name)
    }

    /// The value reference of the variable named `name`.
    #[must_use]
    pub fn vr(&self, name: &str) -> Option<u32> {
        self.by_name(name).map(|v| v.value_reference)
    }

    /// The value reference of `var`.
    #[must_use]
    pub fn vr_of(&self, var: Var) -> Option<u32> {
        self.vars
            .iter()
            .find(|v| v.var == var)
            .map(|v| v.value_reference)
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use plant_model::catalog;

    use super::*;

    #[test]
    fn the_problem_parameter_names_every_catalog_problem() {
        let text = Param::Problem.description();
        for name in catalog::NAMES {
            assert!(
                text.contains(&format!(" {name},"))
                    || text.contains(&format!("({name},"))
                    || text.contains(&format!(" {name})")),
                "{name} missing from {text:?}"
            );
        }
    }

    fn ball_and_beam() -> VariableTable {
        VariableTable::for_spec(&catalog::get("ball-and-beam").unwrap())
    }

    #[test]
    fn dims_and_names_are_the_specs() {
        let spec = catalog::get("paper-example").unwrap();
        let table = VariableTable::for_spec(&spec);
        assert_eq!(
            table.dims(),
            Dims {
                states: 2,
                inputs: 1,
                outputs: 2
            }
        );
        assert!(table.vr("x_hat[2]").is_some() && table.vr("x_hat[3]").is_none());
        let table = ball_and_beam();
        let desc = |name: &str| table.by_name(name).unwrap().description.clone();
        assert!(
            desc("x_hat[3]").ends_with(": beam angle rad"),
            "{}",
            desc("x_hat[3]")
        );
        assert!(desc("y[1]").ends_with(": ball position m"));
        assert!(desc("u[1]").ends_with(": motor voltage V"));
        assert!(
            !VariableTable::for_spec(&spec)
                .by_name("x_hat[1]")
                .unwrap()
                .description
                .contains(':')
        );
    }

    #[test]
    fn names_in_order_with_unique_value_references() {
        let table = ball_and_beam();
        let names: Vec<&str> = table.variables().iter().map(|v| v.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "problem",
                "cloud_url",
                "edge_url",
                "horizons",
                "deadline_ms",
                "selection",
                "fanout",
                "setpoint_limit",
                "api_key",
                "y[1]",
                "y[2]",
                "r",
                "u[1]",
                "mode",
                "horizon",
                "beta",
                "x_hat[1]",
                "x_hat[2]",
                "x_hat[3]",
            ]
        );
        let vrs: HashSet<u32> = table
            .variables()
            .iter()
            .map(|v| v.value_reference)
            .collect();
        assert_eq!(vrs.len(), table.variables().len());
        for (i, v) in table.variables().iter().enumerate() {
            assert_eq!(v.value_reference as usize, i);
            assert_eq!(table.get(v.value_reference), Some(v));
            assert_eq!(table.vr_of(v.var), Some(v.value_reference));
        }
        assert!(table.get(u32::try_from(names.len()).unwrap()).is_none());
        assert!(table.get(u32::MAX).is_none());
    }

    #[test]
    fn types_and_defaults() {
        let table = ball_and_beam();
        let check = |name: &str, ty: VarType, causality: Causality, start: Start| {
            let v = table.by_name(name).unwrap();
            assert_eq!(
                (v.ty, v.causality, v.start),
                (ty, causality, start),
                "{name}"
            );
        };
        use Causality::{Input, Output, Parameter};
        check(
            "problem",
            VarType::String,
            Parameter,
            Start::String("resources/problem.json"),
        );
        check("cloud_url", VarType::String, Parameter, Start::String(""));
        check("edge_url", VarType::String, Parameter, Start::String(""));
        check(
            "horizons",
            VarType::String,
            Parameter,
            Start::String("6-22"),
        );
        check("deadline_ms", VarType::Real, Parameter, Start::Real(45.0));
        check(
            "selection",
            VarType::String,
            Parameter,
            Start::String("shortest"),
        );
        check(
            "fanout",
            VarType::String,
            Parameter,
            Start::String("per-horizon"),
        );
        check("setpoint_limit", VarType::Real, Parameter, Start::Real(0.0));
        check("api_key", VarType::String, Parameter, Start::String(""));
        check("y[2]", VarType::Real, Input, Start::Real(0.0));
        check("r", VarType::Real, Input, Start::Real(0.0));
        check("u[1]", VarType::Real, Output, Start::Real(0.0));
        check("mode", VarType::Integer, Output, Start::Integer(0));
        check("horizon", VarType::Integer, Output, Start::Integer(0));
        check("beta", VarType::Real, Output, Start::Real(1.0));
        check("x_hat[3]", VarType::Real, Output, Start::Real(0.0));
    }

    #[test]
    fn other_dimensions_change_the_indexed_variables_only() {
        let spec = plant_model::ProblemSpec::from_json(
            r#"{"name": "two-inputs", "dt": 0.1, "A": [[1, 0.1], [0, 1]],
                "B": [[0.1, 0], [0, 0.1]], "C": [[1, 0]], "Q": [[1, 0], [0, 1]],
                "R": [[1, 0], [0, 1]]}"#,
        )
        .unwrap();
        let table = VariableTable::for_spec(&spec);
        assert!(table.by_name("y[1]").is_some() && table.by_name("y[2]").is_none());
        assert!(table.by_name("u[2]").is_some());
        assert!(table.by_name("x_hat[2]").is_some() && table.by_name("x_hat[3]").is_none());
        assert_eq!(table.variables().len(), 9 + 1 + 1 + 2 + 3 + 2);
    }

    #[test]
    fn dims_read_as_english() {
        assert_eq!(
            ball_and_beam().dims().to_string(),
            "3 states, 2 measured outputs and 1 control input"
        );
    }

    #[test]
    fn real_starts_are_written_exactly() {
        assert_eq!(Start::Real(45.0).to_xml_value(), "45");
        assert_eq!(Start::Real(0.05).to_xml_value(), "0.05");
        assert_eq!(Start::Real(-0.0).to_xml_value(), "-0");
        assert_eq!(Start::Integer(-3).to_xml_value(), "-3");
    }
}
