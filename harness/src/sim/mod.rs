//! The discrete-event simulator: a simulated clock, an event queue, the true plant,
//! the controller core (the same as the FMU's) and the function nodes.
//!
//! # Timeline of one sample
//!
//! Samples are at `t_k = k dt` (`k = 0 ..= duration / dt`). At `t_k`:
//!
//! 1. [`Controller::finish_step`](controller_fmu::core::Controller::finish_step) gets the responses to the requests of `t_{k-1}` that
//!    arrived in time and decides `u_k` (at `t_0` the controller's initial output).
//! 2. The trajectory row `(t_k, r(t_k), x_k, u_k, mode, horizon, β)` is recorded.
//! 3. The plant is measured, `y_k = C x_k (+ noise)`, and
//!    [`Controller::begin_step`](controller_fmu::core::Controller::begin_step)`(y_k, r(t_{k+1}))` returns the requests for `k+1`;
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
//!
//! # Files
//!
//! * [`problems`]: the problems the in-process function knows, spec files loaded on
//!   first use.
//! * [`prepared`]: a scenario resolved once against them ([`Prepared`]), how it is run
//!   ([`RunOptions`]) and why it cannot be ([`SimError`]).
//! * [`records`]: what a run records: a trajectory [`Row`] per sample and an
//!   [`Invocation`] per request, with its [`Fate`].
//! * `queue`: the event queue and its order.
//! * `plant`: the true plant of a run, the spec's model or a plant FMU
//!   ([`crate::plant_fmu`]).
//! * `event_loop`: the loop, one handler per kind of event ([`Prepared::run`], [`run`]).
//!
//! The run's result, [`RunResult`](crate::results::RunResult), is in [`crate::results`].

mod event_loop;
mod plant;
pub mod prepared;
pub mod problems;
mod queue;
pub mod records;

pub use event_loop::run;
pub use prepared::{Prepared, RunOptions, SimError};
pub use problems::Problems;
pub use records::{Fate, HorizonOutcome, Invocation, Row};
