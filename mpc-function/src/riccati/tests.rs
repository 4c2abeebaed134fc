//! The Riccati solver's own tests; its agreement with Clarabel over random problems is
//! `tests/agreement.rs`.

use mpc_protocol::Status;
use plant_model::{Design, catalog};

use super::dense::{cholesky, cholesky_solve};
use super::{RiccatiSettings, RiccatiSolver, WarmStart};
use crate::clarabel::{HorizonSolver, SolverSettings};
use crate::qp::{Outcome, QpShape, Stage, Target};

fn design(name: &str) -> Design {
    Design::new(catalog::get(name).unwrap()).unwrap()
}

fn solve(shape: &QpShape, horizon: usize, x0: &[f64], target: &Target) -> Outcome {
    RiccatiSolver::new(shape, horizon, &RiccatiSettings::default())
        .unwrap()
        .solve(shape, x0, target)
}

/// Both plans have the same inputs, each within 1e-6.
fn assert_same_inputs(a: &Outcome, b: &Outcome) {
    let (a, b) = (a.inputs.as_ref().unwrap(), b.inputs.as_ref().unwrap());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
        assert!((x - y).abs() < 1e-6, "{x} vs {y}");
    }
}

#[test]
fn a_warm_start_holds_only_optimal_solutions_of_the_same_shape() {
    let d = design("paper-example");
    let shape = QpShape::new(&d);
    let target = shape.target(&d.origin());
    let settings = RiccatiSettings::default();
    let x0 = [3.0, 0.15];
    let mut warm = WarmStart::default();
    let mut n8 = RiccatiSolver::new(&shape, 8, &settings).unwrap();
    let mut n9 = RiccatiSolver::new(&shape, 9, &settings).unwrap();
    // An infeasible horizon leaves it empty; a start from empty is a cold start.
    assert_eq!(
        n8.solve_warm(&shape, &x0, &target, &mut warm).status,
        Status::Infeasible
    );
    assert!(warm.is_empty());
    let cold = n9.solve(&shape, &x0, &target);
    assert_eq!(n9.solve_warm(&shape, &x0, &target, &mut warm), cold);
    assert!(!warm.is_empty());
    // A start of another shape (ball-and-beam, 3 states) is ignored.
    let b = design("ball-and-beam");
    let b_shape = QpShape::new(&b);
    let b_target = b_shape.target(&b.origin());
    let b_x0 = [0.3, 0.0, 0.0];
    let mut b10 = RiccatiSolver::new(&b_shape, 10, &settings).unwrap();
    let b_cold = b10.solve(&b_shape, &b_x0, &b_target);
    assert_eq!(
        b10.solve_warm(&b_shape, &b_x0, &b_target, &mut warm),
        b_cold
    );
    // From its own neighbour it takes fewer iterations to the same plan.
    let mut b11 = RiccatiSolver::new(&b_shape, 11, &settings).unwrap();
    let b11_cold = b11.solve(&b_shape, &b_x0, &b_target);
    let b11_warm = b11.solve_warm(&b_shape, &b_x0, &b_target, &mut warm);
    assert!(b11_warm.iterations < b11_cold.iterations, "{b11_warm:?}");
    assert_same_inputs(&b11_warm, &b11_cold);
}

#[test]
fn paper_example_infeasible_below_9_and_saturated_from_9() {
    let d = design("paper-example");
    let shape = QpShape::new(&d);
    let target = shape.target(&d.origin());
    for horizon in 1..=30 {
        let out = solve(&shape, horizon, &[3.0, 0.15], &target);
        if horizon < 9 {
            assert_eq!(out.status, Status::Infeasible, "N = {horizon}");
            assert!(out.iterations > 0, "N = {horizon}: decided by a solve");
        } else {
            assert_eq!(out.status, Status::Optimal, "N = {horizon}");
            let u0 = out.inputs.unwrap()[0][0];
            assert!((u0 + 1.75).abs() < 1e-5, "N = {horizon}: u0 = {u0}");
        }
    }
}

#[test]
fn inside_the_terminal_set_the_plan_is_the_lqr() {
    let d = design("paper-example");
    let shape = QpShape::new(&d);
    let target = shape.target(&d.origin());
    let alpha = [-1.0, 0.16];
    let lqr = -(d.k[(0, 0)] * alpha[0] + d.k[(0, 1)] * alpha[1]);
    for horizon in [1, 2, 5, 12, 40] {
        let out = solve(&shape, horizon, &alpha, &target);
        assert_eq!(out.status, Status::Optimal, "N = {horizon}");
        let u0 = out.inputs.as_ref().unwrap()[0][0];
        assert!((u0 - lqr).abs() < 1e-5, "N = {horizon}: {u0} vs {lqr}");
        assert!(out.terminal_inactive, "N = {horizon}");
    }
}

/// Cut short at every iteration limit, the solver is `failed` (or, once it has
/// converged, right): never an `optimal` that differs from Clarabel's.
#[test]
fn an_iteration_limit_gives_failed_never_a_wrong_optimal() {
    let d = design("ball-and-beam");
    let shape = QpShape::new(&d);
    let eq = d.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
    let target = shape.target(&eq);
    let x0 = [-0.52, 0.0, 0.0];
    let reference = HorizonSolver::new(&shape, 22, &SolverSettings::tight())
        .unwrap()
        .solve(&shape, &x0, &target);
    assert_eq!(reference.status, Status::Optimal);
    let full = solve(&shape, 22, &x0, &target);
    assert_eq!(full.status, Status::Optimal);
    assert!(full.iterations > 3);
    for max_iter in 1..full.iterations + 2 {
        let settings = RiccatiSettings {
            max_iter,
            ..RiccatiSettings::default()
        };
        let out = RiccatiSolver::new(&shape, 22, &settings)
            .unwrap()
            .solve(&shape, &x0, &target);
        if max_iter < full.iterations {
            assert_eq!(out.status, Status::Failed, "max_iter = {max_iter}");
            assert!(out.inputs.is_none());
            assert!(out.message.unwrap().contains("did not converge"));
        } else {
            assert_eq!(out.status, Status::Optimal, "max_iter = {max_iter}");
            assert_same_inputs(&out, &reference);
        }
    }
}

#[test]
fn one_solver_serves_every_reference_and_needs_no_history() {
    let d = design("ball-and-beam");
    let shape = QpShape::new(&d);
    let mut solver = RiccatiSolver::new(&shape, 14, &RiccatiSettings::default()).unwrap();
    let at = |r: f64| shape.target(&d.equilibrium_for_first_state(r).unwrap());
    let first = solver.solve(&shape, &[0.1, 0.0, 0.0], &at(0.52));
    for r in [-0.5, 0.3, 0.0, 0.51] {
        let out = solver.solve(&shape, &[-0.3, 0.2, 0.05], &at(r));
        assert_eq!(out.status, Status::Optimal, "r = {r}");
    }
    assert_eq!(solver.solve(&shape, &[0.1, 0.0, 0.0], &at(0.52)), first);
}

#[test]
fn mismatched_inputs_fail_and_zero_horizon_is_rejected() {
    let d = design("paper-example");
    let shape = QpShape::new(&d);
    let target = shape.target(&d.origin());
    let mut solver = RiccatiSolver::new(&shape, 5, &RiccatiSettings::default()).unwrap();
    assert_eq!(solver.solve(&shape, &[0.0], &target).status, Status::Failed);
    let other = design("ball-and-beam");
    let other_shape = QpShape::new(&other);
    let out = solver.solve(
        &other_shape,
        &[0.0; 3],
        &other_shape.target(&other.origin()),
    );
    assert_eq!(out.status, Status::Failed);
    assert!(RiccatiSolver::new(&shape, 0, &RiccatiSettings::default()).is_err());
    let bad = RiccatiSettings {
        tol: 0.0,
        ..RiccatiSettings::default()
    };
    assert!(bad.validate().unwrap_err().contains("tol"));
}

#[test]
fn cholesky_solves_and_rejects_indefinite_matrices() {
    let mut a = [4.0, 2.0, 2.0, 3.0];
    assert!(cholesky(&mut a, 2));
    let mut b = [2.0, 1.0];
    cholesky_solve(&a, 2, &mut b);
    // [4 2; 2 3] x = [2 1] -> x = [0.5, 0].
    assert!((b[0] - 0.5).abs() < 1e-15 && b[1].abs() < 1e-15);
    let mut indefinite = [1.0, 2.0, 2.0, 1.0];
    assert!(!cholesky(&mut indefinite, 2));
}

/// A QP given one stage of dynamics per stage, each the design's `A`, `B`, is solved
/// exactly as the time-invariant QP (the same arithmetic, so bit for bit), and one with
/// fewer stages than the horizon is rejected.
#[test]
fn stage_varying_dynamics_of_equal_stages_solve_as_the_time_invariant_qp() {
    let d = design("ball-and-beam");
    let lti = QpShape::new(&d);
    let (n, m) = (lti.states(), lti.inputs());
    let horizon = 14;
    let stage = || {
        let a = (0..n * n).map(|i| d.spec.a[(i / n, i % n)]).collect();
        let b = (0..n * m).map(|i| d.spec.b[(i / m, i % m)]).collect();
        Stage::new(n, m, a, b, Vec::new()).unwrap()
    };
    let varying = QpShape::new(&d)
        .with_stages((0..horizon).map(|_| stage()).collect())
        .unwrap();
    assert!(!varying.stages().is_time_invariant());
    let eq = d.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
    let settings = RiccatiSettings::default();
    for x0 in [[0.1, 0.0, 0.0], [-0.5, 0.8, 0.3], [-0.3, 0.0, -0.75]] {
        let a = solve(&lti, horizon, &x0, &lti.target(&eq));
        let b = solve(&varying, horizon, &x0, &varying.target(&eq));
        assert_eq!(a.status, Status::Optimal, "{x0:?}");
        assert_eq!(a, b, "{x0:?}");
        let c = HorizonSolver::new(&varying, horizon, &SolverSettings::default())
            .unwrap()
            .solve(&varying, &x0, &varying.target(&eq));
        assert_eq!(c.status, Status::Optimal, "{x0:?}");
        assert_same_inputs(&a, &c);
    }
    assert!(RiccatiSolver::new(&varying, horizon + 1, &settings).is_err());
    assert!(HorizonSolver::new(&varying, horizon + 1, &SolverSettings::default()).is_err());
}

/// Stages with constant terms `c_k` (the linearizations of the nonlinear ball and beam
/// about a trajectory that is not an equilibrium, as the SQP makes them): the Riccati
/// solver and Clarabel agree on the status of every draw, feasible or not, and on the
/// inputs where optimal.
#[test]
fn stages_with_constant_terms_agree_with_clarabel_feasible_or_not() {
    let d = design("ball-and-beam-nonlinear");
    let dynamics = d.spec.dynamics.clone().unwrap();
    let (n, m) = (3, 1);
    let settings = RiccatiSettings::default();
    let mut statuses = std::collections::BTreeMap::new();
    for (i, (x0, r, horizon)) in [
        ([0.0, 0.0, 0.0], 0.45, 22),
        ([0.2, 0.0, 0.0], -0.3, 22),
        ([0.4, 0.0, 0.1], 0.0, 10),
        ([-0.45, 0.0, 0.0], 0.45, 22),
        ([0.3, 0.2, -0.2], 0.1, 14),
        ([0.5, 0.3, -0.3], -0.2, 12),
    ]
    .into_iter()
    .enumerate()
    {
        // Linearize about the rollout of a constant input, far from any equilibrium.
        let u = [2.0 * (i as f64 - 2.5)];
        let mut x = x0.to_vec();
        let mut stages = Vec::new();
        let eq = d.equilibrium_for_first_state(r).unwrap();
        for _ in 0..horizon {
            let (f, a, b) = dynamics.step_jacobian(&x, &u);
            let av: Vec<f64> = (0..n * n).map(|k| a[(k / n, k % n)]).collect();
            let bv: Vec<f64> = (0..n).map(|k| b[(k, 0)]).collect();
            // e_{k+1} = A e_k + B v_k + c_k about (x, u), in deviations from (x_r, u_r).
            let c = (0..n)
                .map(|k| {
                    f[k] - eq.x[k]
                        - (0..n)
                            .map(|j| av[k * n + j] * (x[j] - eq.x[j]))
                            .sum::<f64>()
                        - bv[k] * (u[0] - eq.u[0])
                })
                .collect();
            stages.push(Stage::new(n, m, av, bv, c).unwrap());
            x = f;
        }
        let shape = QpShape::new(&d).with_stages(stages).unwrap();
        let target = shape.target(&eq);
        let ours = RiccatiSolver::new(&shape, horizon, &settings)
            .unwrap()
            .solve(&shape, &x0, &target);
        let reference = HorizonSolver::new(&shape, horizon, &SolverSettings::tight())
            .unwrap()
            .solve(&shape, &x0, &target);
        assert_eq!(
            ours.status, reference.status,
            "draw {i}: {:?}",
            ours.message
        );
        if ours.status == Status::Optimal {
            assert_same_inputs(&ours, &reference);
        }
        *statuses.entry(format!("{:?}", ours.status)).or_insert(0) += 1;
    }
    assert!(
        statuses.len() == 2,
        "both feasible and infeasible draws: {statuses:?}"
    );
}

/// An active row's slack stops at the floor `1e-14`, so `s λ` cannot fall below
/// `1e-14 λ`: with a gap tolerance under that, the solve still converges (the rows at
/// the floor are complementary to it) to Clarabel's plan, instead of stalling until
/// its iteration limit.
#[test]
fn an_active_row_whose_slack_reached_the_floor_counts_as_complementary() {
    let d = design("paper-example");
    let shape = QpShape::new(&d);
    let target = shape.target(&d.origin());
    let x0 = [3.0, 0.15];
    let reference = HorizonSolver::new(&shape, 12, &SolverSettings::tight())
        .unwrap()
        .solve(&shape, &x0, &target);
    assert_eq!(reference.status, Status::Optimal);
    let settings = RiccatiSettings {
        tol_gap: 1e-16,
        ..RiccatiSettings::default()
    };
    let mut solver = RiccatiSolver::new(&shape, 12, &settings).unwrap();
    let out = solver.solve(&shape, &x0, &target);
    assert_eq!(out.status, Status::Optimal, "{out:?}");
    assert!(out.iterations < settings.max_iter, "{out:?}");
    assert_same_inputs(&out, &reference);
}
