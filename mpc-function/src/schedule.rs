//! The scheduling of one request's horizons: in parallel on the engine's worker threads,
//! in an order that suits the deadline, skipped once the budget is spent, and derived from
//! a shorter horizon whose terminal constraint is inactive when that is allowed.

use std::sync::atomic::{AtomicU32, AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

use mpc_protocol::{HorizonResult, Status, ValidSolveRequest};

use crate::config::EngineConfig;
use crate::qp::{Outcome, Target, extend_with_lqr};
use crate::registry::Problem;
use crate::riccati::WarmStart;
use crate::solvers::SolverKind;

/// Solves the horizons in the order of [`schedule`], in the warm-started chains of
/// [`chains`], spread over `threads` workers of `pool`; a horizon whose turn comes after
/// the deadline (or after cancellation) is skipped, and a horizon asked for twice is
/// solved once.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_horizons(
    pool: &rayon::ThreadPool,
    threads: usize,
    config: &EngineConfig,
    problem: &Problem,
    target: &Target,
    valid: &ValidSolveRequest,
    received: Instant,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Vec<HorizonResult> {
    let horizons = valid.horizons();
    // A budget too large for a `Duration` (finite but astronomical) is no budget.
    let deadline = valid
        .deadline_ms()
        .and_then(|ms| Duration::try_from_secs_f64(ms / 1000.0).ok());
    let derive = config.derive_from_shorter;
    // A horizon asked for twice is solved once (its first occurrence) and copied.
    let first: Vec<usize> = (0..horizons.len())
        .map(|i| {
            horizons[..i]
                .iter()
                .position(|&h| h == horizons[i])
                .unwrap_or(i)
        })
        .collect();
    let order: Vec<usize> = schedule(horizons, deadline.is_some() || derive)
        .into_iter()
        .filter(|&i| first[i] == i)
        .collect();
    // Clarabel takes no warm start: its horizons are spread over every worker.
    let count = match config.solver {
        SolverKind::Riccati => config.warm_chains,
        SolverKind::Clarabel => 0,
    };
    let chains = chains(horizons, &order, count);
    let warm_start = count > 0;
    // The shortest horizon solved so far whose terminal constraint is inactive: longer
    // ones need no solve of their own (see `extend_with_lqr`).
    let inactive_at = AtomicU32::new(u32::MAX);
    let one = |index: usize, warm: &mut WarmStart| -> Slot {
        let horizon = horizons[index];
        if derive && horizon > inactive_at.load(Ordering::Acquire) {
            return Slot::default();
        }
        if deadline.is_some_and(|d| received.elapsed() >= d) || cancelled() {
            return Slot::default();
        }
        let start = Instant::now();
        let warm = warm_start.then_some(warm);
        let guess = valid.initial_inputs();
        let outcome = problem.solve(horizon, (valid.state(), guess), target, config, warm);
        if outcome.terminal_inactive {
            inactive_at.fetch_min(horizon, Ordering::AcqRel);
        }
        Slot {
            outcome: Some(outcome),
            solve_time_us: micros(start.elapsed()),
        }
    };
    // One chain in its order, each horizon starting from the last one solved.
    let chain = |indices: &[usize], each: &mut dyn FnMut(usize, Slot)| {
        let mut warm = WarmStart::default();
        for &index in indices {
            each(index, one(index, &mut warm));
        }
    };

    let workers = threads.min(chains.len());
    let mut slots: Vec<Slot> = if workers <= 1 {
        // One worker: the horizons in `order` (so that shortest first stays exact), each
        // from the last solution of its chain.
        let mut slots: Vec<Slot> = vec![Slot::default(); horizons.len()];
        let mut chain_of = vec![0; horizons.len()];
        for (c, indices) in chains.iter().enumerate() {
            for &index in indices {
                chain_of[index] = c;
            }
        }
        let mut warm = vec![WarmStart::default(); chains.len()];
        for &index in &order {
            slots[index] = one(index, &mut warm[chain_of[index]]);
        }
        slots
    } else {
        // Workers take the next chain from a shared counter, so that the chains start
        // in order whatever their solve times (with more chains than workers, a chain
        // starts when a worker has finished one).
        let next = AtomicUsize::new(0);
        let shared: Vec<Mutex<Slot>> = (0..horizons.len())
            .map(|_| Mutex::new(Slot::default()))
            .collect();
        let work = || {
            loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(indices) = chains.get(k) else { break };
                chain(indices, &mut |index, slot| {
                    *shared[index].lock().unwrap_or_else(PoisonError::into_inner) = slot;
                });
            }
        };
        pool.in_place_scope(|scope| {
            for _ in 1..workers {
                scope.spawn(|_| work());
            }
            work();
        });
        shared
            .into_iter()
            .map(|slot| slot.into_inner().unwrap_or_else(PoisonError::into_inner))
            .collect()
    };

    if derive {
        // The shortest inactive horizon of all that were solved. Every horizon below it
        // was solved (a skip for derivation needs a shorter inactive one), so it does
        // not depend on timing, and neither do the derived plans: each longer horizon,
        // solved or not, gets the continuation of this one.
        let base = slots
            .iter()
            .zip(horizons)
            .filter(|(slot, _)| slot.outcome.as_ref().is_some_and(|o| o.terminal_inactive))
            .min_by_key(|&(_, &h)| h)
            .and_then(|(slot, &h)| Some((h, slot.outcome.clone()?)));
        if let Some((base_horizon, base)) = base {
            for (slot, &horizon) in slots.iter_mut().zip(horizons) {
                if horizon > base_horizon {
                    let start = Instant::now();
                    let derived = extend_with_lqr(&problem.shape, target, &base, horizon as usize);
                    *slot = Slot {
                        outcome: derived,
                        solve_time_us: micros(start.elapsed()),
                    };
                }
            }
        }
    }

    for (i, &f) in first.iter().enumerate() {
        if f != i {
            slots[i] = slots[f].clone();
        }
    }
    slots
        .into_iter()
        .zip(horizons)
        .map(|(slot, &horizon)| match slot.outcome {
            Some(outcome) => HorizonResult {
                horizon,
                status: outcome.status,
                cost: outcome.cost,
                inputs: outcome.inputs,
                states: outcome.states,
                iterations: outcome.iterations,
                solve_time_us: slot.solve_time_us,
                message: outcome.message,
            },
            None => HorizonResult {
                horizon,
                status: Status::Skipped,
                cost: None,
                inputs: None,
                states: None,
                iterations: 0,
                solve_time_us: 0,
                message: None,
            },
        })
        .collect()
}

/// One horizon's outcome before it becomes a result; `None` until solved or derived
/// (and at the end: skipped).
#[derive(Debug, Clone, Default)]
struct Slot {
    outcome: Option<Outcome>,
    solve_time_us: u64,
}

/// The order in which horizons start, ties in request order. Shortest first under a
/// deadline, so that the cheap horizons are the ones that get solved, and when longer
/// horizons may be derived from shorter ones. Otherwise longest first, which balances the
/// workers best (the short solves fill the gaps).
pub(crate) fn schedule(horizons: &[u32], shortest_first: bool) -> Vec<usize> {
    let mut order: Vec<usize> = (0..horizons.len()).collect();
    if shortest_first {
        order.sort_by_key(|&i| horizons[i]);
    } else {
        order.sort_by_key(|&i| std::cmp::Reverse(horizons[i]));
    }
    order
}

/// The chains of [`crate::EngineConfig::warm_chains`]: the horizons sorted and dealt
/// to `count` chains in turn, each chain in the direction of `order` (shortest or longest
/// first), and the chains in the order of their first horizons in `order`. With
/// `count = 0`, every horizon is a chain of its own, in `order`.
pub(crate) fn chains(horizons: &[u32], order: &[usize], count: usize) -> Vec<Vec<usize>> {
    if count == 0 {
        return order.iter().map(|&i| vec![i]).collect();
    }
    let mut sorted = order.to_vec();
    sorted.sort_by_key(|&i| horizons[i]);
    let count = count.min(sorted.len());
    let mut chains: Vec<Vec<usize>> = (0..count)
        .map(|c| sorted.iter().skip(c).step_by(count).copied().collect())
        .collect();
    let ascending = order
        .first()
        .zip(order.last())
        .is_none_or(|(&a, &b)| horizons[a] <= horizons[b]);
    if !ascending {
        for chain in &mut chains {
            chain.reverse();
        }
        chains.sort_by_key(|chain| std::cmp::Reverse(chain.first().map(|&i| horizons[i])));
    }
    chains
}

/// Whole microseconds, saturating.
pub(crate) fn micros(d: Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}
