//! A scenario resolved once against the function's problems ([`Prepared`]), how it is
//! run ([`RunOptions`]) and why it cannot be ([`SimError`]). The loop that runs it is
//! `sim::event_loop`.

use std::sync::Arc;

use controller_fmu::core::{Config, Node};
use mpc_function::Engine;
use plant_model::{Design, ProblemSpec, catalog};

use super::problems::Problems;
use crate::backend::Backend;
use crate::node::NodeModel;
use crate::plant_fmu::{FmuPlantSpec, PlantSource};
use crate::results::run::RunResult;
use crate::scenario::Scenario;
use crate::wrong::WrongFunction;

/// Why a scenario could not be simulated.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The scenario is unusable.
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The problem could not be loaded.
    #[error("scenario {scenario:?}: problem {problem:?}: {message}")]
    Problem {
        /// Scenario.
        scenario: String,
        /// Problem reference.
        problem: String,
        /// Why.
        message: String,
    },
    /// The plant could not be built.
    #[error("scenario {scenario:?}: plant: {message}")]
    Plant {
        /// Scenario.
        scenario: String,
        /// Why.
        message: String,
    },
    /// The controller rejected a configuration or a sample.
    #[error("scenario {scenario:?}: controller: {message}")]
    Controller {
        /// Scenario.
        scenario: String,
        /// Why.
        message: String,
    },
    /// The run stopped part-way (a plant FMU refused a call, the controller a sample):
    /// the samples before the failure are in `partial`, to be written all the same.
    #[error("{cause} (the run stopped at t = {t_s} s)")]
    Stopped {
        /// Why: a [`SimError::Plant`] or [`SimError::Controller`].
        cause: Box<SimError>,
        /// Simulated time of the failed sample, s.
        t_s: f64,
        /// The run up to the failure.
        partial: Box<RunResult>,
    },
}

impl SimError {
    /// Whether the scenario (its problem, plant or settings) is at fault, not the
    /// controller: bad input.
    pub fn is_bad_input(&self) -> bool {
        match self {
            SimError::Controller { .. } => false,
            SimError::Stopped { cause, .. } => cause.is_bad_input(),
            _ => true,
        }
    }
}

/// How a scenario is run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Seed of every random stream.
    pub seed: u64,
    /// Pace the loop on the wall clock.
    pub realtime: bool,
    /// Who answers the cloud's requests.
    pub cloud: Arc<dyn Backend>,
    /// Who answers the edge's requests.
    pub edge: Arc<dyn Backend>,
}

impl RunOptions {
    /// Both nodes answered by `engine` in process (the harness's default function), on
    /// the simulated clock.
    pub fn in_process(engine: &Engine, seed: u64) -> RunOptions {
        let function: Arc<dyn Backend> = Arc::new(crate::backend::InProcess::new(engine.clone()));
        RunOptions {
            seed,
            realtime: false,
            cloud: Arc::clone(&function),
            edge: function,
        }
    }

    /// The same nodes and pacing with another seed.
    #[must_use]
    pub fn with_seed(&self, seed: u64) -> RunOptions {
        RunOptions {
            seed,
            ..self.clone()
        }
    }
}

/// A scenario resolved once against the function's problems: the controller's problem
/// and design, its configuration, the true plant, the node models and the acceptance
/// window. [`Prepared::run`] simulates it for a seed; a sweep prepares each variant
/// once and runs it for every seed.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The scenario as written.
    pub scenario: Scenario,
    /// The controller's problem as the function knows it.
    pub problem: String,
    /// Its design (spec, LQR, terminal set).
    pub design: Arc<Design>,
    /// The controller's configuration.
    pub config: Config,
    /// The true plant's spec (with a plant FMU: the controller's spec, for the
    /// dimensions, input bounds and noise).
    pub plant: ProblemSpec,
    /// The plant FMU that is the true plant, when `[plant] fmu` names one.
    pub plant_fmu: Option<FmuPlantSpec>,
    /// Acceptance window of a response after its request, ms.
    pub accept_ms: f64,
    /// The configured nodes, cloud first.
    pub(super) nodes: Vec<PreparedNode>,
}

/// A configured node, before a run.
#[derive(Debug, Clone)]
pub(super) struct PreparedNode {
    pub(super) kind: Node,
    pub(super) label: &'static str,
    pub(super) model: NodeModel,
    /// The node's wrong answers, when its config has `wrong_answers`.
    pub(super) wrong: Option<WrongFunction>,
}

impl Prepared {
    /// Resolves `scenario`: loads its problem (a spec file on first use), checks that
    /// the true plant fits the controller's problem, the acceptance window and the nodes.
    pub fn new(scenario: &Scenario, problems: &Problems) -> Result<Prepared, SimError> {
        let name = scenario.name();
        let file = &scenario.file;
        let field = |field: &str, message: String| crate::scenario::ScenarioError::Field {
            scenario: name.to_string(),
            field: field.to_string(),
            message,
        };
        let (problem, design) = problems
            .design(&scenario.resolve_problem_path(&file.problem))
            .map_err(|message| SimError::Problem {
                scenario: name.to_string(),
                problem: file.problem.clone(),
                message,
            })?;
        let config = scenario.controller_config(&problem)?;
        let spec = &design.spec;
        // The true plant: the controller's spec (with its plant override) unless named.
        let plant = match &file.plant.problem {
            None => spec.clone(),
            Some(p) => catalog::resolve(&scenario.resolve_problem_path(p)).map_err(|e| {
                SimError::Plant {
                    scenario: name.to_string(),
                    message: e.to_string(),
                }
            })?,
        };
        let plant_fmu = match &file.plant.fmu {
            None => None,
            Some(path) => {
                let section = &file.plant;
                for (given, key) in [
                    (section.problem.is_some(), "problem"),
                    (section.x0.is_some(), "x0"),
                ] {
                    if given {
                        return Err(field(
                            &format!("plant.{key}"),
                            format!(
                                "cannot be given with plant.fmu: the FMU is the plant{}",
                                if key == "x0" {
                                    "; set its initial state in plant.start"
                                } else {
                                    ""
                                }
                            ),
                        )
                        .into());
                    }
                }
                Some(
                    FmuPlantSpec::resolve(spec, &scenario.base_dir.join(path), section).map_err(
                        |e| SimError::Plant {
                            scenario: name.to_string(),
                            message: e.to_string(),
                        },
                    )?,
                )
            }
        };
        if file.plant.fmu.is_none() {
            let section = &file.plant;
            for (given, key) in [
                (section.step_s.is_some(), "step_s"),
                (section.inputs.is_some(), "inputs"),
                (section.outputs.is_some(), "outputs"),
                (section.states.is_some(), "states"),
                (!section.start.is_empty(), "start"),
            ] {
                if given {
                    return Err(field(
                        &format!("plant.{key}"),
                        "is a key of a plant FMU; it needs plant.fmu".into(),
                    )
                    .into());
                }
            }
        }
        if plant.states() != spec.states()
            || plant.inputs() != spec.inputs()
            || plant.outputs() != spec.outputs()
        {
            return Err(SimError::Plant {
                scenario: name.to_string(),
                message: format!(
                    "plant {} has {} states, {} inputs, {} outputs; the controller's problem {} has {}, {}, {}",
                    plant.name,
                    plant.states(),
                    plant.inputs(),
                    plant.outputs(),
                    spec.name,
                    spec.states(),
                    spec.inputs(),
                    spec.outputs()
                ),
            });
        }
        let period_ms = spec.dt_s * 1000.0;
        let accept_ms = file.timing.accept_ms.unwrap_or(period_ms);
        if accept_ms > period_ms + 1e-9 {
            return Err(field(
                "timing.accept_ms",
                format!(
                    "{accept_ms} ms is longer than the sample period ({period_ms} ms); an answer must arrive before the next sample"
                ),
            )
            .into());
        }
        let mut nodes = Vec::new();
        for (kind, cfg, label) in [
            (Node::Cloud, &file.cloud, "cloud"),
            (Node::Edge, &file.edge, "edge"),
        ] {
            let Some(cfg) = cfg else { continue };
            let model = cfg
                .prepare(&scenario.base_dir)
                .map_err(|e| field(label, e.to_string()))?;
            let wrong = match &cfg.wrong_answers {
                None => None,
                Some(w) => Some(
                    WrongFunction::new(spec, w)
                        .map_err(|message| field(&format!("{label}.wrong_answers"), message))?,
                ),
            };
            nodes.push(PreparedNode {
                kind,
                label,
                model,
                wrong,
            });
        }
        Ok(Prepared {
            scenario: scenario.clone(),
            problem,
            design,
            config,
            plant,
            plant_fmu,
            accept_ms,
            nodes,
        })
    }

    /// Where the true plant comes from, as the report names it.
    pub fn plant_source(&self) -> PlantSource {
        match &self.plant_fmu {
            Some(fmu) => PlantSource::Fmu(fmu.info.clone()),
            None => PlantSource::Model {
                spec: self.plant.name.clone(),
                nonlinear: self.plant.plant_dynamics().is_some(),
            },
        }
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        self.scenario.name()
    }

    /// The controller's problem spec.
    pub fn spec(&self) -> &ProblemSpec {
        &self.design.spec
    }
}
