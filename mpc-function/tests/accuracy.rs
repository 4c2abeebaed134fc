//! The default solver settings keep every input within 1e-5 of a tight solve
//! (`SolverSettings::tight`, absolute gap and feasibility 1e-9), with the same statuses,
//! on the states a controller meets: closed-loop trajectories of `ball-and-beam` through
//! the reference steps of the paper scenarios, and a grid over `paper-example`'s box.

use mpc_function::SolverSettings;
use mpc_function::clarabel::HorizonSolver;
use mpc_function::qp::QpShape;
use mpc_protocol::Status;
use nalgebra::DVector;
use plant_model::{Design, catalog};

/// Largest |u - u_tight| over every input of every plan; panics on a status mismatch.
fn max_input_error(design: &Design, cases: &[(f64, Vec<f64>)], horizons: &[usize]) -> f64 {
    let default = SolverSettings::default();
    let tight = SolverSettings::tight();
    let mut worst = 0.0f64;
    for &horizon in horizons {
        let mut solvers: Vec<(f64, QpShape, HorizonSolver, HorizonSolver)> = Vec::new();
        for (r, x0) in cases {
            let eq = design.equilibrium_for_first_state(*r).unwrap();
            if !solvers.iter().any(|s| s.0 == *r) {
                let shape = QpShape::for_reference(design, &eq);
                let a = HorizonSolver::new(&shape, horizon, &default).unwrap();
                let b = HorizonSolver::new(&shape, horizon, &tight).unwrap();
                solvers.push((*r, shape, a, b));
            }
            let entry = solvers.iter_mut().find(|s| s.0 == *r).unwrap();
            let target = entry.1.target(&eq);
            let fast = entry.2.solve(&entry.1, x0, &target);
            let exact = entry.3.solve(&entry.1, x0, &target);
            assert_eq!(
                fast.status, exact.status,
                "r = {r}, x0 = {x0:?}, N = {horizon}"
            );
            assert_ne!(
                fast.status,
                Status::Failed,
                "r = {r}, x0 = {x0:?}, N = {horizon}"
            );
            if let (Some(a), Some(b)) = (&fast.inputs, &exact.inputs) {
                for (ra, rb) in a.iter().zip(b) {
                    for (ua, ub) in ra.iter().zip(rb) {
                        worst = worst.max((ua - ub).abs());
                    }
                }
            }
        }
    }
    worst
}

/// States of a tight-MPC closed loop (N = 12) through the steps 0 -> 0.52 -> -0.52 -> 0.
fn ball_and_beam_trajectory(design: &Design) -> Vec<(f64, Vec<f64>)> {
    let tight = SolverSettings::tight();
    let mut cases = Vec::new();
    let mut x = vec![0.0, 0.0, 0.0];
    for (r, steps) in [(0.52, 60), (-0.52, 70), (0.0, 40)] {
        let eq = design.equilibrium_for_first_state(r).unwrap();
        let shape = QpShape::for_reference(design, &eq);
        let target = shape.target(&eq);
        let mut mpc = HorizonSolver::new(&shape, 12, &tight).unwrap();
        for _ in 0..steps {
            cases.push((r, x.clone()));
            let out = mpc.solve(&shape, &x, &target);
            let u = out.inputs.map_or(0.0, |u| u[0][0]);
            let next = &design.spec.a * DVector::from_column_slice(&x)
                + &design.spec.b * DVector::from_element(1, u);
            x = next.iter().copied().collect();
        }
    }
    cases
}

#[test]
fn inputs_match_a_tight_solve_on_ball_and_beam_trajectories() {
    let design = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
    let cases: Vec<(f64, Vec<f64>)> = ball_and_beam_trajectory(&design)
        .into_iter()
        .step_by(3)
        .collect();
    let worst = max_input_error(&design, &cases, &[6, 9, 14, 18, 22]);
    assert!(worst < 1e-5, "max |u - u_tight| = {worst:e}");
}

#[test]
fn inputs_match_a_tight_solve_on_the_paper_example() {
    let design = Design::new(catalog::get("paper-example").unwrap()).unwrap();
    let mut cases = Vec::new();
    for x1 in [-4.5, -3.0, -1.0, 0.0, 1.0, 3.0, 4.5] {
        for x2 in [-0.18, -0.1, 0.0, 0.1, 0.15, 0.18] {
            cases.push((0.0, vec![x1, x2]));
        }
    }
    let worst = max_input_error(&design, &cases, &[1, 5, 9, 15, 25]);
    assert!(worst < 1e-5, "max |u - u_tight| = {worst:e}");
}

/// Plans continued by the LQR from a shorter horizon whose terminal constraint is
/// inactive equal the plans of solving those horizons (tightly), and statuses agree.
#[test]
fn derived_plans_match_solved_ones() {
    use mpc_function::{Engine, EngineConfig};
    use mpc_protocol::SolveRequest;

    let deriving = Engine::with_catalog(EngineConfig {
        derive_from_shorter: true,
        ..EngineConfig::default()
    })
    .unwrap();
    let solving = Engine::with_catalog(EngineConfig {
        solver: mpc_function::SolverKind::Clarabel,
        clarabel: SolverSettings::tight(),
        derive_from_shorter: false,
        ..EngineConfig::default()
    })
    .unwrap();
    let mut derived_count = 0;
    /// Problem, state and reference of a request.
    type Case = (&'static str, Vec<f64>, Option<Vec<f64>>);
    let cases: [Case; 6] = [
        (
            "ball-and-beam",
            vec![0.1, 0.0, 0.0],
            Some(vec![0.52, 0.0, 0.0]),
        ),
        (
            "ball-and-beam",
            vec![0.4, 0.3, 0.0],
            Some(vec![0.52, 0.0, 0.0]),
        ),
        (
            "ball-and-beam",
            vec![-0.5, 0.8, 0.3],
            Some(vec![0.52, 0.0, 0.0]),
        ),
        ("ball-and-beam", vec![0.3, -0.5, 0.1], None),
        ("paper-example", vec![3.0, 0.15], None),
        ("paper-example", vec![-1.0, 0.16], None),
    ];
    for (problem, state, reference) in cases {
        let request = SolveRequest {
            problem: Some(problem.into()),
            state: state.clone(),
            reference,
            horizons: (1..=25).collect(),
            ..SolveRequest::default()
        };
        let fast = deriving.solve(&request).unwrap();
        let exact = solving.solve(&request).unwrap();
        for (a, b) in fast.results.iter().zip(&exact.results) {
            assert_eq!(a.status, b.status, "{problem} {state:?} N = {}", a.horizon);
            if a.iterations == 0 && a.status == Status::Optimal {
                derived_count += 1;
                assert!(a.message.as_deref().is_some_and(|m| m.contains("LQR")));
            }
            if let (Some(ua), Some(ub)) = (&a.inputs, &b.inputs) {
                for (ra, rb) in ua.iter().zip(ub) {
                    assert!(
                        (ra[0] - rb[0]).abs() < 1e-5,
                        "{problem} {state:?} N = {}: {} vs {}",
                        a.horizon,
                        ra[0],
                        rb[0]
                    );
                }
                let (ca, cb) = (a.cost.unwrap(), b.cost.unwrap());
                assert!((ca - cb).abs() <= 1e-6 * (1.0 + cb), "cost {ca} vs {cb}");
            }
        }
    }
    assert!(derived_count > 40, "only {derived_count} derived results");
}
