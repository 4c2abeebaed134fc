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
//! contract's "a response whose delay plus execution time exceeds the 50 ms period is
//! lost". The `deadline_ms` of the requests (45 ms by default) is the function's own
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

use controller_fmu::core::{Arrived, Controller, Mode, Node, Outgoing, Stats};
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

/// Runs a scenario to the end.
pub fn run(
    scenario: &Scenario,
    problems: &Problems,
    options: &RunOptions,
) -> Result<RunResult, SimError> {
    let name = scenario.name().to_string();
    let file = &scenario.file;
    let problem_ref = scenario.resolve_problem_path(&file.problem);
    let (problem_name, design) =
        problems
            .design(&problem_ref)
            .map_err(|message| SimError::Problem {
                scenario: name.clone(),
                problem: file.problem.clone(),
                message,
            })?;
    let config = scenario.controller_config(&problem_name)?;
    let horizons = config.horizons.clone();
    let mut controller =
        Controller::new(Arc::clone(&design), config).map_err(|e| SimError::Controller {
            scenario: name.clone(),
            message: e.to_string(),
        })?;

    // The true plant: the controller's spec (with its plant override) unless named.
    let plant_spec: ProblemSpec = match &file.plant.problem {
        None => design.spec.clone(),
        Some(p) => {
            catalog::resolve(&scenario.resolve_problem_path(p)).map_err(|e| SimError::Plant {
                scenario: name.clone(),
                message: e.to_string(),
            })?
        }
    };
    let spec = &design.spec;
    if plant_spec.states() != spec.states()
        || plant_spec.inputs() != spec.inputs()
        || plant_spec.outputs() != spec.outputs()
    {
        return Err(SimError::Plant {
            scenario: name,
            message: format!(
                "plant {} has {} states, {} inputs, {} outputs; the controller's problem {} has {}, {}, {}",
                plant_spec.name,
                plant_spec.states(),
                plant_spec.inputs(),
                plant_spec.outputs(),
                spec.name,
                spec.states(),
                spec.inputs(),
                spec.outputs()
            ),
        });
    }
    let plant_config = PlantConfig {
        x0: file
            .plant
            .x0
            .clone()
            .unwrap_or_else(|| vec![0.0; spec.states()]),
        noise_std: file.plant.noise_std.clone(),
        input_disturbance: file.plant.input_disturbance.clone(),
        input_noise_std: file.plant.input_noise_std.clone(),
        seed: crate::rng::seed_for(options.seed, &name, "plant"),
    };
    let mut plant = Plant::new(&plant_spec, &plant_config).map_err(|e| SimError::Plant {
        scenario: name.clone(),
        message: e.to_string(),
    })?;

    let dt_ns = ns(spec.dt_s).max(1);
    let duration_ns = ns(file.duration_s);
    let samples = (duration_ns / dt_ns) as u64 + 1;
    let period_ms = spec.dt_s * 1000.0;
    let accept_ms = file.timing.accept_ms.unwrap_or(period_ms);
    if accept_ms > period_ms + 1e-9 {
        return Err(crate::scenario::ScenarioError::Field {
            scenario: name,
            field: "timing.accept_ms".into(),
            message: format!(
                "{accept_ms} ms is longer than the sample period ({period_ms} ms); an answer must arrive before the next sample"
            ),
        }
        .into());
    }
    let accept_ns = ms_to_ns(accept_ms);

    let mut nodes: [Option<LiveNode>; 2] = [None, None];
    let mut queue = Queue::default();
    let mut transport = Vec::new();
    let mut reproducible = true;
    for (kind, cfg, label, backend) in [
        (Node::Cloud, &file.cloud, "cloud", &options.cloud),
        (Node::Edge, &file.edge, "edge", &options.edge),
    ] {
        let Some(cfg) = cfg else { continue };
        let model =
            cfg.prepare(&scenario.base_dir)
                .map_err(|e| crate::scenario::ScenarioError::Field {
                    scenario: name.clone(),
                    field: label.to_string(),
                    message: e.to_string(),
                })?;
        for w in &cfg.outages {
            queue.push(ns(w.start_s), EventKind::OutageStart(kind));
            queue.push(ns(w.end_s), EventKind::OutageEnd(kind));
        }
        reproducible &= backend.reproducible() && !cfg.exec.is_measured();
        backend.warm_up(&problem_name, spec.states(), &horizons);
        transport.push(format!("{label}={}", backend.describe()));
        let wrong = match &cfg.wrong_answers {
            None => None,
            Some(w) => Some(WrongFunction::new(spec, w).map_err(|message| {
                crate::scenario::ScenarioError::Field {
                    scenario: name.clone(),
                    field: format!("{label}.wrong_answers"),
                    message,
                }
            })?),
        };
        nodes[node_index(kind)] = Some(LiveNode {
            kind,
            model,
            streams: NodeStreams::new(options.seed, &name, label),
            backend: Arc::clone(backend),
            up: true,
            wrong,
        });
    }
    reproducible &= !options.realtime;

    let mut rows = Vec::with_capacity(samples as usize);
    let mut invocations: Vec<Invocation> = Vec::new();
    let mut arrived: Vec<Arrived> = Vec::new();
    let wall_start = Instant::now();
    queue.push(0, EventKind::Sample(0));

    while let Some(event) = queue.pop() {
        if options.realtime {
            let due = Duration::from_nanos(u64::try_from(event.t_ns).unwrap_or(0));
            let elapsed = wall_start.elapsed();
            if due > elapsed {
                std::thread::sleep(due - elapsed);
            }
        }
        match event.kind {
            EventKind::OutageStart(node) => {
                if let Some(n) = nodes[node_index(node)].as_mut() {
                    n.up = false;
                }
            }
            EventKind::OutageEnd(node) => {
                if let Some(n) = nodes[node_index(node)].as_mut() {
                    n.up = true;
                }
            }
            EventKind::Arrival {
                invocation,
                response,
            } => {
                let inv = &mut invocations[invocation];
                let up = nodes[node_index(inv.node)].as_ref().is_some_and(|n| n.up);
                let depart_ns = ns(inv.depart_s);
                inv.fate = if !up {
                    Fate::LostOutage
                } else if event.t_ns - depart_ns > accept_ns {
                    Fate::Late
                } else {
                    arrived.push(Arrived {
                        node: inv.node,
                        response: *response,
                    });
                    Fate::Delivered
                };
            }
            EventKind::Sample(k) => {
                let t_ns = k as i64 * dt_ns;
                let t_s = t_ns as f64 / 1e9;
                let output = if k == 0 {
                    controller.output().clone()
                } else {
                    controller.finish_step(std::mem::take(&mut arrived)).clone()
                };
                let x_now: Vec<f64> = plant.state().iter().copied().collect();
                rows.push(Row {
                    t_s,
                    r: file.reference.at(t_s),
                    x: x_now,
                    u: output.u.clone(),
                    mode: output.mode,
                    horizon: output.horizon,
                    beta: output.beta,
                });
                let last = k + 1 >= samples;
                if !last {
                    let y: Vec<f64> = plant.measure().iter().copied().collect();
                    let r_next = file.reference.at((t_ns + dt_ns) as f64 / 1e9);
                    let outgoing =
                        controller
                            .begin_step(&y, r_next)
                            .map_err(|e| SimError::Controller {
                                scenario: name.clone(),
                                message: format!("sample {k} (t = {t_s} s): {e}"),
                            })?;
                    dispatch(
                        outgoing,
                        t_ns,
                        accept_ms,
                        &mut nodes,
                        &mut invocations,
                        &mut queue,
                    );
                }
                plant
                    .step(&DVector::from_column_slice(&output.u))
                    .map_err(|e| SimError::Plant {
                        scenario: name.clone(),
                        message: e.to_string(),
                    })?;
                if !last {
                    queue.push(t_ns + dt_ns, EventKind::Sample(k + 1));
                } else {
                    // Whatever is still in flight can no longer be used.
                    while let Some(e) = queue.pop() {
                        if let EventKind::Arrival { invocation, .. } = e.kind {
                            invocations[invocation].fate = Fate::Late;
                        }
                    }
                }
            }
        }
    }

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
    Ok(RunResult {
        name,
        description: file.description.clone(),
        seed: options.seed,
        dt_s: spec.dt_s,
        accept_ms,
        problem: problem_name,
        horizons,
        x_min: spec.x_min.iter().copied().collect(),
        x_max: spec.x_max.iter().copied().collect(),
        rows,
        invocations,
        controller_stats: *controller.stats(),
        steps,
        outages,
        transport: if transport.is_empty() {
            "none (local only)".into()
        } else {
            transport.join(", ")
        },
        reproducible,
    })
}

/// Sends one sample's requests: draws each invocation's fate, asks the backends for
/// the ones that reach a function, and schedules their arrivals.
fn dispatch(
    outgoing: Vec<Outgoing>,
    t_ns: i64,
    accept_ms: f64,
    nodes: &mut [Option<LiveNode>; 2],
    invocations: &mut Vec<Invocation>,
    queue: &mut Queue,
) {
    let t_s = t_ns as f64 / 1e9;
    let mut by_node: [Vec<SolveRequest>; 2] = [Vec::new(), Vec::new()];
    for o in outgoing {
        by_node[node_index(o.node)].push(o.request);
    }
    for (idx, requests) in by_node.into_iter().enumerate() {
        if requests.is_empty() {
            continue;
        }
        let Some(node) = nodes[idx].as_mut() else {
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
