//! The discrete-event simulator: a simulated clock, an event queue, the true plant,
//! the controller core (the same as the FMU's) and the function nodes.
//!
//! # Timeline of one sample
//!
//! Samples are at `t_k = k dt` (`k = 0 ..= duration / dt`). At `t_k`:
//!
//! 1. [`Controller::finish_step`] gets the responses to the requests of `t_{k-1}` that
//!    arrived in time and decides `u_k` (at `t_0` the controller's initial output).
//! 2. The trajectory row `(t_k, r(t_k), x_k, u_k, mode, horizon, β)` is recorded.
//! 3. The plant is measured, `y_k = C x_k (+ noise)`, and
//!    [`Controller::begin_step`]`(y_k, r(t_{k+1}))` returns the requests for `k+1`;
//!    they depart now. Each is an invocation of its node ([`crate::node`]): it may be
//!    lost, or arrive at `t_k + latency + execution time` (plus the measured round trip
//!    when the node is a real HTTP endpoint).
//! 4. The plant advances over `[t_k, t_{k+1})` with `u_k`.
//!
//! A response counts if it arrives no later than `t_k + accept` where `accept` is the
//! scenario's `timing.accept_ms`, by default (and at most) the sample period: the
//! paper's rule that a response whose delay plus execution time exceeds the 50 ms
//! period is lost. The `deadline_ms` of the requests (45 ms by default) is the function's own
//! budget for starting solves; it is sent to real endpoints as is and dropped in process
//! (see [`crate::backend`]).
//!
//! # Events
//!
//! The queue orders events by simulated time (integer nanoseconds) and, at equal
//! times, connection-loss window edges before arrivals before sample instants (so a
//! response arriving exactly at the deadline counts), then by insertion. Nothing reads
//! the wall clock unless `realtime` is set, which only paces the loop: every event
//! waits until its simulated time has passed on the wall clock since the start.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use controller_fmu::core::{Arrived, Config, Controller, Mode, Node, Outgoing, Stats};
use mpc_function::Engine;
use mpc_protocol::{SolveRequest, Status};
use nalgebra::DVector;
use plant_model::{Design, Plant, PlantConfig, ProblemSpec, catalog};

use crate::backend::{Answer, Backend, Failure};
use crate::node::{NodeModel, NodeStreams};
use crate::scenario::Scenario;
use crate::wrong::{WrongFunction, WrongKind};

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
}

/// The problems known to the in-process function, loading spec files on first use.
#[derive(Debug)]
pub struct Problems {
    engine: Engine,
    loaded: Mutex<HashMap<PathBuf, String>>,
}

impl Problems {
    /// Wraps an engine (normally [`Engine::with_catalog`]).
    pub fn new(engine: Engine) -> Problems {
        Problems {
            engine,
            loaded: Mutex::new(HashMap::new()),
        }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The function's name for a problem reference (catalog name or file) and its design.
    pub fn design(&self, problem: &str) -> Result<(String, Arc<Design>), String> {
        if let Some(d) = self.engine.design(problem) {
            return Ok((problem.to_string(), d));
        }
        let path = PathBuf::from(problem);
        if !path.is_file() {
            return Err(catalog::resolve(problem)
                .err()
                .map_or_else(|| "not loaded".to_string(), |e| e.to_string()));
        }
        let canonical = path.canonicalize().unwrap_or(path.clone());
        // One loader at a time: the engine refuses a name loaded twice.
        let mut loaded = self
            .loaded
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let name = match loaded.get(&canonical) {
            Some(name) => name.clone(),
            None => {
                let names = self
                    .engine
                    .load_problems(&canonical)
                    .map_err(|e| e.to_string())?;
                let name = names
                    .into_iter()
                    .next()
                    .ok_or_else(|| "the file holds no spec".to_string())?;
                loaded.insert(canonical, name.clone());
                name
            }
        };
        let design = self
            .engine
            .design(&name)
            .ok_or_else(|| format!("{name} was loaded but is not known to the engine"))?;
        Ok((name, design))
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

/// One sample of the trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Time, s.
    pub t_s: f64,
    /// Set-point of the first state in force.
    pub r: f64,
    /// True plant state.
    pub x: Vec<f64>,
    /// Input applied over `[t, t + dt)`.
    pub u: Vec<f64>,
    /// Controller mode.
    pub mode: Mode,
    /// Horizon in use (0: none).
    pub horizon: u32,
    /// LQR weight.
    pub beta: f64,
}

/// What became of an invocation.
#[derive(Debug, Clone, PartialEq)]
pub enum Fate {
    /// Arrived in time and handed to the controller.
    Delivered,
    /// Arrived after the acceptance window (or timed out over HTTP).
    Late,
    /// The request packet was lost.
    LostRequest,
    /// The response packet was lost.
    LostResponse,
    /// The node was in a connection-loss window when it left or arrived.
    LostOutage,
    /// The function rejected it (an error status).
    Rejected(String),
    /// The connection to a real endpoint failed.
    Failed(String),
}

impl Fate {
    /// Short name for tables.
    pub fn as_str(&self) -> &'static str {
        match self {
            Fate::Delivered => "delivered",
            Fate::Late => "late",
            Fate::LostRequest => "lost_request",
            Fate::LostResponse => "lost_response",
            Fate::LostOutage => "lost_outage",
            Fate::Rejected(_) => "rejected",
            Fate::Failed(_) => "failed",
        }
    }
}

/// One horizon's result inside an invocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonOutcome {
    /// N.
    pub horizon: u32,
    /// Solver status.
    pub status: Status,
    /// Iterations.
    pub iterations: u32,
    /// Simulated execution time of this horizon, ms.
    pub exec_ms: f64,
}

/// One request to one node.
#[derive(Debug, Clone, PartialEq)]
pub struct Invocation {
    /// Node.
    pub node: Node,
    /// The sample the answer is for.
    pub seq: u64,
    /// Departure, s.
    pub depart_s: f64,
    /// Drawn network latency, ms (cold start included).
    pub latency_ms: f64,
    /// A cold start was drawn.
    pub cold_start: bool,
    /// Simulated execution time, ms (`None`: not executed).
    pub exec_ms: Option<f64>,
    /// Measured round trip of a real endpoint, ms.
    pub rtt_ms: Option<f64>,
    /// What became of it.
    pub fate: Fate,
    /// Per-horizon outcomes (empty when not executed).
    pub horizons: Vec<HorizonOutcome>,
    /// The answer was wrong, and how ([`crate::wrong`]); `None`: honest or not answered.
    pub wrong: Option<WrongKind>,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Scenario name.
    pub name: String,
    /// Scenario description.
    pub description: String,
    /// Seed used.
    pub seed: u64,
    /// Sample period, s.
    pub dt_s: f64,
    /// Acceptance window, ms.
    pub accept_ms: f64,
    /// The controller's problem as the function knows it.
    pub problem: String,
    /// The controller's horizons.
    pub horizons: Vec<u32>,
    /// State bounds of the controller's problem.
    pub x_min: Vec<f64>,
    /// State bounds of the controller's problem.
    pub x_max: Vec<f64>,
    /// One row per sample.
    pub rows: Vec<Row>,
    /// Every invocation, in departure order.
    pub invocations: Vec<Invocation>,
    /// The controller's counters at the end.
    pub controller_stats: Stats,
    /// Reference steps `(t_s, from, to)`.
    pub steps: Vec<(f64, f64, f64)>,
    /// Cloud connection-loss windows `(start_s, end_s)`.
    pub outages: Vec<(f64, f64)>,
    /// Backends used, e.g. `cloud=in-process`.
    pub transport: String,
    /// True when nothing read the wall clock (same seed, same bytes).
    pub reproducible: bool,
}

#[derive(Debug)]
enum EventKind {
    OutageStart(Node),
    OutageEnd(Node),
    Arrival {
        invocation: usize,
        response: Box<mpc_protocol::SolveResponse>,
    },
    Sample(u64),
}

#[derive(Debug)]
struct Event {
    t_ns: i64,
    class: u8,
    order: u64,
    kind: EventKind,
}

impl PartialEq for Event {
    fn eq(&self, other: &Self) -> bool {
        (self.t_ns, self.class, self.order) == (other.t_ns, other.class, other.order)
    }
}
impl Eq for Event {}
impl PartialOrd for Event {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Event {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.t_ns, self.class, self.order).cmp(&(other.t_ns, other.class, other.order))
    }
}

#[derive(Debug, Default)]
struct Queue {
    heap: BinaryHeap<Reverse<Event>>,
    order: u64,
}

impl Queue {
    fn push(&mut self, t_ns: i64, kind: EventKind) {
        let class = match kind {
            EventKind::OutageStart(_) | EventKind::OutageEnd(_) => 0,
            EventKind::Arrival { .. } => 1,
            EventKind::Sample(_) => 2,
        };
        self.order += 1;
        self.heap.push(Reverse(Event {
            t_ns,
            class,
            order: self.order,
            kind,
        }));
    }

    fn pop(&mut self) -> Option<Event> {
        self.heap.pop().map(|Reverse(e)| e)
    }
}

fn ns(seconds: f64) -> i64 {
    (seconds * 1e9).round() as i64
}

fn ms_to_ns(ms: f64) -> i64 {
    (ms * 1e6).round() as i64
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
    /// The true plant.
    pub plant: ProblemSpec,
    /// Acceptance window of a response after its request, ms.
    pub accept_ms: f64,
    /// The configured nodes, cloud first.
    nodes: Vec<PreparedNode>,
}

/// A configured node, before a run.
#[derive(Debug, Clone)]
struct PreparedNode {
    kind: Node,
    label: &'static str,
    model: NodeModel,
    /// The node's wrong answers, when its config has `wrong_answers`.
    wrong: Option<WrongFunction>,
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
            accept_ms,
            nodes,
        })
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        self.scenario.name()
    }

    /// The controller's problem spec.
    pub fn spec(&self) -> &ProblemSpec {
        &self.design.spec
    }

    /// Simulates the scenario to its end.
    pub fn run(&self, options: &RunOptions) -> Result<RunResult, SimError> {
        let mut sim = Simulation::start(self, options)?;
        while let Some(event) = sim.queue.pop() {
            sim.pace(event.t_ns);
            match event.kind {
                EventKind::OutageStart(node) => sim.set_up(node, false),
                EventKind::OutageEnd(node) => sim.set_up(node, true),
                EventKind::Arrival {
                    invocation,
                    response,
                } => sim.on_arrival(event.t_ns, invocation, *response),
                EventKind::Sample(k) => sim.on_sample(k)?,
            }
        }
        Ok(sim.finish())
    }
}

/// Resolves a scenario and runs it to the end (see [`Prepared`]).
pub fn run(
    scenario: &Scenario,
    problems: &Problems,
    options: &RunOptions,
) -> Result<RunResult, SimError> {
    Prepared::new(scenario, problems)?.run(options)
}

/// One node of a running scenario.
struct LiveNode {
    kind: Node,
    model: NodeModel,
    streams: NodeStreams,
    backend: Arc<dyn Backend>,
    up: bool,
    /// The node's wrong answers, when its config has `wrong_answers`.
    wrong: Option<WrongFunction>,
}

fn node_index(node: Node) -> usize {
    match node {
        Node::Cloud => 0,
        Node::Edge => 1,
    }
}

/// A run in progress: the controller, the plant, the nodes and the event queue, with
/// one handler per kind of event.
struct Simulation<'a> {
    prepared: &'a Prepared,
    seed: u64,
    realtime: bool,
    controller: Controller,
    plant: Plant,
    nodes: [Option<LiveNode>; 2],
    queue: Queue,
    dt_ns: i64,
    samples: u64,
    accept_ns: i64,
    rows: Vec<Row>,
    invocations: Vec<Invocation>,
    /// Responses delivered since the last sample.
    arrived: Vec<Arrived>,
    transport: Vec<String>,
    reproducible: bool,
    wall_start: Instant,
}

impl<'a> Simulation<'a> {
    /// The controller, the plant (seeded) and the nodes, with the connection-loss
    /// windows and the first sample queued; the backends are warmed up.
    fn start(prepared: &'a Prepared, options: &RunOptions) -> Result<Simulation<'a>, SimError> {
        let name = prepared.name();
        let file = &prepared.scenario.file;
        let spec = prepared.spec();
        let controller = Controller::new(Arc::clone(&prepared.design), prepared.config.clone())
            .map_err(|e| SimError::Controller {
                scenario: name.to_string(),
                message: e.to_string(),
            })?;
        let plant_config = PlantConfig {
            x0: file
                .plant
                .x0
                .clone()
                .unwrap_or_else(|| vec![0.0; spec.states()]),
            noise_std: file.plant.noise_std.clone(),
            input_disturbance: file.plant.input_disturbance.clone(),
            input_noise_std: file.plant.input_noise_std.clone(),
            seed: crate::rng::seed_for(options.seed, name, "plant"),
        };
        let plant = Plant::new(&prepared.plant, &plant_config).map_err(|e| SimError::Plant {
            scenario: name.to_string(),
            message: e.to_string(),
        })?;
        let dt_ns = ns(spec.dt_s).max(1);
        let samples = (ns(file.duration_s) / dt_ns) as u64 + 1;
        let mut nodes: [Option<LiveNode>; 2] = [None, None];
        let mut queue = Queue::default();
        let mut transport = Vec::new();
        let mut reproducible = !options.realtime;
        for node in &prepared.nodes {
            let backend = match node.kind {
                Node::Cloud => &options.cloud,
                Node::Edge => &options.edge,
            };
            for w in &node.model.config().outages {
                queue.push(ns(w.start_s), EventKind::OutageStart(node.kind));
                queue.push(ns(w.end_s), EventKind::OutageEnd(node.kind));
            }
            reproducible &= backend.reproducible() && !node.model.config().exec.is_measured();
            backend.warm_up(&prepared.problem, spec.states(), &prepared.config.horizons);
            transport.push(format!("{}={}", node.label, backend.describe()));
            nodes[node_index(node.kind)] = Some(LiveNode {
                kind: node.kind,
                model: node.model.clone(),
                streams: NodeStreams::new(options.seed, name, node.label),
                backend: Arc::clone(backend),
                up: true,
                wrong: node.wrong.clone(),
            });
        }
        queue.push(0, EventKind::Sample(0));
        Ok(Simulation {
            prepared,
            seed: options.seed,
            realtime: options.realtime,
            controller,
            plant,
            nodes,
            queue,
            dt_ns,
            samples,
            accept_ns: ms_to_ns(prepared.accept_ms),
            rows: Vec::with_capacity(samples as usize),
            invocations: Vec::new(),
            arrived: Vec::new(),
            transport,
            reproducible,
            wall_start: Instant::now(),
        })
    }

    /// With `realtime`, waits until `t_ns` has passed on the wall clock since the start.
    fn pace(&self, t_ns: i64) {
        if self.realtime {
            let due = Duration::from_nanos(u64::try_from(t_ns).unwrap_or(0));
            let elapsed = self.wall_start.elapsed();
            if due > elapsed {
                std::thread::sleep(due - elapsed);
            }
        }
    }

    /// A connection-loss window of `node` starts (`up = false`) or ends.
    fn set_up(&mut self, node: Node, up: bool) {
        if let Some(n) = self.nodes[node_index(node)].as_mut() {
            n.up = up;
        }
    }

    /// A response arrives at `t_ns`: lost if its node is down, late after the
    /// acceptance window, else delivered to the controller at the next sample.
    fn on_arrival(&mut self, t_ns: i64, invocation: usize, response: mpc_protocol::SolveResponse) {
        let inv = &mut self.invocations[invocation];
        let up = self.nodes[node_index(inv.node)]
            .as_ref()
            .is_some_and(|n| n.up);
        inv.fate = if !up {
            Fate::LostOutage
        } else if t_ns - ns(inv.depart_s) > self.accept_ns {
            Fate::Late
        } else {
            self.arrived.push(Arrived {
                node: inv.node,
                response,
            });
            Fate::Delivered
        };
    }

    /// Sample `k` (see the module docs): decide `u_k`, record the row, measure and send
    /// the requests for `k + 1`, advance the plant, queue the next sample.
    fn on_sample(&mut self, k: u64) -> Result<(), SimError> {
        let file = &self.prepared.scenario.file;
        let t_ns = k as i64 * self.dt_ns;
        let t_s = t_ns as f64 / 1e9;
        let output = if k == 0 {
            self.controller.output().clone()
        } else {
            self.controller
                .finish_step(std::mem::take(&mut self.arrived))
                .clone()
        };
        self.rows.push(Row {
            t_s,
            r: file.reference.at(t_s),
            x: self.plant.state().iter().copied().collect(),
            u: output.u.clone(),
            mode: output.mode,
            horizon: output.horizon,
            beta: output.beta,
        });
        let last = k + 1 >= self.samples;
        if !last {
            let y: Vec<f64> = self.plant.measure().iter().copied().collect();
            let r_next = file.reference.at((t_ns + self.dt_ns) as f64 / 1e9);
            let outgoing =
                self.controller
                    .begin_step(&y, r_next)
                    .map_err(|e| SimError::Controller {
                        scenario: self.prepared.name().to_string(),
                        message: format!("sample {k} (t = {t_s} s): {e}"),
                    })?;
            self.dispatch(outgoing, t_ns);
        }
        self.plant
            .step(&DVector::from_column_slice(&output.u))
            .map_err(|e| SimError::Plant {
                scenario: self.prepared.name().to_string(),
                message: e.to_string(),
            })?;
        if last {
            self.drop_in_flight();
        } else {
            self.queue.push(t_ns + self.dt_ns, EventKind::Sample(k + 1));
        }
        Ok(())
    }

    /// After the last sample: whatever is still in flight can no longer be used.
    fn drop_in_flight(&mut self) {
        while let Some(e) = self.queue.pop() {
            if let EventKind::Arrival { invocation, .. } = e.kind {
                self.invocations[invocation].fate = Fate::Late;
            }
        }
    }

    /// The run's result.
    fn finish(self) -> RunResult {
        let prepared = self.prepared;
        let file = &prepared.scenario.file;
        let spec = prepared.spec();
        let mut steps = Vec::new();
        let mut prev = file.reference.initial;
        for s in &file.reference.steps {
            if s.t_s <= file.duration_s {
                steps.push((s.t_s, prev, s.value));
            }
            prev = s.value;
        }
        let outages = file
            .cloud
            .as_ref()
            .map(|c| c.outages.iter().map(|w| (w.start_s, w.end_s)).collect())
            .unwrap_or_default();
        RunResult {
            name: prepared.name().to_string(),
            description: file.description.clone(),
            seed: self.seed,
            dt_s: spec.dt_s,
            accept_ms: prepared.accept_ms,
            problem: prepared.problem.clone(),
            horizons: prepared.config.horizons.clone(),
            x_min: spec.x_min.iter().copied().collect(),
            x_max: spec.x_max.iter().copied().collect(),
            rows: self.rows,
            invocations: self.invocations,
            controller_stats: *self.controller.stats(),
            steps,
            outages,
            transport: if self.transport.is_empty() {
                "none (local only)".into()
            } else {
                self.transport.join(", ")
            },
            reproducible: self.reproducible,
        }
    }

    /// Sends one sample's requests: draws each invocation's fate, asks the backends for
    /// the ones that reach a function, and schedules their arrivals.
    fn dispatch(&mut self, outgoing: Vec<Outgoing>, t_ns: i64) {
        let accept_ms = self.prepared.accept_ms;
        let invocations = &mut self.invocations;
        let queue = &mut self.queue;
        let t_s = t_ns as f64 / 1e9;
        let mut by_node: [Vec<SolveRequest>; 2] = [Vec::new(), Vec::new()];
        for o in outgoing {
            by_node[node_index(o.node)].push(o.request);
        }
        for (idx, requests) in by_node.into_iter().enumerate() {
            if requests.is_empty() {
                continue;
            }
            let Some(node) = self.nodes[idx].as_mut() else {
                // The controller only addresses configured nodes; a request to another is dropped.
                continue;
            };
            let mut to_solve = Vec::new();
            let mut solve_slots = Vec::new();
            let mut response_lost = Vec::new();
            // (kind, the request as the controller made it) of the wrong answers.
            let mut wrong = Vec::new();
            for mut request in requests {
                let draw = node.model.draw(&mut node.streams);
                let seq = request.seq.unwrap_or(0);
                let fate = if !node.up {
                    Some(Fate::LostOutage)
                } else if draw.request_lost {
                    Some(Fate::LostRequest)
                } else if draw.latency_ms > accept_ms {
                    // Late whatever the execution time: not worth solving.
                    Some(Fate::Late)
                } else {
                    None
                };
                invocations.push(Invocation {
                    node: node.kind,
                    seq,
                    depart_s: t_s,
                    latency_ms: draw.latency_ms,
                    cold_start: draw.cold_start,
                    exec_ms: None,
                    rtt_ms: None,
                    fate: fate.clone().unwrap_or(Fate::Late),
                    horizons: Vec::new(),
                    wrong: None,
                });
                if fate.is_none() {
                    let kind = draw.wrong.filter(|_| node.wrong.is_some());
                    wrong.push(kind.map(|k| (k, request.clone())));
                    if let (Some(k), Some(function)) = (kind, &node.wrong) {
                        function.request(k, &mut request);
                    }
                    to_solve.push(request);
                    solve_slots.push(invocations.len() - 1);
                    response_lost.push(draw.response_lost);
                }
            }
            if to_solve.is_empty() {
                continue;
            }
            let timeout = Duration::from_secs_f64(accept_ms.max(1.0) / 1000.0);
            let answers = node.backend.answer(to_solve, timeout);
            for (((slot, answer), lost), wrong) in solve_slots
                .into_iter()
                .zip(answers)
                .zip(response_lost)
                .zip(wrong)
            {
                let inv = &mut invocations[slot];
                match answer {
                    Ok(Answer {
                        mut response,
                        rtt_ms,
                    }) => {
                        if let (Some((kind, asked)), Some(function)) = (&wrong, &node.wrong) {
                            function.response(*kind, asked, &mut response);
                            inv.wrong = Some(*kind);
                        }
                        let exec = node.model.config().exec;
                        let exec_ms = exec.response_ms(&response);
                        inv.exec_ms = Some(exec_ms);
                        inv.rtt_ms = rtt_ms;
                        inv.horizons = response
                            .results
                            .iter()
                            .map(|r| HorizonOutcome {
                                horizon: r.horizon,
                                status: r.status,
                                iterations: r.iterations,
                                exec_ms: exec.horizon_ms(r),
                            })
                            .collect();
                        if lost {
                            inv.fate = Fate::LostResponse;
                        } else {
                            let total_ms = inv.latency_ms + exec_ms + rtt_ms.unwrap_or(0.0);
                            queue.push(
                                t_ns + ms_to_ns(total_ms),
                                EventKind::Arrival {
                                    invocation: slot,
                                    response: Box::new(response),
                                },
                            );
                        }
                    }
                    Err(Failure::Timeout) => inv.fate = Fate::Late,
                    Err(f @ Failure::Rejected { .. }) => inv.fate = Fate::Rejected(f.to_string()),
                    Err(f @ Failure::Transport(_)) => inv.fate = Fate::Failed(f.to_string()),
                }
            }
        }
    }
}
