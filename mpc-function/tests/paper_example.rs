//! The example of the paper's section IV.E on `paper-example`: from (3.0, 0.15) the MPC
//! is infeasible for N < 9 and optimal for N >= 9 with a saturated first input; from
//! alpha = (-1, 0.16), inside the terminal set, it is optimal for every N and equals the LQR.

use mpc_function::{Engine, EngineConfig, SolverKind};
use mpc_protocol::{SolveRequest, Status};

/// The responses of engines that solve every horizon and that derive longer horizons from
/// shorter ones (as the binary does), with the Riccati solver (the default) and with
/// Clarabel: the example must hold for all four.
fn solve(state: [f64; 2], horizons: Vec<u32>) -> Vec<mpc_protocol::SolveResponse> {
    [
        (false, SolverKind::Riccati),
        (true, SolverKind::Riccati),
        (false, SolverKind::Clarabel),
        (true, SolverKind::Clarabel),
    ]
    .into_iter()
    .map(|(derive_from_shorter, solver)| {
        let engine = Engine::with_catalog(EngineConfig {
            derive_from_shorter,
            solver,
            ..EngineConfig::default()
        })
        .unwrap();
        engine
            .solve(&SolveRequest {
                problem: Some("paper-example".into()),
                state: state.to_vec(),
                horizons: horizons.clone(),
                ..SolveRequest::default()
            })
            .unwrap()
    })
    .collect()
}

#[test]
fn from_3_0_15_infeasible_below_9_and_saturated_from_9() {
    let responses = solve([3.0, 0.15], (1..=30).collect());
    for result in responses.iter().flat_map(|r| &r.results) {
        if result.horizon < 9 {
            assert_eq!(result.status, Status::Infeasible, "N = {}", result.horizon);
            assert!(result.inputs.is_none());
        } else {
            assert_eq!(result.status, Status::Optimal, "N = {}", result.horizon);
            let u0 = result.inputs.as_ref().unwrap()[0][0];
            assert!(
                (u0 + 1.75).abs() < 1e-5,
                "N = {}: u0 = {u0}",
                result.horizon
            );
        }
    }
}

#[test]
fn from_alpha_optimal_for_every_horizon_with_the_lqr_input() {
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();
    let design = engine.design("paper-example").unwrap();
    let alpha = [-1.0, 0.16];
    let lqr = -(design.k[(0, 0)] * alpha[0] + design.k[(0, 1)] * alpha[1]);
    assert!((lqr + 0.2457).abs() < 5e-5, "-K alpha = {lqr}");
    let responses = solve(alpha, (1..=40).collect());
    for result in responses.iter().flat_map(|r| &r.results) {
        assert_eq!(result.status, Status::Optimal, "N = {}", result.horizon);
        let inputs = result.inputs.as_ref().unwrap();
        let states = result.states.as_ref().unwrap();
        assert!(
            (inputs[0][0] - lqr).abs() < 1e-5,
            "N = {}: {}",
            result.horizon,
            inputs[0][0]
        );
        // Predicted states follow the model from the request state.
        assert_eq!(states[0], alpha);
        for k in 0..inputs.len() {
            for i in 0..2 {
                let next = design.spec.a[(i, 0)] * states[k][0]
                    + design.spec.a[(i, 1)] * states[k][1]
                    + design.spec.b[(i, 0)] * inputs[k][0];
                assert!((next - states[k + 1][i]).abs() < 1e-12);
            }
        }
    }
}

/// Regression: a controller that sends the prediction of a plan this function returned
/// sees the state bounds met only to solver tolerance (x2 = -0.20000000002); such a
/// state is on the bound, not outside it. Clearly outside stays infeasible.
#[test]
fn state_on_a_bound_within_rounding_is_accepted() {
    let on_bound = solve([0.5, -0.2 - 2e-11], vec![10, 20]);
    for result in on_bound.iter().flat_map(|r| &r.results) {
        assert_eq!(result.status, Status::Optimal, "{:?}", result.message);
    }
    let outside = solve([0.5, -0.2 - 1e-3], vec![10]);
    for result in outside.iter().flat_map(|r| &r.results) {
        assert_eq!(result.status, Status::Infeasible);
        assert!(result.message.as_deref().unwrap_or("").contains("state[1]"));
    }
}
