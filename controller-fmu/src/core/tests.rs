//! Unit tests of the controller: requests, selection, validation, gradual shift, edge
//! strategy, local mode, errors and the state format. They reach the core's private
//! state, so they sit in one child module of `core` (about 900 lines) rather than in
//! several, which would each need the same fixtures.

use std::sync::{Arc, OnceLock};

use mpc_protocol::{Rows, SolveResponse, Status};
use nalgebra::DVector;
use plant_model::{Design, catalog};
// `rollout`: the saturated LQR in closed loop, a plan that passes every check;
// `honest`: given inputs with the states the model predicts.
use test_support::{lqr_rollout as rollout, rollout as honest};

use super::*;

// Numbers that are not finite: the estimate, the model, the LQR, the transition.
mod numerical;

fn design(name: &str) -> Arc<Design> {
    static PAPER: OnceLock<Arc<Design>> = OnceLock::new();
    static BALL: OnceLock<Arc<Design>> = OnceLock::new();
    static NONLINEAR: OnceLock<Arc<Design>> = OnceLock::new();
    let cell = match name {
        "paper-example" => &PAPER,
        "ball-and-beam" => &BALL,
        "ball-and-beam-nonlinear" => &NONLINEAR,
        _ => panic!("no test design {name}"),
    };
    cell.get_or_init(|| Arc::new(Design::new(catalog::get(name).unwrap()).unwrap()))
        .clone()
}

fn paper(config: impl FnOnce(&mut Config)) -> Controller {
    let mut c = Config {
        cloud: true,
        horizons: vec![5, 8, 10],
        ..Config::new("paper-example")
    };
    config(&mut c);
    Controller::new(design("paper-example"), c).unwrap()
}

/// Answers a request with a valid rollout for each horizon asked.
fn answer(design: &Design, out: &Outgoing) -> Arrived {
    let req = &out.request;
    Arrived {
        node: out.node,
        response: SolveResponse {
            request_id: req.request_id.clone(),
            seq: req.seq,
            problem: req.problem.clone().unwrap(),
            fingerprint: req.fingerprint.clone(),
            results: req
                .horizons
                .iter()
                .map(|&h| rollout(design, &req.state, req.reference.as_deref(), h))
                .collect(),
            total_time_us: 500,
        },
    }
}

/// Answers every request with the real MPC function (in process): optimal plans are
/// certified, infeasible horizons say so.
fn mpc_answer_all(outgoing: &[Outgoing]) -> Vec<Arrived> {
    static ENGINE: OnceLock<mpc_function::Engine> = OnceLock::new();
    let engine = ENGINE.get_or_init(|| {
        mpc_function::Engine::with_catalog(mpc_function::EngineConfig::default()).unwrap()
    });
    // Without the request's deadline: these tests are about what the answers say, and a
    // loaded machine (tests in parallel) must not turn them into skipped horizons.
    outgoing
        .iter()
        .map(|o| Arrived {
            node: o.node,
            response: engine
                .solve(&mpc_protocol::SolveRequest {
                    deadline_ms: None,
                    ..o.request.clone()
                })
                .unwrap(),
        })
        .collect()
}

fn answer_all(design: &Design, outgoing: &[Outgoing]) -> Vec<Arrived> {
    outgoing.iter().map(|o| answer(design, o)).collect()
}

fn vec(v: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(v)
}

#[test]
fn local_mode_is_the_saturated_lqr_on_the_prediction() {
    let d = design("paper-example");
    let mut c = Controller::new(d.clone(), Config::new("paper-example")).unwrap();
    assert_eq!(c.output().u, vec![0.0]);
    assert_eq!(
        (c.output().mode, c.output().horizon, c.output().beta),
        (Mode::Local, 0, 1.0)
    );
    // Near the origin the LQR is unsaturated: u_1 = -K (A y_0 + B u_0) with u_0 = 0.
    let y = [0.1, 0.01];
    assert!(c.begin_step(&y, 0.0).unwrap().is_empty());
    let out = c.finish_step(Vec::new()).clone();
    let x_pred = &d.spec.a * vec(&y);
    let want = -(&d.k * &x_pred)[0];
    assert!(want.abs() < 1.75);
    assert!((out.u[0] - want).abs() < 1e-12, "{} vs {want}", out.u[0]);
    assert_eq!(out.x_hat, x_pred.iter().copied().collect::<Vec<_>>());
    assert_eq!((out.mode, out.horizon, out.beta), (Mode::Local, 0, 1.0));
    // Far out it saturates.
    c.begin_step(&[3.0, 0.15], 0.0).unwrap();
    assert_eq!(c.finish_step(Vec::new()).u, vec![-1.75]);
    // The next prediction uses the input actually applied.
    c.begin_step(&[3.0, 0.15], 0.0).unwrap();
    c.finish_step(Vec::new());
    let x_pred = &d.spec.a * vec(&[3.0, 0.15]) + &d.spec.b * -1.75;
    assert_eq!(c.output().x_hat, x_pred.iter().copied().collect::<Vec<_>>());
    assert_eq!(c.stats().local, 3);
}

#[test]
fn per_horizon_requests_carry_the_prediction_and_the_next_seq() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    assert_eq!(out.len(), 3);
    let x_pred: Vec<f64> = (&d.spec.a * vec(&[1.0, 0.1])).iter().copied().collect();
    for (o, h) in out.iter().zip([5, 8, 10]) {
        assert_eq!(o.node, Node::Cloud);
        let r = &o.request;
        assert_eq!(r.horizons, vec![h]);
        assert_eq!(r.seq, Some(1));
        assert_eq!(r.problem.as_deref(), Some("paper-example"));
        assert_eq!(r.state, x_pred);
        assert_eq!(r.reference, None);
        assert_eq!(r.deadline_ms, Some(45.0));
        assert_eq!(r.request_id.as_deref(), Some(format!("1-c{h}").as_str()));
        assert!(r.spec.is_none());
    }
    c.finish_step(Vec::new());
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    assert!(out.iter().all(|o| o.request.seq == Some(2)));
    assert_eq!(c.stats().requests, 6);
}

#[test]
fn batch_fanout_sends_one_request_with_every_horizon() {
    let mut c = paper(|c| c.fanout = Fanout::Batch);
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].request.horizons, vec![5, 8, 10]);
    // Its answer is used like per-horizon answers.
    let arrived = answer_all(&design("paper-example"), &out);
    let o = c.finish_step(arrived);
    assert_eq!((o.mode, o.horizon), (Mode::Assisted, 5));
}

#[test]
fn the_set_point_is_completed_into_an_equilibrium_and_sent_unlimited() {
    let d = design("ball-and-beam");
    let mut c = Controller::new(
        d.clone(),
        Config {
            cloud: true,
            horizons: vec![6],
            setpoint_limit: 0.4,
            ..Config::new("ball-and-beam")
        },
    )
    .unwrap();
    let out = c.begin_step(&[0.0, 0.0], 0.52).unwrap();
    let reference = out[0].request.reference.clone().unwrap();
    assert_eq!(reference.len(), 3);
    assert!((reference[0] - 0.52).abs() < 1e-12);
    assert!(reference[1].abs() < 1e-12 && reference[2].abs() < 1e-12);
    // Locally, the LQR tracks the limited set-point 0 + 0.4.
    let u = c.finish_step(Vec::new()).u[0];
    let eq = d.equilibrium_for_first_state(0.4).unwrap();
    let want = d.saturate(&d.lqr_input(&DVector::zeros(3), &eq))[0];
    assert!((u - want).abs() < 1e-12, "{u} vs {want}");
    let unlimited = d.equilibrium_for_first_state(0.52).unwrap();
    assert!((d.lqr_input(&DVector::zeros(3), &unlimited)[0] - u).abs() > 1e-3);
}

#[test]
fn shortest_or_longest_valid_horizon_is_selected() {
    let d = design("paper-example");
    for (selection, want) in [(Selection::Shortest, 5), (Selection::Longest, 10)] {
        let mut c = paper(|c| c.selection = selection);
        let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
        let mut arrived = answer_all(&d, &out);
        arrived.reverse();
        let o = c.finish_step(arrived).clone();
        assert_eq!((o.mode, o.horizon, o.beta), (Mode::Assisted, want, 0.0));
        let plan = rollout(&d, &out[0].request.state, None, want);
        assert_eq!(o.u, plan.inputs.unwrap()[0]);
        assert_eq!(c.stats().valid, 3);
    }
}

#[test]
fn infeasible_skipped_and_failed_results_are_counted_not_used() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let mut arrived = answer_all(&d, &out);
    for (a, status) in arrived
        .iter_mut()
        .zip([Status::Infeasible, Status::Skipped, Status::Failed])
    {
        let r = &mut a.response.results[0];
        r.status = status;
        r.inputs = None;
        r.states = None;
    }
    let o = c.finish_step(arrived);
    assert_eq!(o.mode, Mode::Local);
    let s = c.stats();
    assert_eq!((s.infeasible, s.skipped, s.failed, s.valid), (1, 1, 1, 0));
}

/// Each corruption of a valid answer, and the counter it must land in.
#[test]
fn every_invalid_response_is_discarded_and_counted() {
    let d = design("paper-example");
    type Corrupt = fn(&mut Arrived);
    let cases: Vec<(&str, Corrupt, Option<DiscardReason>)> = vec![
        ("stale seq", |a| a.response.seq = Some(99), None),
        ("no seq", |a| a.response.seq = None, None),
        (
            "other problem",
            |a| a.response.problem = "ball-and-beam".into(),
            Some(DiscardReason::Problem),
        ),
        (
            "horizon not asked",
            |a| {
                let r = rollout(&design("paper-example"), &[0.0, 0.0], None, 3);
                a.response.results[0] = r;
            },
            Some(DiscardReason::Horizon),
        ),
        (
            "from the edge, which was not asked",
            |a| a.node = Node::Edge,
            Some(DiscardReason::Horizon),
        ),
        (
            "input above bound",
            |a| a.response.results[0].inputs.as_mut().unwrap()[2][0] = 1.76,
            Some(DiscardReason::InputBound),
        ),
        (
            "input below bound",
            |a| a.response.results[0].inputs.as_mut().unwrap()[0][0] = -2.0,
            Some(DiscardReason::InputBound),
        ),
        (
            "first state differs",
            |a| a.response.results[0].states.as_mut().unwrap()[0][1] += 1e-3,
            Some(DiscardReason::FirstState),
        ),
        (
            "NaN state",
            |a| a.response.results[0].states.as_mut().unwrap()[3][0] = f64::NAN,
            Some(DiscardReason::Malformed),
        ),
        (
            "infinite input",
            |a| a.response.results[0].inputs.as_mut().unwrap()[1][0] = f64::INFINITY,
            Some(DiscardReason::Malformed),
        ),
        (
            "short plan",
            |a| {
                edit_rows(a.response.results[0].inputs.as_mut().unwrap(), |rows| {
                    rows.pop();
                });
            },
            Some(DiscardReason::Malformed),
        ),
        (
            "wide row",
            |a| {
                edit_rows(a.response.results[0].states.as_mut().unwrap(), |rows| {
                    rows[2].push(0.0);
                });
            },
            Some(DiscardReason::Malformed),
        ),
        (
            "no inputs",
            |a| a.response.results[0].inputs = None,
            Some(DiscardReason::Malformed),
        ),
        (
            "NaN cost",
            |a| a.response.results[0].cost = Some(f64::NAN),
            Some(DiscardReason::Malformed),
        ),
        (
            "states that lie",
            |a| a.response.results[0].states.as_mut().unwrap()[3][1] += 1e-3,
            Some(DiscardReason::Model),
        ),
        (
            "fingerprint of another spec",
            |a| a.response.fingerprint = Some(format!("sha256:{}", "0".repeat(64))),
            Some(DiscardReason::Fingerprint),
        ),
    ];
    for (name, corrupt, reason) in cases {
        let mut c = paper(|_| {});
        let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
        // The shortest (5) is corrupted; the valid 8 must be used instead.
        let mut arrived = answer_all(&d, &out);
        corrupt(&mut arrived[0]);
        let o = c.finish_step(arrived).clone();
        assert_eq!((o.mode, o.horizon), (Mode::Assisted, 8), "{name}");
        let s = *c.stats();
        assert_eq!(s.valid, 2, "{name}");
        match reason {
            None => assert_eq!((s.stale_seq, s.discarded.total()), (1, 0), "{name}"),
            Some(reason) => {
                assert_eq!((s.stale_seq, s.discarded.total()), (0, 1), "{name}");
                assert_eq!(s.discarded.get(reason), 1, "{name}: {:?}", s.discarded);
                let discards = c.step_discards();
                assert_eq!(discards.len(), 1, "{name}");
                assert_eq!(discards[0].reason, reason, "{name}");
                assert!(!discards[0].message.is_empty(), "{name}");
            }
        }
    }
}

#[test]
fn inputs_within_the_tolerance_are_accepted_and_saturated() {
    let mut c = paper(|c| c.horizons = vec![10]);
    // Measured where the prediction (u = 0) is (3, 0.15): there the MPC's first input is
    // the bound.
    let out = c.begin_step(&[2.695, 0.25564], 0.0).unwrap();
    let mut arrived = mpc_answer_all(&out);
    let first = &mut arrived[0].response.results[0].inputs.as_mut().unwrap()[0][0];
    assert!((*first + 1.75).abs() < 1e-7, "premise: u0 = {first}");
    // A QP solver meets its bounds to ~1e-8: still valid, applied as the bound itself.
    *first = -1.75 - 1e-8;
    let o = c.finish_step(arrived);
    assert_eq!((o.mode, o.horizon, o.u[0]), (Mode::Assisted, 10, -1.75));
}

#[test]
fn gradual_shift_walks_the_plan_then_falls_back_to_local() {
    let d = design("paper-example");
    let mut c = paper(|c| c.horizons = vec![10]);
    // The MPC's plan from (3, 0.15), then measurements of (1, 0.1): the plan's inputs
    // differ from what the LQR would do there.
    let out = c.begin_step(&[3.0, 0.15], 0.0).unwrap();
    let arrived = mpc_answer_all(&out);
    let inputs = arrived[0].response.results[0].inputs.clone().unwrap();
    let skew = |j: usize| inputs[j][0];
    let o = c.finish_step(arrived).clone();
    assert_eq!(
        (o.mode, o.horizon, o.beta, o.u[0]),
        (Mode::Assisted, 10, 0.0, skew(0))
    );
    let y = [1.0, 0.1];
    let gradual = GradualConfig::default();
    let mut last_beta = 0.0;
    for j in 1..10 {
        c.begin_step(&y, 0.0).unwrap();
        let x_pred = vec(&c
            .pending
            .as_ref()
            .unwrap()
            .x_pred
            .iter()
            .copied()
            .collect::<Vec<_>>());
        let u_lqr = d.saturate(&d.lqr_input(&x_pred, &d.origin()))[0];
        let o = c.finish_step(Vec::new()).clone();
        let beta = gradual.beta(j);
        assert_eq!((o.mode, o.horizon), (Mode::Transition, 10), "j = {j}");
        assert_eq!(o.beta, beta);
        assert!(beta > last_beta);
        last_beta = beta;
        let want = beta * u_lqr + (1.0 - beta) * skew(j);
        assert!(
            (o.u[0] - want).abs() < 1e-12,
            "j = {j}: {} vs {want}",
            o.u[0]
        );
    }
    // Sequence exhausted: local.
    c.begin_step(&y, 0.0).unwrap();
    let o = c.finish_step(Vec::new()).clone();
    assert_eq!((o.mode, o.horizon, o.beta), (Mode::Local, 0, 1.0));
    assert_eq!(
        (c.stats().assisted, c.stats().transition, c.stats().local),
        (1, 9, 1)
    );
    assert_eq!(
        c.stats().guarded,
        0,
        "the blend stays inside the bounds here"
    );
}

#[test]
fn a_new_response_interrupts_the_transition_at_once() {
    let d = design("paper-example");
    let mut c = paper(|c| c.horizons = vec![8]);
    let y = [1.0, 0.1];
    let out = c.begin_step(&y, 0.0).unwrap();
    c.finish_step(answer_all(&d, &out));
    for _ in 0..3 {
        c.begin_step(&y, 0.0).unwrap();
        assert_eq!(c.finish_step(Vec::new()).mode, Mode::Transition);
    }
    let out = c.begin_step(&[0.5, 0.0], 0.0).unwrap();
    let arrived = answer_all(&d, &out);
    let first = arrived[0].response.results[0].inputs.as_ref().unwrap()[0].to_vec();
    let o = c.finish_step(arrived).clone();
    assert_eq!((o.mode, o.beta, o.u.clone()), (Mode::Assisted, 0.0, first));
    // And the new plan is walked from its start.
    c.begin_step(&y, 0.0).unwrap();
    let o = c.finish_step(Vec::new());
    assert_eq!(
        (o.mode, o.beta),
        (Mode::Transition, GradualConfig::default().beta(1))
    );
}

#[test]
fn open_loop_gradual_config_follows_the_plan_exactly() {
    let mut c = paper(|c| {
        c.horizons = vec![5];
        c.gradual = GradualConfig::OPEN_LOOP;
    });
    let out = c.begin_step(&[2.0, 0.1], 0.0).unwrap();
    let arrived = mpc_answer_all(&out);
    let inputs = arrived[0].response.results[0].inputs.clone().unwrap();
    let mut applied = vec![c.finish_step(arrived).u[0]];
    for _ in 1..5 {
        // Measurements far from the prediction: open loop ignores them.
        c.begin_step(&[0.0, 0.0], 0.0).unwrap();
        let o = c.finish_step(Vec::new());
        assert_eq!((o.mode, o.beta), (Mode::Transition, 0.0));
        applied.push(o.u[0]);
    }
    assert_eq!(applied, inputs.row_major());
}

#[test]
fn edge_gets_the_horizon_in_use_and_the_longest_otherwise() {
    let d = design("paper-example");
    let mut c = paper(|c| c.edge = true);
    let edge_horizon = |out: &[Outgoing]| {
        let e: Vec<_> = out.iter().filter(|o| o.node == Node::Edge).collect();
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].request.horizons.len(), 1);
        e[0].request.horizons[0]
    };
    let y = [1.0, 0.1];
    // Start (local): the longest.
    let out = c.begin_step(&y, 0.0).unwrap();
    assert_eq!(out.len(), 4);
    assert_eq!(edge_horizon(&out), 10);
    // Assisted with 5 (from the cloud): the edge is asked 5 next.
    c.finish_step(answer_all(&d, &out));
    assert_eq!(c.output().horizon, 5);
    let out = c.begin_step(&y, 0.0).unwrap();
    assert_eq!(edge_horizon(&out), 5);
    // Only the edge answers: assisted from the edge, still 5.
    let edge_only: Vec<_> = out
        .iter()
        .filter(|o| o.node == Node::Edge)
        .map(|o| answer(&d, o))
        .collect();
    let o = c.finish_step(edge_only);
    assert_eq!((o.mode, o.horizon), (Mode::Assisted, 5));
    assert_eq!(c.stats().edge_used, 1);
    // Nothing arrives: transition, the edge is asked the longest.
    c.begin_step(&y, 0.0).unwrap();
    assert_eq!(c.finish_step(Vec::new()).mode, Mode::Transition);
    let out = c.begin_step(&y, 0.0).unwrap();
    assert_eq!(edge_horizon(&out), 10);
    // An edge answer with a horizon it was not asked is discarded.
    let mut wrong = answer(&d, out.iter().find(|o| o.node == Node::Edge).unwrap());
    wrong.response.results[0] = rollout(&d, &out[0].request.state, None, 8);
    c.finish_step(vec![wrong]);
    assert_eq!(c.stats().discarded.horizon, 1);
}

#[test]
fn edge_only_configuration_asks_only_the_edge() {
    let mut c = paper(|c| {
        c.cloud = false;
        c.edge = true;
    });
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].node, Node::Edge);
    // A cloud answer is not expected either.
    let d = design("paper-example");
    let mut cloud = answer(&d, &out[0]);
    cloud.node = Node::Cloud;
    assert_eq!(c.finish_step(vec![cloud]).mode, Mode::Local);
    assert_eq!(c.stats().discarded.horizon, 1);
}

#[test]
fn bad_measurements_are_rejected_and_the_output_stays() {
    let mut c = paper(|_| {});
    c.begin_step(&[3.0, 0.15], 0.0).unwrap();
    let before = c.finish_step(Vec::new()).clone();
    let saved = c.save_state();
    for (y, r, needle) in [
        (
            vec![1.0],
            0.0,
            "y has 1 entries, the problem has 2 measured outputs",
        ),
        (vec![1.0, f64::NAN], 0.0, "y[2] is not a finite number"),
        (vec![f64::INFINITY, 0.0], 0.0, "y[1] is not a finite number"),
        (vec![1.0, 0.0], f64::NAN, "r is not a finite number"),
        (
            vec![1e308, 1e308],
            0.0,
            "the model is not finite at x = [1e308, 1e308], u = [",
        ),
    ] {
        let err = c.begin_step(&y, r).unwrap_err().to_string();
        assert!(err.contains(needle), "{err}");
        assert_eq!(c.output(), &before);
    }
    // Nothing but the error counter moved.
    assert_eq!(c.stats().step_errors, 5);
    let mut restored = paper(|_| {});
    restored.restore_state(&saved).unwrap();
    assert_eq!(restored.stats().step_errors, 0);
    assert_eq!(restored.output(), c.output());
    assert_eq!(restored.next_seq, c.next_seq);
    assert_eq!(restored.x_prior, c.x_prior);
}

#[test]
fn a_set_point_without_equilibrium_is_rejected() {
    // x1+ = 0.5 x1: every equilibrium has x1 = 0, so only r = 0 can be tracked.
    let mut raw = catalog::raw("paper-example").unwrap();
    raw.a = Some(plant_model::spec::RawMatrix::Rows(vec![
        vec![0.5, 0.0],
        vec![0.0, 1.0],
    ]));
    raw.b = Some(plant_model::spec::RawMatrix::Rows(vec![
        vec![0.0],
        vec![1.0],
    ]));
    raw.terminal = Some("none".into());
    let d = Arc::new(Design::new(plant_model::ProblemSpec::from_raw(&raw).unwrap()).unwrap());
    let mut c = Controller::new(d, Config::new("fixed-first-state")).unwrap();
    let err = c.begin_step(&[0.0, 0.0], 1.0).unwrap_err().to_string();
    assert!(
        err.starts_with("set-point r = 1: the first state cannot be set"),
        "{err}"
    );
    assert_eq!(c.stats().step_errors, 1);
    assert!(c.begin_step(&[0.0, 0.0], 0.0).is_ok());
    // The ball and beam tracks any position.
    let mut ball = Controller::new(design("ball-and-beam"), Config::new("ball-and-beam")).unwrap();
    assert!(ball.begin_step(&[0.0, 0.0], 0.5).is_ok());
}

#[test]
fn finish_without_begin_changes_nothing() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let arrived = answer_all(&d, &out);
    c.finish_step(arrived.clone());
    let before = c.output().clone();
    // The same answers again, without a new sample: ignored.
    assert_eq!(c.finish_step(arrived), &before);
    assert_eq!(c.stats().stale_seq, 3);
}

#[test]
fn late_answers_of_an_earlier_sample_are_stale() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    let first = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    c.finish_step(Vec::new());
    c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let o = c.finish_step(answer_all(&d, &first));
    assert_eq!(o.mode, Mode::Local);
    assert_eq!(c.stats().stale_seq, 3);
}

#[test]
fn state_round_trip_continues_identically() {
    let d = design("ball-and-beam");
    let config = Config {
        cloud: true,
        edge: true,
        horizons: vec![6, 9],
        setpoint_limit: 0.4,
        ..Config::new("ball-and-beam")
    };
    let mut a = Controller::new(d.clone(), config.clone()).unwrap();
    let out = a.begin_step(&[0.1, 0.0], 0.3).unwrap();
    a.finish_step(answer_all(&d, &out));
    a.begin_step(&[0.12, 0.01], 0.3).unwrap();
    a.finish_step(Vec::new());
    // Mid-transition with a request pending.
    a.begin_step(&[0.13, 0.02], 0.3).unwrap();
    let bytes = a.save_state();
    let mut b = Controller::new(d.clone(), config).unwrap();
    b.restore_state(&bytes).unwrap();
    assert_eq!(b.save_state(), bytes);
    for k in 0..12 {
        let (oa, ob) = (
            a.finish_step(Vec::new()).clone(),
            b.finish_step(Vec::new()).clone(),
        );
        assert_eq!(oa, ob, "k = {k}");
        let y = [0.1 + 0.01 * f64::from(k), -0.01];
        assert_eq!(
            a.begin_step(&y, 0.3).unwrap(),
            b.begin_step(&y, 0.3).unwrap()
        );
    }
    assert_eq!(a.stats(), b.stats());
}

#[test]
fn bad_states_are_rejected_and_change_nothing() {
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    c.finish_step(answer_all(&design("paper-example"), &out));
    let good = c.save_state();
    let mut target = paper(|_| {});
    let pristine = target.save_state();
    let ball = Controller::new(design("ball-and-beam"), Config::new("ball-and-beam")).unwrap();
    let mut bad_version = good.clone();
    bad_version[4] = 9;
    let mut nan = good.clone();
    // The first f64 of the state (x_prior[0], after tag, version, dims, seq, flag).
    let at = 4 + 2 + 12 + 8 + 1;
    nan[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    let mut bad_flag = good.clone();
    bad_flag[at - 1] = 7;
    let mut trailing = good.clone();
    trailing.push(0);
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (Vec::new(), "bad tag"),
        (b"junk".to_vec(), "bad tag"),
        (bad_version, "version 9"),
        (ball.save_state(), "states = 3, this one has 2"),
        (good[..good.len() - 3].to_vec(), "truncated"),
        (good[..40].to_vec(), "truncated"),
        (trailing, "1 unexpected bytes"),
        (nan, "x_prior is invalid"),
        (bad_flag, "x_prior is invalid"),
    ];
    for (bytes, needle) in cases {
        let err = target.restore_state(&bytes).unwrap_err().to_string();
        assert!(err.contains(needle), "{needle}: {err}");
        assert_eq!(target.save_state(), pristine);
    }
    target.restore_state(&good).unwrap();
    assert_eq!(target.output(), c.output());
}

#[test]
fn bad_configurations_are_rejected_by_new() {
    let d = design("paper-example");
    let err = Controller::new(
        d.clone(),
        Config {
            horizons: vec![0],
            ..Config::new("paper-example")
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("horizon 0 is outside"), "{err}");
    let err = Controller::new(
        d,
        Config {
            setpoint_limit: f64::INFINITY,
            ..Config::new("paper-example")
        },
    )
    .unwrap_err();
    assert!(
        err.to_string().starts_with("setpoint_limit is inf"),
        "{err}"
    );
}

#[test]
fn input_bounds_away_from_zero_give_a_bounded_first_output() {
    // u in [0.5, 1]: the initial output is sat(0) = 0.5.
    let mut raw = catalog::raw("paper-example").unwrap();
    raw.u_min = Some(vec![0.5]);
    raw.u_max = Some(vec![1.0]);
    raw.terminal = Some("none".into());
    let spec = plant_model::ProblemSpec::from_raw(&raw).unwrap();
    let d = Arc::new(Design::new(spec).unwrap());
    let mut c = Controller::new(d, Config::new("paper-example")).unwrap();
    assert_eq!(c.output().u, vec![0.5]);
    c.begin_step(&[-3.0, -0.1], 0.0).unwrap();
    assert_eq!(c.finish_step(Vec::new()).u, vec![1.0]);
}

#[test]
fn rounding_size_bound_violations_are_snapped_in_requests_only() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    // y chosen so that the prediction A y is 1e-9 above x_max[1] = 0.2.
    let target = vec(&[1.0, 0.2 + 1e-9]);
    let y = d.spec.a.clone().try_inverse().unwrap() * &target;
    let out = c.begin_step(y.as_slice(), 0.0).unwrap();
    assert_eq!(out[0].request.state[1], 0.2);
    // A plan starting at the snapped state is valid; the estimate is not snapped.
    let o = c.finish_step(answer_all(&d, &out));
    assert_eq!(o.mode, Mode::Assisted);
    assert!(o.x_hat[1] > 0.2);
    // A real violation is sent as it is.
    let u = vec(&c.output().u);
    let y = d.spec.a.clone().try_inverse().unwrap() * (vec(&[1.0, 0.21]) - &d.spec.b * u);
    let out = c.begin_step(y.as_slice(), 0.0).unwrap();
    assert!((out[0].request.state[1] - 0.21).abs() < 1e-12);
}

/// One honest plan of horizon 10 answered from the paper example's state `y`: which
/// reason, if any, it is discarded for.
fn verdict(y: &[f64], inputs: &[f64]) -> (Mode, Option<DiscardReason>) {
    let d = design("paper-example");
    let mut c = paper(|c| c.horizons = vec![10]);
    let out = c.begin_step(y, 0.0).unwrap();
    let mut arrived = answer_all(&d, &out);
    arrived[0].response.results[0] = honest(&d, &out[0].request.state, inputs);
    let mode = c.finish_step(arrived).mode;
    (mode, c.step_discards().first().map(|d| d.reason))
}

#[test]
fn a_plan_whose_honest_states_leave_the_state_bounds_is_discarded() {
    // No input for ten samples from (3, 0.15): every input within bounds, the states
    // rolled out by this very model, and the second state swings past its bound.
    let d = design("paper-example");
    let x = [3.0, 0.15];
    let plan = honest(&d, &x, &[0.0; 10]);
    let states = plan.states.as_ref().unwrap();
    assert!(
        states.iter().any(|s| !d.state_admissible(&vec(s), 0.0)),
        "premise: the plan leaves the bounds"
    );
    assert_eq!(
        verdict(&x, &[0.0; 10]),
        (Mode::Local, Some(DiscardReason::StateBound))
    );
}

#[test]
fn a_plan_that_keeps_the_bounds_but_ends_outside_the_terminal_set_is_discarded() {
    // Full input from (1, 0.1): the states stay within the bounds for ten samples but
    // end where the LQR could no longer keep them.
    let d = design("paper-example");
    let x = [1.0, 0.1];
    let plan = honest(&d, &x, &[1.75; 10]);
    let states = plan.states.as_ref().unwrap();
    assert!(states.iter().all(|s| d.state_admissible(&vec(s), 0.0)));
    let last = vec(&states[10]);
    let terminal = d.terminal.as_ref().unwrap();
    assert!(
        !terminal.contains(&last, &d.origin().theta, 1e-6),
        "premise"
    );
    assert_eq!(
        verdict(&x, &[1.75; 10]),
        (Mode::Local, Some(DiscardReason::Terminal))
    );
}

#[test]
fn a_plan_for_another_model_is_discarded_even_with_the_right_fingerprint_missing() {
    // The function's model has the actuator gain 30% high: its plan predicts its own
    // states honestly, for a model this controller does not have. No fingerprint (an
    // old function): the model check still catches it.
    let d = design("paper-example");
    let mut skewed = d.spec.clone();
    skewed.b *= 1.3;
    let skewed = Design::new(skewed).unwrap();
    let mut c = paper(|c| c.horizons = vec![10]);
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let mut arrived = answer_all(&skewed, &out);
    arrived[0].response.fingerprint = None;
    assert_eq!(c.finish_step(arrived).mode, Mode::Local);
    assert_eq!(c.stats().discarded.model, 1);
    // With the function's fingerprint it is named as another spec before any plan is
    // looked at.
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let mut arrived = answer_all(&skewed, &out);
    arrived[0].response.fingerprint = Some(skewed.spec.fingerprint());
    c.finish_step(arrived);
    assert_eq!(c.stats().discarded.fingerprint, 1);
    let message = &c.step_discards()[0].message;
    assert!(message.contains(&skewed.spec.fingerprint()), "{message}");
    assert!(message.contains(c.fingerprint()), "{message}");
}

#[test]
fn every_request_carries_the_spec_fingerprint() {
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let want = design("paper-example").spec.fingerprint();
    assert!(!out.is_empty());
    for o in &out {
        assert_eq!(o.request.fingerprint.as_deref(), Some(want.as_str()));
    }
}

#[test]
fn an_honest_lqr_rollout_is_certified() {
    let d = design("paper-example");
    let mut c = paper(|_| {});
    let out = c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let o = c.finish_step(answer_all(&d, &out)).clone();
    assert_eq!((o.mode, o.horizon), (Mode::Assisted, 5));
    assert_eq!((c.stats().valid, c.stats().discarded.total()), (3, 0));
    assert!(c.step_discards().is_empty());
}

#[test]
fn the_guard_moves_a_blend_that_would_leave_the_bounds_to_the_nearest_safe_input() {
    // Ball-and-beam and the paper example; states at and near their bounds, blends
    // across the input range: the guard keeps what is safe, moves what is not to the
    // nearest safe input (checked against a fine grid), and keeps what cannot be saved.
    for name in ["paper-example", "ball-and-beam"] {
        let d = design(name);
        let spec = &d.spec;
        let (lo, hi) = (spec.u_min[0], spec.u_max[0]);
        let next = |x: &DVector<f64>, u: f64| &spec.a * x + &spec.b * vec(&[u]);
        let grid: Vec<f64> = (0..=2_000)
            .map(|i| lo + (hi - lo) * f64::from(i) / 2_000.0)
            .collect();
        let mut moved = 0;
        // States on a grid over the bounds (5 points per finite coordinate).
        let n = spec.states();
        let points = 5usize.pow(n as u32);
        for index in 0..points {
            let x = DVector::from_fn(n, |i, _| {
                let level = (index / 5usize.pow(i as u32)) % 5;
                let (a, b) = (spec.x_min[i], spec.x_max[i]);
                if a.is_finite() && b.is_finite() {
                    a + (b - a) * level as f64 / 4.0
                } else {
                    0.0
                }
            });
            for &u_b in &[lo, 0.5 * lo, 0.0, 0.5 * hi, hi] {
                let safe: Vec<f64> = grid
                    .iter()
                    .copied()
                    .filter(|&u| d.state_admissible(&next(&x, u), -1e-9))
                    .collect();
                match guard::guard(&d, &x, &vec(&[u_b])) {
                    guard::Guarded::Kept => {
                        assert!(d.state_admissible(&next(&x, u_b), 0.0), "{name} {x} {u_b}");
                    }
                    guard::Guarded::Moved(u) => {
                        moved += 1;
                        assert!(!d.state_admissible(&next(&x, u_b), 0.0));
                        assert!(d.state_admissible(&next(&x, u[0]), 0.0), "{name} {x} {u}");
                        assert!(u[0] >= lo && u[0] <= hi);
                        let nearest = safe
                            .iter()
                            .map(|v| (v - u_b).abs())
                            .fold(f64::INFINITY, f64::min);
                        assert!(
                            (u[0] - u_b).abs() <= nearest + 1e-3 * (hi - lo),
                            "{name}: moved {u_b} to {} but {nearest} away is safe",
                            u[0]
                        );
                    }
                    guard::Guarded::Impossible => {
                        assert!(safe.is_empty(), "{name} {x} {u_b}: safe inputs exist");
                    }
                    guard::Guarded::NotFinite(next) => {
                        panic!("{name} {x} {u_b}: the model is finite here, not {next}")
                    }
                }
            }
        }
        assert!(moved > 0, "{name}: the cases must exercise the guard");
    }
}

#[test]
fn the_guard_keeps_a_safe_blend_when_a_state_has_no_bound() {
    // Regression: the guard's own bound check computed 0 · inf = NaN for an unbounded
    // state and called every blend unsafe.
    let mut spec = design("paper-example").spec.clone();
    spec.x_min[1] = f64::NEG_INFINITY;
    spec.x_max[1] = f64::INFINITY;
    spec.terminal = plant_model::TerminalKind::None;
    let d = Design::new(spec).unwrap();
    assert_eq!(
        guard::guard(&d, &vec(&[1.0, 0.1]), &vec(&[0.0])),
        guard::Guarded::Kept
    );
}

/// Edits rows as vectors (to make them ragged, say).
fn edit_rows(rows: &mut Rows, edit: impl FnOnce(&mut Vec<Vec<f64>>)) {
    let mut vecs = rows.to_vecs();
    edit(&mut vecs);
    *rows = vecs.into();
}

#[test]
fn nonlinear_requests_carry_the_rest_of_the_plan_in_use_and_linear_ones_none() {
    let d = design("ball-and-beam-nonlinear");
    let config = Config {
        cloud: true,
        horizons: vec![22],
        // The first request designs the problem in the engine: no deadline.
        deadline_ms: 600_000.0,
        ..Config::new("ball-and-beam-nonlinear")
    };
    let mut c = Controller::new(d.clone(), config).unwrap();
    let y = [0.1, 0.0];
    let out = c.begin_step(&y, 0.2).unwrap();
    assert!(out[0].request.initial_inputs.is_none(), "no plan yet");
    let arrived = mpc_answer_all(&out);
    let result = &arrived[0].response.results[0];
    let plan = result
        .inputs
        .clone()
        .unwrap_or_else(|| panic!("{result:?}"));
    assert_eq!(c.finish_step(arrived).mode, Mode::Assisted);
    // Next sample: the plan's inputs from its second on; the sample after, from its third.
    for shift in 1..=2 {
        let out = c.begin_step(&y, 0.2).unwrap();
        let guess = out[0].request.initial_inputs.clone().unwrap();
        assert_eq!(guess.len(), plan.len() - shift);
        for (k, u) in guess.iter().enumerate() {
            assert_eq!(u, &plan[k + shift], "shift {shift}, row {k}");
        }
        c.finish_step(Vec::new());
    }
    // A linear spec's requests never carry one.
    let mut linear = paper(|c| c.horizons = vec![10]);
    let out = linear.begin_step(&[3.0, 0.15], 0.0).unwrap();
    linear.finish_step(mpc_answer_all(&out));
    assert_eq!(linear.output().mode, Mode::Assisted);
    let out = linear.begin_step(&[3.0, 0.15], 0.0).unwrap();
    assert!(out[0].request.initial_inputs.is_none());
}

#[test]
fn a_saved_state_keeps_the_clamped_reference_of_its_pending_request() {
    // A robust design: a set-point beyond the safe range is sent to the function as the
    // nearest one of the range; the restored pending request must be checked against
    // that same reference (it was recomputed from the unclamped set-point).
    let d = design("ball-and-beam-nonlinear");
    let range = d.robust.as_ref().expect("a robust set").setpoint_range;
    let r = range.1 + 0.1;
    let config = Config {
        cloud: true,
        horizons: vec![12],
        ..Config::new("ball-and-beam-nonlinear")
    };
    let mut a = Controller::new(d.clone(), config.clone()).unwrap();
    let out = a.begin_step(&[0.0, 0.0], r).unwrap();
    let sent = out[0].request.reference.clone().expect("a reference");
    assert!(
        (sent[0] - range.1).abs() < 1e-12,
        "{sent:?} for the range {range:?}"
    );
    let bytes = a.save_state();
    let mut b = Controller::new(d, config).unwrap();
    b.restore_state(&bytes).unwrap();
    let (pa, pb) = (a.pending.as_ref().unwrap(), b.pending.as_ref().unwrap());
    assert_eq!(pa.x_ref, pb.x_ref);
    assert_eq!(pa.terminal_rhs, pb.terminal_rhs);
    assert_eq!(pa.terminal_limit, pb.terminal_limit);
    assert_eq!(b.save_state(), bytes);
}
