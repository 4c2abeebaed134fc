//! What every measurement sends: the 17-horizon requests of `--states` and
//! `--reference`, and the percentiles every measurement prints.

use std::ops::RangeInclusive;
use std::time::Duration;

use clap::ValueEnum;
use mpc_protocol::SolveRequest;

/// The catalog problem every request names by default (`--problem`).
pub const PROBLEM: &str = "ball-and-beam";

/// The nonlinear problem of `--problem ball-and-beam-nonlinear`, whose references stay
/// within [`NONLINEAR_REFERENCE`] (its safe set-points end at +-0.501 m).
pub const NONLINEAR_PROBLEM: &str = "ball-and-beam-nonlinear";

/// The top of the nonlinear problem's references (0.33..0.45 changing, 0.45 fixed: the
/// set-points of the report's +-0.45 schedule).
const NONLINEAR_REFERENCE: f64 = 0.45;

/// The horizons of every request (17 QPs).
pub const HORIZONS: RangeInclusive<u32> = 6..=22;

/// The reference of `--reference fixed`, and the top of `--reference changing`'s range.
const REFERENCE: f64 = 0.52;

/// The width of `--reference changing`'s range below [`REFERENCE`] (0.40..0.52).
const REFERENCE_SPREAD: f64 = 0.12;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Reference {
    /// Always 0.52.
    Fixed,
    /// A different reference in every request, in 0.40..0.52.
    Changing,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum States {
    /// Always [0.1, 0, 0].
    Nominal,
    /// [0.1, 0, 0] and states near the state and input constraints, in turn.
    Mixed,
    /// [-0.52, 0, 0], [-0.3, 0.2, 0.05] and [0.4, 0.1, 0.02], in turn.
    Near,
}

/// States of `--states`: nominal, then near the ball-position, velocity, angle and
/// input limits.
const STATES: [[f64; 3]; 5] = [
    [0.1, 0.0, 0.0],
    [-0.5, 0.8, 0.3],
    [0.45, 1.2, -0.2],
    [0.0, -1.5, 0.7],
    [-0.3, 0.0, -0.75],
];

/// States of `--states near`.
const NEAR: [[f64; 3]; 3] = [[-0.52, 0.0, 0.0], [-0.3, 0.2, 0.05], [0.4, 0.1, 0.02]];

/// The number of horizons of every request, for the figures that name it.
pub fn horizon_count() -> usize {
    HORIZONS.count()
}

/// `count` requests (cycled by the measurements): the states of `--states` in turn, and
/// with `--reference changing` a reference of its own for each (0.40..0.52 by the golden
/// ratio, so no two are equal).
pub fn requests(
    problem: &str,
    states: States,
    reference: Reference,
    count: usize,
) -> Vec<SolveRequest> {
    let top = if problem == NONLINEAR_PROBLEM {
        NONLINEAR_REFERENCE
    } else {
        REFERENCE
    };
    let states: &[[f64; 3]] = match states {
        States::Nominal => &STATES[..1],
        States::Mixed => &STATES,
        States::Near => &NEAR,
    };
    let count = match reference {
        Reference::Fixed => states.len(),
        Reference::Changing => count.max(states.len()),
    };
    (0..count)
        .map(|i| {
            let r = match reference {
                Reference::Fixed => top,
                Reference::Changing => {
                    top - REFERENCE_SPREAD * ((i as f64 * 0.618_033_988_749_895) % 1.0)
                }
            };
            SolveRequest {
                problem: Some(problem.into()),
                state: states[i % states.len()].to_vec(),
                reference: Some(vec![r, 0.0, 0.0]),
                horizons: HORIZONS.collect(),
                seq: Some(i as u64),
                ..SolveRequest::default()
            }
        })
        .collect()
}

/// Median, 99th percentile and maximum of durations, in milliseconds.
pub fn percentiles(times: &mut [Duration]) -> (f64, f64, f64) {
    if times.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    times.sort_unstable();
    let at = |q: f64| {
        let index = ((times.len() as f64 - 1.0) * q).round() as usize;
        times[index].as_secs_f64() * 1e3
    };
    (at(0.5), at(0.99), at(1.0))
}
