//! The loop: a run of a [`Prepared`] scenario, event by event, with one handler per
//! kind of event (see the [module docs](super) for the timeline of a sample).

use std::sync::Arc;
use std::time::{Duration, Instant};

use controller_fmu::core::{Arrived, Controller, Node, Outgoing};
use mpc_protocol::SolveRequest;
use nalgebra::DVector;
use plant_model::PlantConfig;

use super::plant::TruePlant;
use super::prepared::{Prepared, RunOptions, SimError};
use super::problems::Problems;
use super::queue::{EventKind, Queue, ms_to_ns, ns};
use super::records::{Fate, HorizonOutcome, Invocation, Row};
use crate::backend::{Answer, Backend, Failure};
use crate::node::{NodeModel, NodeStreams};
use crate::results::run::RunResult;
use crate::scenario::Scenario;
use crate::wrong::WrongFunction;

impl Prepared {
    /// Simulates the scenario to its end.
    pub fn run(self: &Arc<Self>, options: &RunOptions) -> Result<RunResult, SimError> {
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
                EventKind::Sample(k) => {
                    if let Err(cause) = sim.on_sample(k) {
                        let t_s = k as f64 * sim.dt_ns as f64 / 1e9;
                        sim.drop_in_flight();
                        return Err(SimError::Stopped {
                            cause: Box::new(cause),
                            t_s,
                            partial: Box::new(sim.finish()),
                        });
                    }
                }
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
    Arc::new(Prepared::new(scenario, problems)?).run(options)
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
    prepared: &'a Arc<Prepared>,
    seed: u64,
    realtime: bool,
    controller: Controller,
    plant: TruePlant,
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
    fn start(
        prepared: &'a Arc<Prepared>,
        options: &RunOptions,
    ) -> Result<Simulation<'a>, SimError> {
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
        let plant =
            TruePlant::start(prepared, &plant_config).map_err(|message| SimError::Plant {
                scenario: name.to_string(),
                message,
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
            let output = self
                .controller
                .finish_step(std::mem::take(&mut self.arrived))
                .clone();
            // A step whose numbers were not finite keeps the last output and stops the
            // controller: the run stops at this sample, not one later.
            if let Some(failure) = self.controller.failure() {
                return Err(SimError::Controller {
                    scenario: self.prepared.name().to_string(),
                    message: format!("sample {k} (t = {t_s} s): {failure}"),
                });
            }
            output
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
        let plant_error = |message: String| SimError::Plant {
            scenario: self.prepared.name().to_string(),
            message,
        };
        if !last {
            let y: Vec<f64> = self
                .plant
                .measure()
                .map_err(plant_error)?
                .iter()
                .copied()
                .collect();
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
            .map_err(plant_error)?;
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
        let file = &self.prepared.scenario.file;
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
            prepared: Arc::clone(self.prepared),
            seed: self.seed,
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
