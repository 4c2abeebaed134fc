//! What a run records: one [`Row`] per sample and one [`Invocation`] per request, with
//! its [`Fate`] and the outcome of each of its horizons.

use controller_fmu::core::{Mode, Node};
use mpc_protocol::Status;

use crate::wrong::WrongKind;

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
