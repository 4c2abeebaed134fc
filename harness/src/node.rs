//! Function nodes (cloud, edge): latency, faults and execution time of each invocation.
//!
//! An invocation is one request to one node. Its fate, decided on the simulated clock:
//!
//! ```text
//! departs at t (a sample instant)
//!   lost if the node is in a connection-loss window at t, or the request packet is lost
//!   otherwise answered; arrives at  t + latency (+ cold start) + execution time
//!   lost if the response packet is lost, or the node is in a loss window on arrival
//!   late if it arrives after t + accept window (the sample period by default)
//! ```
//!
//! Latency is the whole network round trip (request and response together), drawn per
//! invocation from the node's [`LatencyModel`]; execution time follows [`ExecModel`].
//! Each kind of draw has its own random stream ([`crate::rng`]), and every invocation
//! draws from all of them whatever its fate, so that changing a loss rate does not
//! change the latencies the other invocations see.

use std::path::Path;

use mpc_protocol::{HorizonResult, SolveResponse};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::latency::{LatencyError, LatencyModel, LatencySampler};
use crate::wrong::{WrongAnswers, WrongKind};

/// How long the function takes to solve, in simulated time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ExecModel {
    /// The paper's eq. (exectime): `ms_at_n20 x iterations x N / 20` per horizon (the
    /// paper measured 1 ms per iteration at N = 20 with quadprog on a laptop). For the
    /// nonlinear MPC (`mpc_function::sqp`) `iterations` is the sum of the interior-point
    /// iterations of every QP of the SQP, so a horizon costs what its QP solves together
    /// would cost (the stage derivatives between them are not counted).
    Paper {
        /// Time per iteration at N = 20, ms (default 1).
        #[serde(default = "default_ms_at_n20")]
        ms_at_n20: f64,
    },
    /// The solver's measured wall time times `factor` (depends on the machine, so runs
    /// are no longer byte-identical across machines or even runs).
    Measured {
        /// Multiplier on the measured time.
        factor: f64,
    },
    /// A constant per invocation.
    Fixed {
        /// Execution time, ms.
        ms: f64,
    },
}

fn default_ms_at_n20() -> f64 {
    1.0
}

impl Default for ExecModel {
    fn default() -> Self {
        ExecModel::Paper { ms_at_n20: 1.0 }
    }
}

impl ExecModel {
    fn check(&self) -> Result<(), NodeError> {
        let (name, v) = match self {
            ExecModel::Paper { ms_at_n20 } => ("exec.ms_at_n20", *ms_at_n20),
            ExecModel::Measured { factor } => ("exec.factor", *factor),
            ExecModel::Fixed { ms } => ("exec.ms", *ms),
        };
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(NodeError::Invalid(format!(
                "{name} must be a finite number >= 0, got {v}"
            )))
        }
    }

    /// Execution time of one horizon's solve, ms.
    pub fn horizon_ms(&self, result: &HorizonResult) -> f64 {
        match self {
            ExecModel::Paper { ms_at_n20 } => {
                ms_at_n20 * f64::from(result.iterations) * f64::from(result.horizon) / 20.0
            }
            ExecModel::Measured { factor } => factor * result.solve_time_us as f64 / 1000.0,
            ExecModel::Fixed { ms } => *ms,
        }
    }

    /// Execution time of a whole response, ms. The horizons of one request run in
    /// parallel (on separate instances or cores), so it is the slowest horizon's time;
    /// the measured model uses the handler's own total time instead.
    pub fn response_ms(&self, response: &SolveResponse) -> f64 {
        match self {
            ExecModel::Measured { factor } => factor * response.total_time_us as f64 / 1000.0,
            ExecModel::Fixed { ms } => *ms,
            ExecModel::Paper { .. } => response
                .results
                .iter()
                .map(|r| self.horizon_ms(r))
                .fold(0.0, f64::max),
        }
    }

    /// For titles and reports: `paper model 1 ms x iterations x N / 20`.
    pub fn describe(&self) -> String {
        use crate::text::short;
        match self {
            ExecModel::Paper { ms_at_n20 } => {
                format!("paper model {} ms x iterations x N / 20", short(*ms_at_n20))
            }
            ExecModel::Measured { factor } => {
                format!("measured solve time x {}", short(*factor))
            }
            ExecModel::Fixed { ms } => format!("{} ms per invocation", short(*ms)),
        }
    }

    /// True when the model reads wall-clock measurements (not reproducible).
    pub fn is_measured(&self) -> bool {
        matches!(self, ExecModel::Measured { .. })
    }
}

/// Occasional slow starts of a fresh function instance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColdStart {
    /// Probability that an invocation hits a cold instance.
    pub probability: f64,
    /// Extra delay of a cold start, ms.
    pub extra_ms: f64,
}

/// A connection-loss window `[start_s, end_s)`: nothing leaves or arrives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Start, s.
    pub start_s: f64,
    /// End, s (exclusive).
    pub end_s: f64,
}

/// A node as written in a scenario file (`[cloud]` or `[edge]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    /// Network round-trip latency (default: none).
    #[serde(default = "zero_latency")]
    pub latency: LatencyModel,
    /// Execution time (default: the paper's model).
    #[serde(default)]
    pub exec: ExecModel,
    /// Probability that a request is lost on the way to the node.
    #[serde(default)]
    pub request_loss: f64,
    /// Probability that a response is lost on the way back.
    #[serde(default)]
    pub response_loss: f64,
    /// Cold-start spikes (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cold_start: Option<ColdStart>,
    /// Connection-loss windows.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outages: Vec<Window>,
    /// Answers that are wrong, per invocation (default: none; see [`crate::wrong`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrong_answers: Option<WrongAnswers>,
}

fn zero_latency() -> LatencyModel {
    LatencyModel::ZERO
}

impl NodeConfig {
    /// A node without delay, loss or outages, with the paper's execution time.
    pub fn ideal() -> NodeConfig {
        NodeConfig {
            latency: LatencyModel::ZERO,
            exec: ExecModel::default(),
            request_loss: 0.0,
            response_loss: 0.0,
            cold_start: None,
            outages: Vec::new(),
            wrong_answers: None,
        }
    }

    /// Checks every field and prepares the samplers (a trace relative to `base_dir`).
    pub fn prepare(&self, base_dir: &Path) -> Result<NodeModel, NodeError> {
        for (name, p) in [
            ("request_loss", self.request_loss),
            ("response_loss", self.response_loss),
        ] {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(NodeError::Invalid(format!(
                    "{name} must be a probability in [0, 1], got {p}"
                )));
            }
        }
        if let Some(c) = &self.cold_start {
            if !(c.probability.is_finite() && (0.0..=1.0).contains(&c.probability)) {
                return Err(NodeError::Invalid(format!(
                    "cold_start.probability must be in [0, 1], got {}",
                    c.probability
                )));
            }
            if !(c.extra_ms.is_finite() && c.extra_ms >= 0.0) {
                return Err(NodeError::Invalid(format!(
                    "cold_start.extra_ms must be a finite number >= 0, got {}",
                    c.extra_ms
                )));
            }
        }
        for (i, w) in self.outages.iter().enumerate() {
            if !(w.start_s.is_finite()
                && w.end_s.is_finite()
                && w.start_s >= 0.0
                && w.start_s < w.end_s)
            {
                return Err(NodeError::Invalid(format!(
                    "outages[{i}]: need 0 <= start_s < end_s, got [{}, {})",
                    w.start_s, w.end_s
                )));
            }
        }
        self.exec.check()?;
        if let Some(w) = &self.wrong_answers {
            w.check().map_err(NodeError::Invalid)?;
        }
        Ok(NodeModel {
            latency: self.latency.sampler(base_dir)?,
            config: self.clone(),
        })
    }
}

/// Why a node's configuration is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NodeError {
    /// A field out of range.
    #[error("{0}")]
    Invalid(String),
    /// The latency model is unusable.
    #[error(transparent)]
    Latency(#[from] LatencyError),
}

/// The random parts of one invocation, drawn before anything is known of its answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// Network round trip, ms (cold start included).
    pub latency_ms: f64,
    /// A cold start happened.
    pub cold_start: bool,
    /// The request packet is lost.
    pub request_lost: bool,
    /// The response packet is lost.
    pub response_lost: bool,
    /// The answer is wrong, and how.
    pub wrong: Option<WrongKind>,
}

/// The random streams of one node.
#[derive(Debug, Clone)]
pub struct NodeStreams {
    latency: ChaCha8Rng,
    cold: ChaCha8Rng,
    request_loss: ChaCha8Rng,
    response_loss: ChaCha8Rng,
    wrong: ChaCha8Rng,
}

impl NodeStreams {
    /// The streams of node `node` (`"cloud"`, `"edge"`) in `scenario` under `seed`.
    pub fn new(seed: u64, scenario: &str, node: &str) -> NodeStreams {
        let s = |purpose: &str| crate::rng::stream(seed, scenario, &format!("{node}/{purpose}"));
        NodeStreams {
            latency: s("latency"),
            cold: s("cold-start"),
            request_loss: s("request-loss"),
            response_loss: s("response-loss"),
            wrong: s("wrong-answers"),
        }
    }
}

/// A checked node, ready to draw from.
#[derive(Debug, Clone)]
pub struct NodeModel {
    config: NodeConfig,
    latency: LatencySampler,
}

impl NodeModel {
    /// The configuration it was made from.
    pub fn config(&self) -> &NodeConfig {
        &self.config
    }

    /// The latency sampler (for the model's quantiles).
    pub fn latency(&self) -> &LatencySampler {
        &self.latency
    }

    /// True when `t_s` is inside a connection-loss window.
    pub fn in_outage(&self, t_s: f64) -> bool {
        self.config
            .outages
            .iter()
            .any(|w| t_s >= w.start_s && t_s < w.end_s)
    }

    /// Draws the random parts of one invocation (from every stream, always).
    pub fn draw(&mut self, streams: &mut NodeStreams) -> Draw {
        let mut latency_ms = self.latency.sample(&mut streams.latency);
        let cold_u: f64 = streams.cold.random();
        let cold_start = self
            .config
            .cold_start
            .is_some_and(|c| cold_u < c.probability);
        if cold_start {
            latency_ms += self.config.cold_start.map_or(0.0, |c| c.extra_ms);
        }
        let req_u: f64 = streams.request_loss.random();
        let resp_u: f64 = streams.response_loss.random();
        let wrong_u: f64 = streams.wrong.random();
        Draw {
            latency_ms,
            cold_start,
            request_lost: req_u < self.config.request_loss,
            response_lost: resp_u < self.config.response_loss,
            wrong: self.config.wrong_answers.and_then(|w| w.pick(wrong_u)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpc_protocol::Status;

    fn result(horizon: u32, iterations: u32, us: u64) -> HorizonResult {
        HorizonResult {
            horizon,
            status: Status::Optimal,
            cost: Some(1.0),
            inputs: None,
            states: None,
            iterations,
            solve_time_us: us,
            message: None,
        }
    }

    #[test]
    fn paper_exec_time_is_eq_exectime() {
        let m = ExecModel::default();
        // 1 ms x 12 iterations x 20 / 20
        assert!((m.horizon_ms(&result(20, 12, 0)) - 12.0).abs() < 1e-12);
        assert!((m.horizon_ms(&result(10, 8, 0)) - 4.0).abs() < 1e-12);
        let resp = SolveResponse {
            request_id: None,
            seq: Some(1),
            problem: "p".into(),
            fingerprint: None,
            results: vec![result(10, 8, 100), result(22, 10, 300)],
            total_time_us: 500,
        };
        assert!((m.response_ms(&resp) - 11.0).abs() < 1e-12);
        assert!((ExecModel::Measured { factor: 2.0 }.response_ms(&resp) - 1.0).abs() < 1e-12);
        assert!(
            (ExecModel::Measured { factor: 2.0 }.horizon_ms(&resp.results[1]) - 0.6).abs() < 1e-12
        );
        assert_eq!(ExecModel::Fixed { ms: 3.0 }.response_ms(&resp), 3.0);
    }

    #[test]
    fn faults_happen_at_their_rates_and_streams_are_independent() {
        let mut cfg = NodeConfig::ideal();
        cfg.latency = LatencyModel::Lognormal(crate::latency::Lognormal::PAPER_B);
        let mut lossless = cfg.prepare(Path::new(".")).unwrap();
        cfg.request_loss = 0.1;
        cfg.response_loss = 0.2;
        cfg.cold_start = Some(ColdStart {
            probability: 0.05,
            extra_ms: 300.0,
        });
        let mut lossy = cfg.prepare(Path::new(".")).unwrap();
        let mut s1 = NodeStreams::new(1, "t", "cloud");
        let mut s2 = NodeStreams::new(1, "t", "cloud");
        let n = 20_000;
        let (mut req, mut resp, mut cold) = (0, 0, 0);
        for _ in 0..n {
            let a = lossless.draw(&mut s1);
            let b = lossy.draw(&mut s2);
            assert!(!a.request_lost && !a.response_lost && !a.cold_start);
            // Same latency stream: only the cold start adds to it.
            let extra = if b.cold_start { 300.0 } else { 0.0 };
            assert_eq!(a.latency_ms + extra, b.latency_ms);
            req += usize::from(b.request_lost);
            resp += usize::from(b.response_lost);
            cold += usize::from(b.cold_start);
        }
        let rate = |c: usize| c as f64 / n as f64;
        assert!((rate(req) - 0.1).abs() < 0.01, "{}", rate(req));
        assert!((rate(resp) - 0.2).abs() < 0.01, "{}", rate(resp));
        assert!((rate(cold) - 0.05).abs() < 0.006, "{}", rate(cold));
    }

    #[test]
    fn outages_are_half_open_and_checked() {
        let mut cfg = NodeConfig::ideal();
        cfg.outages = vec![Window {
            start_s: 3.2,
            end_s: 5.0,
        }];
        let m = cfg.prepare(Path::new(".")).unwrap();
        assert!(!m.in_outage(3.19) && m.in_outage(3.2) && m.in_outage(4.99) && !m.in_outage(5.0));
        cfg.outages[0].end_s = 3.0;
        assert!(
            cfg.prepare(Path::new("."))
                .unwrap_err()
                .to_string()
                .contains("outages[0]")
        );
        let mut cfg = NodeConfig::ideal();
        cfg.request_loss = 1.5;
        assert!(
            cfg.prepare(Path::new("."))
                .unwrap_err()
                .to_string()
                .contains("request_loss")
        );
        let mut cfg = NodeConfig::ideal();
        cfg.exec = ExecModel::Fixed { ms: -1.0 };
        assert!(
            cfg.prepare(Path::new("."))
                .unwrap_err()
                .to_string()
                .contains("exec.ms")
        );
    }
}
