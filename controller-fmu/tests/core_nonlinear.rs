//! The controller of a nonlinear spec (`ball-and-beam-nonlinear`): its prediction and
//! its certification of plans use the nonlinear model, one sample of the spec's
//! integrator, and nothing else.

use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller, DiscardReason, Mode};
use mpc_protocol::SolveResponse;
use nalgebra::DVector;
use plant_model::{Design, catalog};

fn design() -> Arc<Design> {
    Arc::new(Design::new(catalog::get("ball-and-beam-nonlinear").unwrap()).unwrap())
}

fn controller(design: &Arc<Design>) -> Controller {
    let config = Config {
        cloud: true,
        horizons: vec![12],
        ..Config::new("ball-and-beam-nonlinear")
    };
    Controller::new(Arc::clone(design), config).unwrap()
}

/// The LQR's inputs toward the origin from `x`, rolled out on the nonlinear model.
fn lqr_inputs(design: &Design, x: &[f64], horizon: usize) -> Vec<f64> {
    let mut x = DVector::from_column_slice(x);
    let mut inputs = Vec::new();
    for _ in 0..horizon {
        let u = design.saturate(&design.lqr_input(&x, &design.origin()));
        x = design.spec.model_step(&x, &u);
        inputs.extend(u.iter());
    }
    inputs
}

fn respond(
    out: &controller_fmu::core::Outgoing,
    result: mpc_protocol::HorizonResult,
) -> Vec<Arrived> {
    let req = &out.request;
    vec![Arrived {
        node: out.node,
        response: SolveResponse {
            request_id: req.request_id.clone(),
            seq: req.seq,
            problem: req
                .problem
                .clone()
                .unwrap_or_else(|| "ball-and-beam-nonlinear".into()),
            fingerprint: req.fingerprint.clone(),
            results: vec![result],
            total_time_us: 100,
        },
    }]
}

#[test]
fn the_prediction_is_one_sample_of_the_nonlinear_model() {
    let d = design();
    let mut c = controller(&d);
    // Ball at 0.2 m, beam tilted 0.5 rad: the nonlinear model rolls the ball by
    // 5/7 g sin(0.5), the linear one by 5/7 g 0.5.
    let out = c.begin_step(&[0.2, 0.5], 0.0).unwrap();
    let x_hat = DVector::from_column_slice(&[0.2, 0.0, 0.5]);
    let u = DVector::from_column_slice(&c.output().u);
    let want = d.spec.model_step(&x_hat, &u);
    let linear = &d.spec.a * &x_hat + &d.spec.b * &u;
    let got = &out[0].request.state;
    // (The first estimate is C^+ y, exact to rounding.)
    for i in 0..3 {
        assert!(
            (got[i] - want[i]).abs() < 1e-12,
            "state[{i}]: {} vs {}",
            got[i],
            want[i]
        );
    }
    assert!(
        (got[1] - linear[1]).abs() > 1e-3,
        "the linear prediction differs: {linear}"
    );
}

#[test]
fn nonlinear_plans_are_certified_and_linear_predictions_of_them_are_not() {
    let d = design();
    // Near rest, inside the (robust) terminal set: the LQR's plan is certified.
    let mut c = controller(&d);
    let out = c.begin_step(&[0.02, 0.01], 0.0).unwrap();
    let x_req = out[0].request.state.clone();
    let inputs = lqr_inputs(&d, &x_req, 12);
    let honest = test_support::rollout(&d, &x_req, &inputs);
    assert_eq!(c.finish_step(respond(&out[0], honest)).mode, Mode::Assisted);

    // From a tilted beam, the LQR's inputs with the states a linear model predicts: a
    // plan for another model, discarded, whatever its fingerprint says.
    let y = [0.3, 0.3];
    let mut c = controller(&d);
    let out = c.begin_step(&y, 0.0).unwrap();
    let x_req = out[0].request.state.clone();
    let inputs = lqr_inputs(&d, &x_req, 12);
    let linear = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
    let linear_plan = test_support::rollout(&linear, &x_req, &inputs);
    assert_eq!(
        c.finish_step(respond(&out[0], linear_plan)).mode,
        Mode::Local
    );
    let discards = c.step_discards();
    assert_eq!(discards.len(), 1);
    assert_eq!(
        discards[0].reason,
        DiscardReason::Model,
        "{}",
        discards[0].message
    );
}
