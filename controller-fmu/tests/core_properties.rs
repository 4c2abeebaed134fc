//! Invariants of the controller under arbitrary measurements, set-points and answers:
//! the output is always finite and within the input bounds, a plan is used exactly when
//! an independent check certifies it, the gradual shift is a monotone blend of the LQR
//! and the plan unless the one-step guard keeps the next state inside the bounds, and a
//! saved state restores exactly.

use std::sync::{Arc, OnceLock};

use controller_fmu::core::{
    Arrived, Config, Controller, DiscardReason, GradualConfig, Mode, Node, Outgoing, Selection,
};
use mpc_protocol::{HorizonResult, Rows, SolveResponse, Status};
use nalgebra::DVector;
use plant_model::tolerance::{self, BOUND_TOL, MODEL_TOL, TERMINAL_TOL};
use plant_model::{Design, TerminalKind, catalog};
use proptest::prelude::*;

fn paper() -> Arc<Design> {
    static D: OnceLock<Arc<Design>> = OnceLock::new();
    D.get_or_init(|| Arc::new(Design::new(catalog::get("paper-example").unwrap()).unwrap()))
        .clone()
}

fn ball() -> Arc<Design> {
    static D: OnceLock<Arc<Design>> = OnceLock::new();
    D.get_or_init(|| Arc::new(Design::new(catalog::get("ball-and-beam").unwrap()).unwrap()))
        .clone()
}

/// The paper's example with `terminal: "none"`: no terminal set, `x_N` unbounded.
fn paper_without_terminal() -> Arc<Design> {
    static D: OnceLock<Arc<Design>> = OnceLock::new();
    D.get_or_init(|| {
        let mut spec = catalog::get("paper-example").unwrap();
        spec.terminal = TerminalKind::None;
        let design = Design::new(spec).unwrap();
        assert!(design.terminal.is_none());
        Arc::new(design)
    })
    .clone()
}

/// The real MPC function, in process: its optimal plans are certified.
fn engine() -> &'static mpc_function::Engine {
    static E: OnceLock<mpc_function::Engine> = OnceLock::new();
    E.get_or_init(|| {
        mpc_function::Engine::with_catalog(mpc_function::EngineConfig::default()).unwrap()
    })
}

/// A plan with the given inputs (within the bounds) from the request's state, states
/// predicted by the model: well formed and honest, but it may leave the state bounds or
/// end outside the terminal set.
fn plan(design: &Design, state: &[f64], horizon: u32, draw: &[f64]) -> HorizonResult {
    let spec = &design.spec;
    let m = spec.inputs();
    let inputs: Vec<f64> = (0..horizon as usize * m)
        .map(|j| {
            let (t, i) = (draw[j % draw.len()], j % m);
            spec.u_min[i] + t * (spec.u_max[i] - spec.u_min[i])
        })
        .collect();
    test_support::rollout(design, state, &inputs)
}

/// What the "network" does with one request.
#[derive(Debug, Clone)]
enum Answer {
    Nothing,
    Valid(Vec<f64>),
    Status(Status),
    /// A plan with one entry replaced by `value`.
    Corrupt {
        at: usize,
        value: f64,
        draw: Vec<f64>,
    },
    WrongSeq(u64, Vec<f64>),
    /// The real MPC's answer.
    Mpc,
    /// Anything at all in the result's fields.
    Arbitrary(ArbitraryResult),
}

#[derive(Debug, Clone)]
struct ArbitraryResult {
    horizon: u32,
    status: Status,
    cost: Option<f64>,
    inputs: Option<Vec<Vec<f64>>>,
    states: Option<Vec<Vec<f64>>>,
    fingerprint: Option<String>,
}

fn any_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -3.0..3.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => any::<f64>(),
    ]
}

fn arbitrary_result() -> impl Strategy<Value = ArbitraryResult> {
    let rows = || {
        prop::option::of(prop::collection::vec(
            prop::collection::vec(any_number(), 0..4),
            0..12,
        ))
    };
    (
        prop_oneof![Just(0u32), 1..12u32, Just(u32::MAX)],
        prop_oneof![
            4 => Just(Status::Optimal),
            1 => Just(Status::Infeasible),
            1 => Just(Status::Failed),
        ],
        prop::option::of(any_number()),
        rows(),
        rows(),
        prop::option::of("[a-z0-9:]{0,71}"),
    )
        .prop_map(
            |(horizon, status, cost, inputs, states, fingerprint)| ArbitraryResult {
                horizon,
                status,
                cost,
                inputs,
                states,
                fingerprint,
            },
        )
}

fn answer_strategy() -> impl Strategy<Value = Answer> {
    let draw = prop::collection::vec(0.0..=1.0f64, 1..8);
    let weird = prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-1e300),
        -100.0..100.0f64,
    ];
    prop_oneof![
        3 => Just(Answer::Nothing),
        3 => draw.clone().prop_map(Answer::Valid),
        1 => prop_oneof![
            Just(Status::Infeasible),
            Just(Status::Skipped),
            Just(Status::Failed),
            Just(Status::Optimal)
        ]
        .prop_map(Answer::Status),
        2 => (0..200usize, weird, draw.clone())
            .prop_map(|(at, value, draw)| Answer::Corrupt { at, value, draw }),
        1 => (any::<u64>(), draw).prop_map(|(s, d)| Answer::WrongSeq(s, d)),
        2 => Just(Answer::Mpc),
        2 => arbitrary_result().prop_map(Answer::Arbitrary),
    ]
}

fn respond(design: &Design, out: &Outgoing, answer: &Answer) -> Option<Arrived> {
    let req = &out.request;
    let h = req.horizons[0];
    let mut response = SolveResponse {
        request_id: req.request_id.clone(),
        seq: req.seq,
        problem: req.problem.clone().unwrap(),
        fingerprint: None,
        results: Vec::new(),
        total_time_us: 1,
    };
    let result = match answer {
        Answer::Nothing => return None,
        Answer::Valid(draw) => plan(design, &req.state, h, draw),
        Answer::Status(status) => HorizonResult {
            status: *status,
            inputs: None,
            states: None,
            ..plan(design, &req.state, h, &[0.5])
        },
        Answer::Corrupt { at, value, draw } => {
            let mut r = plan(design, &req.state, h, draw);
            let inputs = r.inputs.as_mut().unwrap();
            let states = r.states.as_mut().unwrap();
            let flat_inputs: usize = inputs.iter().map(<[f64]>::len).sum();
            if *at < flat_inputs {
                let m = inputs[0].len();
                inputs[at / m][at % m] = *value;
            } else {
                let n = states[0].len();
                let at = (at - flat_inputs) % (states.len() * n);
                states[at / n][at % n] = *value;
            }
            r
        }
        Answer::WrongSeq(seq, draw) => {
            response.seq = Some(*seq);
            plan(design, &req.state, h, draw)
        }
        Answer::Mpc => {
            return Some(Arrived {
                node: out.node,
                response: engine().solve(req).unwrap(),
            });
        }
        Answer::Arbitrary(a) => {
            response.fingerprint = a.fingerprint.clone();
            HorizonResult {
                horizon: if a.horizon == 0 { h } else { a.horizon },
                status: a.status,
                cost: a.cost,
                inputs: a.inputs.as_deref().map(Rows::from),
                states: a.states.as_deref().map(Rows::from),
                iterations: 1,
                solve_time_us: 1,
                message: None,
            }
        }
    };
    response.results.push(result);
    Some(Arrived {
        node: out.node,
        response,
    })
}

fn check_output(design: &Design, controller: &Controller) -> Result<(), TestCaseError> {
    let o = controller.output();
    let u = DVector::from_column_slice(&o.u);
    prop_assert!(u.iter().all(|v| v.is_finite()), "u = {u}");
    prop_assert!(
        design.input_admissible(&u, 0.0),
        "u = {u} outside the bounds"
    );
    prop_assert!((0.0..=1.0).contains(&o.beta));
    match o.mode {
        Mode::Local => prop_assert!(o.horizon == 0 && o.beta == 1.0),
        Mode::Assisted => prop_assert!(o.horizon > 0 && o.beta == 0.0),
        Mode::Transition => prop_assert!(o.horizon > 0),
    }
    prop_assert!(o.x_hat.iter().all(|v| v.is_finite()));
    Ok(())
}

fn config(name: &str, horizons: Vec<u32>, selection: Selection, limit: f64, edge: bool) -> Config {
    Config {
        cloud: true,
        edge,
        horizons,
        selection,
        setpoint_limit: limit,
        ..Config::new(name)
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        failure_persistence: None,
        ..ProptestConfig::with_cases(64)
    })]

    #[test]
    fn output_is_always_finite_and_within_bounds(
        ball_and_beam in any::<bool>(),
        longest in any::<bool>(),
        edge in any::<bool>(),
        limit in prop_oneof![Just(0.0), 0.01..1.0f64],
        steps in prop::collection::vec(
            (
                prop::collection::vec(
                    prop_oneof![8 => -6.0..6.0f64, 1 => Just(f64::NAN), 1 => -1e6..1e6f64],
                    2..=2,
                ),
                prop_oneof![-0.6..0.6f64, Just(f64::INFINITY)],
                prop::collection::vec(answer_strategy(), 4),
            ),
            1..40,
        ),
    ) {
        let (design, name) = if ball_and_beam { (ball(), "ball-and-beam") } else { (paper(), "paper-example") };
        let selection = if longest { Selection::Longest } else { Selection::Shortest };
        let mut c = Controller::new(
            Arc::clone(&design),
            config(name, vec![2, 5, 9], selection, limit, edge),
        ).unwrap();
        for (y, r, answers) in steps {
            let before = c.output().clone();
            match c.begin_step(&y, r) {
                Ok(outgoing) => {
                    let arrived: Vec<Arrived> = outgoing
                        .iter()
                        .zip(answers.iter().cycle())
                        .filter_map(|(o, a)| respond(&design, o, a))
                        .collect();
                    c.finish_step(arrived);
                }
                Err(_) => prop_assert_eq!(c.output(), &before),
            }
            check_output(&design, &c)?;
        }
        let s = c.stats();
        prop_assert_eq!(s.local + s.assisted + s.transition, s.steps);
    }

    #[test]
    fn gradual_shift_is_a_monotone_blend_of_lqr_and_plan_unless_the_guard_keeps_the_bounds(
        tau in prop_oneof![Just(0.0), 0.1..20.0f64, Just(f64::INFINITY)],
        // Where the MPC of horizon 10 is feasible: the second state within half its
        // bound of 0.2 (20,000 cases were; at 0.15 a few near x1 = -2 are not, and the
        // full +-2 made nine requests in ten infeasible, so they tested nothing).
        y0 in (-2.0..2.0f64, -0.1..0.1f64).prop_map(|(a, b)| vec![a, b]),
        r in -1.0..1.0f64,
        ys in prop::collection::vec(prop::collection::vec(-4.0..4.0f64, 2..=2), 12),
    ) {
        let design = paper();
        let spec = &design.spec;
        let mut c = Controller::new(
            Arc::clone(&design),
            Config {
                gradual: GradualConfig { time_constant_samples: tau },
                ..config("paper-example", vec![10], Selection::Shortest, 0.0, false)
            },
        ).unwrap();
        let out = c.begin_step(&y0, r).unwrap();
        let response = engine().solve(&out[0].request).unwrap();
        prop_assert_eq!(response.results[0].status, Status::Optimal, "y0 {:?}, r {}", y0, r);
        let inputs = response.results[0].inputs.clone().unwrap();
        let arrived = Arrived { node: Node::Cloud, response };
        let o = c.finish_step(vec![arrived]).clone();
        prop_assert_eq!(o.mode, Mode::Assisted);
        prop_assert_eq!(&o.u, &inputs[0]);
        let eq = design.equilibrium_for_first_state(r).unwrap();
        let mut last_beta = 0.0;
        for (j, y) in ys.iter().enumerate().map(|(i, y)| (i + 1, y)) {
            let guarded = c.stats().guarded;
            c.begin_step(y, r).unwrap();
            let o = c.finish_step(Vec::new()).clone();
            if j >= 10 {
                prop_assert_eq!(o.mode, Mode::Local);
                prop_assert_eq!(o.beta, 1.0);
                continue;
            }
            prop_assert_eq!(o.mode, Mode::Transition);
            prop_assert!(o.beta >= last_beta, "beta fell from {} to {}", last_beta, o.beta);
            last_beta = o.beta;
            let x = DVector::from_column_slice(&o.x_hat);
            let u_lqr = design.saturate(&design.lqr_input(&x, &eq))[0];
            let u_mpc = inputs[j][0];
            let blend = o.beta * u_lqr + (1.0 - o.beta) * u_mpc;
            let next = |u: f64| &spec.a * &x + &spec.b * DVector::from_column_slice(&[u]);
            if c.stats().guarded == guarded {
                // The blend of eq. (gradual), exactly.
                let (lo, hi) = (u_lqr.min(u_mpc), u_lqr.max(u_mpc));
                prop_assert!(o.u[0] >= lo - 1e-12 && o.u[0] <= hi + 1e-12,
                    "u = {} not between lqr {} and mpc {}", o.u[0], u_lqr, u_mpc);
                prop_assert!((o.u[0] - blend).abs() < 1e-12);
            } else {
                // The blend would have left the bounds; the input applied keeps them.
                prop_assert!(!design.state_admissible(&next(blend), 0.0));
                prop_assert!(design.state_admissible(&next(o.u[0]), 0.0),
                    "guarded u = {} leaves the bounds: {}", o.u[0], next(o.u[0]));
            }
        }
    }

    #[test]
    fn a_plan_is_used_exactly_when_an_independent_check_certifies_it(
        which in 0..3usize,
        y in prop::collection::vec(-0.6..0.6f64, 3..=3),
        r in -0.5..0.5f64,
        horizon in 1..12u32,
        draw in prop::collection::vec(0.0..=1.0f64, 1..12),
        lie in prop_oneof![3 => Just(None), 1 => (0..40usize, -1e-3..1e-3f64).prop_map(Some)],
    ) {
        let (design, name) = match which {
            0 => (paper(), "paper-example"),
            1 => (paper_without_terminal(), "paper-example"),
            _ => (ball(), "ball-and-beam"),
        };
        let paper_example = which < 2;
        let y: Vec<f64> = y[..design.spec.outputs()].iter().map(|v| v * if paper_example { 5.0 } else { 1.0 }).collect();
        let mut c = Controller::new(
            Arc::clone(&design),
            config(name, vec![horizon], Selection::Shortest, 0.0, false),
        ).unwrap();
        let Ok(out) = c.begin_step(&y, r) else { return Ok(()); };
        let req = &out[0].request;
        // Honest random inputs, scaled towards the LQR's range so that some plans pass.
        let mut result = plan(&design, &req.state, horizon, &draw.iter().map(|t| 0.5 + 0.2 * (t - 0.5)).collect::<Vec<_>>());
        if let Some((at, by)) = lie {
            let states = result.states.as_mut().unwrap();
            let n = states[0].len();
            let at = at % (states.len() * n);
            states[at / n][at % n] += by;
        }
        let want = reference_verdict(&design, &req.state, r, &result);
        let response = SolveResponse {
            request_id: None,
            seq: req.seq,
            problem: name.into(),
            fingerprint: Some(design.spec.fingerprint()),
            results: vec![result],
            total_time_us: 1,
        };
        let o = c.finish_step(vec![Arrived { node: Node::Cloud, response }]).clone();
        let got = c.step_discards().first().map(|d| d.reason);
        prop_assert_eq!(got, want);
        prop_assert_eq!(o.mode == Mode::Assisted, want.is_none());
    }

    #[test]
    fn the_function_accepts_exactly_the_states_the_controller_snaps_onto_a_bound(
        ball_and_beam in any::<bool>(),
        // Per state: where in its range, or how many allowances beyond which bound.
        draws in prop::collection::vec(
            prop_oneof![
                2 => (0.0..=1.0f64).prop_map(|t| (0, t)),
                1 => (0.0..=1.0f64).prop_map(|t| (1, t)),
                1 => (0.0..=1.0f64).prop_map(|t| (-1, t)),
                1 => (1.0001..3.0f64).prop_map(|t| (1, t)),
                1 => (1.0001..3.0f64).prop_map(|t| (-1, t)),
            ],
            4..=4,
        ),
    ) {
        let (design, name) = if ball_and_beam { (ball(), "ball-and-beam") } else { (paper(), "paper-example") };
        let spec = &design.spec;
        let n = spec.states();
        let mut real_violation = false;
        let state: Vec<f64> = (0..n)
            .map(|i| {
                let (lo, hi) = (spec.x_min[i], spec.x_max[i]);
                let (side, t) = draws[i];
                let v = match side {
                    0 => lo + t * (hi - lo),
                    1 => hi + t * tolerance::allowance(BOUND_TOL, hi),
                    _ => lo - t * tolerance::allowance(BOUND_TOL, lo),
                };
                real_violation |= side != 0 && t > 1.0;
                // What the controller sends for a predicted state `v`.
                tolerance::snap(v, lo, hi)
            })
            .collect();
        let request = mpc_protocol::SolveRequest {
            problem: Some(name.into()),
            spec: None,
            state: state.clone(),
            reference: None,
            horizons: vec![1],
            ..Default::default()
        };
        let result = &engine().solve(&request).unwrap().results[0];
        let rejected = result.status == Status::Infeasible
            && result.message.as_deref().is_some_and(|m| m.contains("outside its bounds"));
        prop_assert_eq!(rejected, real_violation, "state {:?}: {:?}", state, result);
    }

    #[test]
    fn saved_state_restores_to_the_same_behaviour(
        draws in prop::collection::vec(prop::collection::vec(0.0..=1.0f64, 1..6), 1..10),
        drop in prop::collection::vec(any::<bool>(), 10),
        ys in prop::collection::vec(prop::collection::vec(-0.5..0.5f64, 2..=2), 20),
    ) {
        let design = ball();
        let cfg = config("ball-and-beam", vec![6, 8], Selection::Shortest, 0.4, true);
        let mut a = Controller::new(Arc::clone(&design), cfg.clone()).unwrap();
        let feed = |c: &mut Controller, y: &[f64], k: usize| {
            let out = c.begin_step(y, 0.3).unwrap();
            let arrived: Vec<Arrived> = if drop[k % drop.len()] {
                Vec::new()
            } else {
                out.iter()
                    .filter_map(|o| {
                        let answer = if draws[k % draws.len()][0] < 0.5 {
                            Answer::Mpc
                        } else {
                            Answer::Valid(draws[k % draws.len()].clone())
                        };
                        respond(&design, o, &answer)
                    })
                    .collect()
            };
            c.finish_step(arrived).clone()
        };
        for (k, y) in ys[..10].iter().enumerate() {
            feed(&mut a, y, k);
        }
        let bytes = a.save_state();
        let mut b = Controller::new(Arc::clone(&design), cfg).unwrap();
        b.restore_state(&bytes).unwrap();
        prop_assert_eq!(b.save_state(), bytes);
        for (k, y) in ys[10..].iter().enumerate() {
            prop_assert_eq!(feed(&mut a, y, k + 10), feed(&mut b, y, k + 10));
        }
        prop_assert_eq!(a.stats(), b.stats());
    }

    #[test]
    fn corrupt_states_never_panic_or_break_the_output(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..4),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let design = paper();
        let mut a = Controller::new(Arc::clone(&design), config("paper-example", vec![3], Selection::Shortest, 0.0, false)).unwrap();
        let out = a.begin_step(&[1.0, 0.1], 0.0).unwrap();
        let arrived: Vec<Arrived> = out.iter().filter_map(|o| respond(&design, o, &Answer::Mpc)).collect();
        a.finish_step(arrived);
        prop_assert_eq!(a.output().mode, Mode::Assisted);
        a.begin_step(&[1.0, 0.1], 0.0).unwrap();
        let mut bytes = a.save_state();
        for (i, v) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= v;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len()));
        }
        let mut b = Controller::new(Arc::clone(&design), config("paper-example", vec![3], Selection::Shortest, 0.0, false)).unwrap();
        let pristine = b.save_state();
        match b.restore_state(&bytes) {
            Err(_) => prop_assert_eq!(b.save_state(), pristine),
            Ok(()) => {
                check_output(&design, &b)?;
                // Whatever was restored, stepping on keeps the output sound.
                if b.begin_step(&[0.5, 0.0], 0.0).is_ok() {
                    b.finish_step(Vec::new());
                }
                check_output(&design, &b)?;
            }
        }
    }
}

/// The certification rules of `controller_fmu::core::certify`'s docs, written out again
/// from the docs alone: each rule over the whole plan before the next, in the documented
/// order, and the first that fails names the verdict (`None`: certified). Linear
/// models only.
#[allow(clippy::needless_range_loop)] // index form, as the rules are written
fn reference_verdict(
    design: &Design,
    x_req: &[f64],
    r: f64,
    result: &HorizonResult,
) -> Option<DiscardReason> {
    let spec = &design.spec;
    let (n, m) = (spec.states(), spec.inputs());
    let h = result.horizon as usize;
    let on = |v: f64, lo: f64, hi: f64| {
        v >= lo - BOUND_TOL * (1.0 + lo.abs()) && v <= hi + BOUND_TOL * (1.0 + hi.abs())
    };
    let same = |theirs: f64, ours: f64| (theirs - ours).abs() <= MODEL_TOL * (1.0 + ours.abs());
    // 1. Well formed.
    let (Some(inputs), Some(states)) = (result.inputs.as_ref(), result.states.as_ref()) else {
        return Some(DiscardReason::Malformed);
    };
    let finite = |rows: &Rows, len| {
        rows.iter()
            .all(|r: &[f64]| r.len() == len && r.iter().all(|v| v.is_finite()))
    };
    if inputs.len() != h || states.len() != h + 1 || !finite(inputs, m) || !finite(states, n) {
        return Some(DiscardReason::Malformed);
    }
    // 2. Input bounds.
    if (0..h).any(|k| (0..m).any(|i| !on(inputs[k][i], spec.u_min[i], spec.u_max[i]))) {
        return Some(DiscardReason::InputBound);
    }
    // 3. The requested state.
    if (0..n).any(|i| !same(states[0][i], x_req[i])) {
        return Some(DiscardReason::FirstState);
    }
    // 4. This model: the controller's own roll-out x̄.
    let mut rollout = vec![DVector::from_column_slice(x_req)];
    for k in 0..h {
        let next = &spec.a * &rollout[k] + &spec.b * DVector::from_column_slice(&inputs[k]);
        rollout.push(next);
    }
    if (1..=h).any(|k| (0..n).any(|i| !same(states[k][i], rollout[k][i]))) {
        return Some(DiscardReason::Model);
    }
    // 5. State bounds of x̄_1 .. x̄_N (.. x̄_{N-1} without a terminal set).
    let last = match spec.terminal {
        TerminalKind::Invariant => h,
        TerminalKind::None => h - 1,
    };
    if (1..=last).any(|k| (0..n).any(|i| !on(rollout[k][i], spec.x_min[i], spec.x_max[i]))) {
        return Some(DiscardReason::StateBound);
    }
    // 6. The terminal set of the request's reference.
    if spec.terminal == TerminalKind::None {
        return None;
    }
    let eq = design.equilibrium_for_first_state(r).unwrap();
    let set = design.terminal.as_ref().unwrap();
    let rhs = set.rhs(&eq.theta);
    let lhs = &set.h_e * (&rollout[h] - &eq.x);
    (0..rhs.len())
        .any(|i| lhs[i] - rhs[i] > TERMINAL_TOL * (1.0 + rhs[i].abs()))
        .then_some(DiscardReason::Terminal)
}
