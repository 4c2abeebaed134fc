//! The spec's true plant as an FMI 2.0 Co-Simulation FMU (`fmu-package --plant`): the
//! process the controller FMU of the same spec controls, for a master that couples the
//! two (`controller-fmu/examples/closed_loop.py --plant-fmu`) or the harness's `[plant] fmu`.
//!
//! ```
//! use controller_fmu::fmi::plant::{PlantFmuSpec, PlantInstance};
//! use controller_fmu::fmi::{Component, FmuType, Logger, Status};
//!
//! let fmu = PlantFmuSpec::catalog("ball-and-beam").unwrap();
//! let guid = fmu.guid().to_owned();
//! let vr = |name: &str| fmu.vr(name).unwrap();
//! let (u, x1, y1) = (vr("u[1]"), vr("x[1]"), vr("y[1]"));
//! let x0 = vr("x0[1]");
//! let mut plant = PlantInstance::new("plant", FmuType::CoSimulation, &guid, fmu, Logger::new(None, false))?;
//! assert_eq!(plant.setup_experiment(None, 0.0, None), Status::Ok);
//! assert_eq!(plant.enter_initialization_mode(), Status::Ok);
//! assert_eq!(plant.set_real(&[x0], &[0.1]), Status::Ok); // the ball 10 cm off
//! assert_eq!(plant.exit_initialization_mode(), Status::Ok);
//! assert_eq!(plant.set_real(&[u], &[1.0]), Status::Ok);
//! assert_eq!(plant.do_step(0.0, 0.05, true), Status::Ok);
//! let mut out = [0.0; 2];
//! assert_eq!(plant.get_real(&[x1, y1], &mut out), Status::Ok);
//! assert_eq!(out[0], out[1]); // y[1] measures the ball's position
//! # Ok::<(), controller_fmu::fmi::InstantiateError>(())
//! ```
//!
//! # Semantics
//!
//! `fmi2DoStep(t, h)` advances the spec's true plant (its `plant` section if any, else
//! its model; a nonlinear one by its integrator at
//! [`PLANT_REFINEMENT`](plant_model::plant::PLANT_REFINEMENT) times its sub-steps)
//! over one sample with the input `u` held: the very code the harness's built-in plant
//! runs, so both give the same numbers bit for bit. `h` must equal the spec's `dt`.
//! The input is applied as given, neither saturated nor disturbed (the master, or the
//! harness, does that); it must be finite. The outputs after the step are the state
//! `x(t + h)` and the measured outputs `y = C x(t + h)`, without noise. All are in the
//! spec's coordinates: for a nonlinear spec, deviations from its operating point.
//!
//! # Variables
//!
//! The value reference of a variable is its index in [`PlantFmuSpec::variables`]:
//! `u[1..m]` (inputs), `y[1..p]`, `x[1..n]` (outputs), `x0[1..n]` (parameters, the
//! initial state, default 0). Their descriptions carry the spec's names.
//!
//! # Files
//!
//! * this module: the spec of a plant FMU, its variables and `modelDescription.xml`;
//! * [`instance`]: [`PlantInstance`], what the exported `fmi2*` functions drive for a
//!   plant FMU (the library decides by the resource file: `resources/plant.json`).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use plant_model::{ProblemSpec, catalog};

use super::model_description::{Preamble, attr, preamble};
use super::resource::{SpecFile, guid_for, resource_dir, write_resource};

pub mod instance;

/// The sizes of a plant, e.g. `4 states, 1 input, 2 measured outputs` (singular for 1).
#[must_use]
pub fn plant_dims(spec: &ProblemSpec) -> String {
    let count = |n: usize, what: &str| {
        if n == 1 {
            format!("1 {what}")
        } else {
            format!("{n} {what}s")
        }
    };
    format!(
        "{}, {}, {}",
        count(spec.states(), "state"),
        count(spec.inputs(), "input"),
        count(spec.outputs(), "measured output")
    )
}

pub use instance::PlantInstance;

/// The file name of the spec inside a plant FMU's `resources/` folder; its presence
/// is what makes the library's instance a plant.
pub const RESOURCE_PLANT_FILE: &str = "plant.json";

/// The default `modelIdentifier` of a plant FMU.
pub const PLANT_MODEL_IDENTIFIER: &str = "Plant";

/// What a plant variable is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Input `u[j]`.
    Input(usize),
    /// Measured output `y[i]`.
    Output(usize),
    /// State `x[i]`.
    State(usize),
    /// Initial state `x0[i]`.
    InitialState(usize),
}

/// One variable of a plant FMU.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantVariable {
    /// Its name (`u[1]`).
    pub name: String,
    /// Its role.
    pub role: Role,
    /// Its description, with the spec's name.
    pub description: String,
}

/// The spec of one plant FMU, with its variables and GUID.
#[derive(Debug, Clone)]
pub struct PlantFmuSpec {
    spec: Arc<ProblemSpec>,
    bytes: Vec<u8>,
    variables: Vec<PlantVariable>,
    guid: String,
}

fn named(names: Option<&Vec<String>>, i: usize, what: &str) -> String {
    match names.and_then(|n| n.get(i)) {
        Some(name) => format!("{what} {}: {name}", i + 1),
        None => format!("{what} {}", i + 1),
    }
}

fn variables_of(spec: &ProblemSpec) -> Vec<PlantVariable> {
    let names = &spec.names;
    let mut v = Vec::new();
    for j in 0..spec.inputs() {
        v.push(PlantVariable {
            name: format!("u[{}]", j + 1),
            role: Role::Input(j),
            description: format!(
                "{}, applied as given over each step (not saturated)",
                named(names.inputs.as_ref(), j, "input")
            ),
        });
    }
    for i in 0..spec.outputs() {
        v.push(PlantVariable {
            name: format!("y[{}]", i + 1),
            role: Role::Output(i),
            description: format!(
                "{} (row {} of C times x, no noise)",
                named(names.outputs.as_ref(), i, "measured output"),
                i + 1
            ),
        });
    }
    for i in 0..spec.states() {
        v.push(PlantVariable {
            name: format!("x[{}]", i + 1),
            role: Role::State(i),
            description: named(names.states.as_ref(), i, "state"),
        });
    }
    for i in 0..spec.states() {
        v.push(PlantVariable {
            name: format!("x0[{}]", i + 1),
            role: Role::InitialState(i),
            description: format!(
                "initial value of {}",
                named(names.states.as_ref(), i, "state")
            ),
        });
    }
    v
}

impl PlantFmuSpec {
    /// The plant FMU of `spec`; its resource file is the spec as JSON.
    #[must_use]
    pub fn new(spec: &ProblemSpec) -> PlantFmuSpec {
        PlantFmuSpec::made(SpecFile::of(spec))
    }

    /// The plant FMU of a catalog problem.
    #[must_use]
    pub fn catalog(name: &str) -> Option<PlantFmuSpec> {
        catalog::get(name).map(|spec| PlantFmuSpec::new(&spec))
    }

    fn made(file: SpecFile) -> PlantFmuSpec {
        PlantFmuSpec {
            variables: variables_of(&file.spec),
            guid: guid_for(b"plant-fmu ", &file.bytes),
            spec: file.spec,
            bytes: file.bytes,
        }
    }

    /// Reads `plant.json` from a resources folder; `None` when the folder has none
    /// (the FMU is not a plant).
    ///
    /// # Errors
    ///
    /// The file is there but unreadable or malformed.
    pub fn from_resource_location(location: &str) -> Option<Result<PlantFmuSpec, String>> {
        let dir = resource_dir(location).ok()?;
        let file = dir.join(RESOURCE_PLANT_FILE);
        if !file.is_file() {
            return None;
        }
        Some(
            std::fs::read(&file)
                .map_err(|e| format!("cannot read the plant's spec {}: {e}", file.display()))
                .and_then(|bytes| {
                    SpecFile::from_bytes(bytes)
                        .map(PlantFmuSpec::made)
                        .map_err(|e| {
                            format!("the plant's spec {} is malformed: {e}", file.display())
                        })
                }),
        )
    }

    /// The spec.
    #[must_use]
    pub fn spec(&self) -> &Arc<ProblemSpec> {
        &self.spec
    }

    /// The resource file's bytes.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The GUID: a hash of the resource spec and the crate version, not the
    /// controller FMU's of the same spec.
    #[must_use]
    pub fn guid(&self) -> &str {
        &self.guid
    }

    /// The variables, by value reference.
    #[must_use]
    pub fn variables(&self) -> &[PlantVariable] {
        &self.variables
    }

    /// The value reference of the variable `name`.
    #[must_use]
    pub fn vr(&self, name: &str) -> Option<u32> {
        self.variables
            .iter()
            .position(|v| v.name == name)
            .and_then(|i| u32::try_from(i).ok())
    }

    /// Writes the resources folder (`dir/plant.json`, `dir` created) and returns its
    /// `file://` URI.
    ///
    /// # Errors
    ///
    /// The I/O error.
    pub fn write_resources(&self, dir: &Path) -> std::io::Result<String> {
        write_resource(dir, RESOURCE_PLANT_FILE, &self.bytes)
    }

    /// The complete `modelDescription.xml`, with `model_identifier` as `modelName` and
    /// `modelIdentifier`.
    #[must_use]
    pub fn model_description(&self, model_identifier: &str) -> String {
        let spec = &self.spec;
        let kind = if spec.plant_dynamics().is_some() {
            "nonlinear"
        } else {
            "linear"
        };
        let description = format!(
            "The true plant of the problem {:?} ({kind}; {}), one sample period dt = {} s \
             per step: the process its assisted controller FMU controls",
            spec.name,
            plant_dims(spec),
            spec.dt_s
        );
        let mut x = String::with_capacity(4096);
        preamble(
            &mut x,
            &Preamble {
                model_identifier,
                guid: &self.guid,
                description: &description,
                fmu_states: false,
                dt_s: spec.dt_s,
            },
        );
        // `write!` into a String cannot fail.
        let _ = writeln!(x, "  <ModelVariables>");
        for (vr, v) in self.variables.iter().enumerate() {
            let _ = writeln!(x, "    <!-- index {} -->", vr + 1);
            let (causality, variability, extra, start) = match v.role {
                Role::Input(_) => ("input", "continuous", "", r#" start="0""#),
                Role::Output(_) | Role::State(_) => {
                    ("output", "continuous", r#" initial="calculated""#, "")
                }
                Role::InitialState(_) => {
                    ("parameter", "fixed", r#" initial="exact""#, r#" start="0""#)
                }
            };
            let _ = writeln!(
                x,
                r#"    <ScalarVariable name="{}" valueReference="{vr}" causality="{causality}" variability="{variability}"{extra} description="{}">"#,
                attr(&v.name),
                attr(&v.description),
            );
            let _ = writeln!(x, "      <Real{start}/>");
            let _ = writeln!(x, "    </ScalarVariable>");
        }
        let _ = writeln!(x, "  </ModelVariables>");
        let index = |role: fn(&Role) -> bool| -> Vec<usize> {
            self.variables
                .iter()
                .enumerate()
                .filter(|(_, v)| role(&v.role))
                .map(|(i, _)| i + 1)
                .collect()
        };
        let outputs = index(|r| matches!(r, Role::Output(_) | Role::State(_)));
        let initial: Vec<String> = index(|r| matches!(r, Role::InitialState(_)))
            .iter()
            .map(ToString::to_string)
            .collect();
        let _ = writeln!(x, "  <ModelStructure>");
        let _ = writeln!(x, "    <Outputs>");
        for i in &outputs {
            // No direct feedthrough: x(t + h) depends on u over [t, t + h), not on u(t + h).
            let _ = writeln!(x, r#"      <Unknown index="{i}" dependencies=""/>"#);
        }
        let _ = writeln!(x, "    </Outputs>");
        let _ = writeln!(x, "    <InitialUnknowns>");
        for i in &outputs {
            let _ = writeln!(
                x,
                r#"      <Unknown index="{i}" dependencies="{}"/>"#,
                initial.join(" ")
            );
        }
        let _ = writeln!(x, "    </InitialUnknowns>");
        let _ = writeln!(x, "  </ModelStructure>");
        let _ = writeln!(x, "</fmiModelDescription>");
        x
    }
}
