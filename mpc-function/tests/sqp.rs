//! The nonlinear MPC's SQP (`mpc_function::sqp`) on `ball-and-beam-nonlinear`: it
//! converges from cold starts far from the reference, a warm start gives the same
//! answer in fewer iterations, an iteration limit is `failed` (never a wrong `optimal`),
//! and every `optimal` plan is checked here by a rollout of the ball and beam's
//! equations written in this file (not the crate's integrator), against the bounds and
//! the terminal set.

use std::sync::Arc;

use mpc_function::RiccatiSettings;
use mpc_function::qp::{Outcome, QpShape, Target};
use mpc_function::riccati::{RiccatiSolver, WarmStart};
use mpc_function::sqp::{SqpSettings, SqpSolver};
use mpc_protocol::{Rows, Status};
use nalgebra::DVector;
use plant_model::{Design, catalog};

fn design() -> Design {
    Design::new(catalog::get("ball-and-beam-nonlinear").unwrap()).unwrap()
}

fn solver(d: &Design, horizon: usize) -> SqpSolver {
    let dynamics = Arc::clone(d.spec.dynamics.as_ref().unwrap());
    SqpSolver::new(
        &QpShape::new(d),
        dynamics,
        horizon,
        &RiccatiSettings::default(),
    )
    .unwrap()
}

fn target(d: &Design, r: f64) -> Target {
    QpShape::new(d).target(&d.equilibrium_for_first_state(r).unwrap())
}

/// `r' = v`, `v' = 5/7 (r adot^2 - g sin a)`, `a' = 0.44 V`: one sample of 50 ms by four
/// classical Runge-Kutta steps, as the spec says, written out here.
fn ball_and_beam_step(x: [f64; 3], u: f64) -> [f64; 3] {
    let g = catalog::GRAVITY_M_S2;
    let f = |x: [f64; 3]| {
        let adot = 0.44 * u;
        [
            x[1],
            5.0 / 7.0 * (x[0] * adot * adot - g * x[2].sin()),
            adot,
        ]
    };
    let h = 0.05 / 4.0;
    let mut x = x;
    for _ in 0..4 {
        let add =
            |x: [f64; 3], k: [f64; 3], s: f64| [x[0] + s * k[0], x[1] + s * k[1], x[2] + s * k[2]];
        let k1 = f(x);
        let k2 = f(add(x, k1, h / 2.0));
        let k3 = f(add(x, k2, h / 2.0));
        let k4 = f(add(x, k3, h));
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

/// Checks an optimal outcome's plan by the rollout above: its states, the input and
/// state bounds, the terminal set of the reference `r`, and its cost.
fn check_plan(d: &Design, x0: [f64; 3], r: f64, out: &Outcome) {
    assert_eq!(out.status, Status::Optimal, "{:?}", out.message);
    let (inputs, states) = (out.inputs.as_ref().unwrap(), out.states.as_ref().unwrap());
    let eq = d.equilibrium_for_first_state(r).unwrap();
    let spec = &d.spec;
    let mut x = x0;
    let mut cost = 0.0;
    let e = |x: [f64; 3]| DVector::from_iterator(3, (0..3).map(|i| x[i] - eq.x[i]));
    for (k, u) in inputs.iter().enumerate() {
        assert!(
            u[0] >= spec.u_min[0] && u[0] <= spec.u_max[0],
            "u[{k}] = {}",
            u[0]
        );
        let dev = e(x);
        cost += (dev.transpose() * &spec.q * &dev)[0] + spec.r[(0, 0)] * (u[0] - eq.u[0]).powi(2);
        x = ball_and_beam_step(x, u[0]);
        for i in 0..3 {
            assert!(
                (states[k + 1][i] - x[i]).abs() <= 1e-12 * (1.0 + x[i].abs()),
                "states[{}][{i}] = {} but the rollout gives {}",
                k + 1,
                states[k + 1][i],
                x[i]
            );
            if k + 1 < inputs.len() {
                assert!(
                    x[i] >= spec.x_min[i] - 1e-6 && x[i] <= spec.x_max[i] + 1e-6,
                    "x[{}][{i}] = {} is outside its bounds",
                    k + 1,
                    x[i]
                );
            }
        }
    }
    let dev = e(x);
    cost += (dev.transpose() * &d.p * &dev)[0];
    let set = d.terminal.as_ref().unwrap();
    assert!(
        set.contains(&dev, &eq.theta, 1e-6),
        "x_N = {x:?} is outside the terminal set"
    );
    let claimed = out.cost.unwrap();
    assert!(
        (claimed - cost).abs() <= 1e-9 * (1.0 + cost),
        "cost {claimed} vs {cost}"
    );
}

#[test]
fn converges_from_cold_starts_far_from_the_reference() {
    let d = design();
    let settings = SqpSettings::default();
    for (x0, r, horizon) in [
        ([0.0, 0.0, 0.0], 0.45, 22),
        ([0.2, 0.0, 0.0], -0.3, 22),
        ([0.1, 0.0, 0.0], 0.3, 14),
        ([-0.2, 0.1, 0.0], 0.2, 18),
        ([0.3, 0.0, 0.0], 0.0, 22),
        ([0.45, -0.3, 0.1], 0.1, 20),
        ([-0.4, 0.2, -0.2], -0.1, 16),
    ] {
        let mut s = solver(&d, horizon);
        let out = s.solve(&x0, &target(&d, r), &settings, (None, None));
        check_plan(&d, x0, r, &out);
        assert!(
            out.message
                .as_deref()
                .is_some_and(|m| m.starts_with("SQP: ")),
            "{:?}",
            out.message
        );
    }
}

#[test]
fn a_warm_start_gives_the_same_answer_in_fewer_iterations() {
    let d = design();
    let settings = SqpSettings::default();
    let (x0, r) = ([0.2, 0.0, 0.0], -0.3);
    let t = target(&d, r);
    let mut warm = WarmStart::default();
    let shorter = solver(&d, 21).solve(&x0, &t, &settings, (Some(&mut warm), None));
    check_plan(&d, x0, r, &shorter);
    assert!(!warm.is_empty());
    let mut s = solver(&d, 22);
    let cold = s.solve(&x0, &t, &settings, (None, None));
    let warmed = s.solve(&x0, &t, &settings, (Some(&mut warm), None));
    check_plan(&d, x0, r, &cold);
    check_plan(&d, x0, r, &warmed);
    assert_same_answer_in_fewer_iterations(&cold, &warmed);
}

#[test]
fn a_longer_horizons_solution_starts_a_shorter_one_from_its_iterate_and_linearization() {
    // As the engine's chains go (longest first): the shorter horizon starts from the
    // longer one's last iterate and the stages it linearized there, which it does not
    // linearize again.
    let d = design();
    let settings = SqpSettings::default();
    for (x0, r) in [([0.2, 0.0, 0.0], -0.3), ([0.4, 0.1, 0.02], 0.35)] {
        let t = target(&d, r);
        let mut warm = WarmStart::default();
        let longer = solver(&d, 22).solve(&x0, &t, &settings, (Some(&mut warm), None));
        check_plan(&d, x0, r, &longer);
        for horizon in [20, 17] {
            let cold = solver(&d, horizon).solve(&x0, &t, &settings, (None, None));
            let mut from_longer = warm.clone();
            let warmed =
                solver(&d, horizon).solve(&x0, &t, &settings, (Some(&mut from_longer), None));
            check_plan(&d, x0, r, &cold);
            check_plan(&d, x0, r, &warmed);
            assert_same_answer_in_fewer_iterations(&cold, &warmed);
        }
    }
}

#[test]
fn the_kkt_test_at_a_qps_solution_saves_the_qp_that_would_confirm_it() {
    // With `tol_stationarity` out of reach, only the step test can stop the solve: one
    // more QP, whose step is below `tol_step`, confirms the point. The KKT test at the
    // QP's solution stops there with the same answer, one QP earlier.
    let d = design();
    let by_step_only = SqpSettings {
        tol_stationarity: f64::MIN_POSITIVE,
        ..SqpSettings::default()
    };
    for (x0, r, horizon) in [
        ([0.0, 0.0, 0.0], 0.45, 22),
        ([0.4, 0.1, 0.02], 0.35, 17),
        ([-0.4, 0.2, -0.2], -0.1, 16),
    ] {
        let t = target(&d, r);
        let kkt = solver(&d, horizon).solve(&x0, &t, &SqpSettings::default(), (None, None));
        let step = solver(&d, horizon).solve(&x0, &t, &by_step_only, (None, None));
        check_plan(&d, x0, r, &kkt);
        check_plan(&d, x0, r, &step);
        assert_eq!(
            sqp_iterations(&kkt) + 1,
            sqp_iterations(&step),
            "{x0:?}: {:?} vs {:?}",
            kkt.message,
            step.message
        );
        assert_same_answer(&kkt, &step, (1e-7, 1e-10));
    }
}

#[test]
fn the_linear_mpc_a_longer_horizon_proved_infeasible_is_not_solved_again() {
    // One chain, longest first, as the engine runs it. A horizon that starts cold (no
    // solution before it) gives exactly the answer of a solve on its own: the linear MPC
    // that a longer horizon proved infeasible, and the LQR start that horizon
    // linearized, are taken as they are, which saves iterations and changes no bit.
    let d = design();
    let settings = SqpSettings::default();
    for (x0, r) in [([-0.52, 0.0, 0.0], 0.45), ([-0.3, 0.2, 0.05], 0.45)] {
        let t = target(&d, r);
        let mut warm = WarmStart::default();
        let mut saved = 0;
        for horizon in (6..=22).rev() {
            let cold_start = warm.is_empty();
            let chained = solver(&d, horizon).solve(&x0, &t, &settings, (Some(&mut warm), None));
            if chained.status == Status::Optimal {
                check_plan(&d, x0, r, &chained);
            }
            if !cold_start {
                continue;
            }
            let alone = solver(&d, horizon).solve(&x0, &t, &settings, (None, None));
            assert_eq!(
                (&chained.status, &chained.inputs, &chained.states),
                (&alone.status, &alone.inputs, &alone.states),
                "N = {horizon}"
            );
            assert_eq!(chained.cost.map(f64::to_bits), alone.cost.map(f64::to_bits));
            assert!(chained.iterations <= alone.iterations, "N = {horizon}");
            if chained.iterations < alone.iterations {
                saved += 1;
            }
        }
        // From [-0.52, 0, 0] the linear MPC has no plan below N = 19; from
        // [-0.3, 0.2, 0.05] below N = 15.
        assert!(saved >= 8, "{saved} horizons saved iterations from {x0:?}");
    }
}

#[test]
fn the_linear_mpcs_feasibility_only_grows_with_the_horizon() {
    // What the chains rely on to skip a linear MPC: the terminal set is invariant for
    // the design's model under the LQR, within the bounds, so a plan of N stages extends
    // to one of N + 1; an infeasible horizon has only infeasible shorter ones.
    for name in ["ball-and-beam-nonlinear", "ball-and-beam"] {
        let d = Design::new(catalog::get(name).unwrap()).unwrap();
        let shape = QpShape::new(&d);
        let mut solvers: Vec<_> = (6..=22)
            .map(|n| RiccatiSolver::new(&shape, n, &RiccatiSettings::default()).unwrap())
            .collect();
        let mut seed = 3u64;
        let mut uniform = |lo: f64, hi: f64| {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            lo + (hi - lo) * ((seed >> 11) as f64 / (1u64 << 53) as f64)
        };
        let mut infeasible = 0;
        for _ in 0..60 {
            let x0 = [uniform(-0.54, 0.54), uniform(-1.5, 1.5), uniform(-0.7, 0.7)];
            let t = target(&d, uniform(-0.45, 0.45));
            let statuses: Vec<Status> = solvers
                .iter_mut()
                .map(|s| s.solve(&shape, &x0, &t).status)
                .collect();
            let first_feasible = statuses
                .iter()
                .position(|s| *s != Status::Infeasible)
                .unwrap_or(statuses.len());
            infeasible += first_feasible;
            assert!(
                statuses[first_feasible..]
                    .iter()
                    .all(|s| *s != Status::Infeasible),
                "{name} from {x0:?}: {statuses:?}"
            );
        }
        assert!(infeasible > 0, "{name}: no infeasible horizon was tried");
    }
}

/// `started` (from a warm start or a guess) has `cold`'s inputs to 1e-6 and cost to 1e-8
/// relative, in fewer QP iterations.
fn assert_same_answer_in_fewer_iterations(cold: &Outcome, started: &Outcome) {
    assert!(
        started.iterations < cold.iterations,
        "started {} vs cold {} QP iterations",
        started.iterations,
        cold.iterations
    );
    assert_same_answer(cold, started, (1e-6, 1e-8));
}

/// `b` has `a`'s inputs to `input_tol` and cost to `cost_tol` relative.
fn assert_same_answer(a: &Outcome, b: &Outcome, (input_tol, cost_tol): (f64, f64)) {
    let (ua, ub) = (a.inputs.as_ref().unwrap(), b.inputs.as_ref().unwrap());
    for (k, (x, y)) in ua.iter().zip(ub.iter()).enumerate() {
        assert!(
            (x[0] - y[0]).abs() <= input_tol,
            "u[{k}]: {} vs {}",
            x[0],
            y[0]
        );
    }
    let (ca, cb) = (a.cost.unwrap(), b.cost.unwrap());
    assert!((ca - cb).abs() <= cost_tol * ca, "cost {ca} vs {cb}");
}

/// The SQP iterations of an optimal outcome, from its message ("SQP: 4 iterations, ...").
fn sqp_iterations(out: &Outcome) -> u32 {
    out.message
        .as_deref()
        .and_then(|m| m.strip_prefix("SQP: "))
        .and_then(|m| m.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap()
}

#[test]
fn an_iteration_limit_is_failed_never_optimal() {
    let d = design();
    let (x0, r) = ([0.0, 0.0, 0.0], 0.45);
    let full = solver(&d, 22).solve(&x0, &target(&d, r), &SqpSettings::default(), (None, None));
    check_plan(&d, x0, r, &full);
    let needed = sqp_iterations(&full);
    assert!(needed >= 2, "{needed}");
    for max_iter in 1..needed {
        let limited = SqpSettings {
            max_iter,
            ..SqpSettings::default()
        };
        let mut warm = WarmStart::default();
        let out = solver(&d, 22).solve(&x0, &target(&d, r), &limited, (Some(&mut warm), None));
        assert_eq!(out.status, Status::Failed, "max_iter {max_iter}");
        assert!(out.inputs.is_none() && out.states.is_none());
        let message = out.message.unwrap();
        assert!(
            message.contains(&format!("not converged in {max_iter} SQP iterations")),
            "{message}"
        );
        assert!(warm.is_empty(), "a failed solve leaves no warm start");
    }
}

#[test]
fn states_outside_the_bounds_are_infeasible_and_bad_settings_fail() {
    let d = design();
    let mut s = solver(&d, 10);
    let t = target(&d, 0.0);
    let out = s.solve(&[0.6, 0.0, 0.0], &t, &SqpSettings::default(), (None, None));
    assert_eq!(out.status, Status::Infeasible);
    let bad = SqpSettings {
        tol_step: f64::NAN,
        ..SqpSettings::default()
    };
    let out = s.solve(&[0.1, 0.0, 0.0], &t, &bad, (None, None));
    assert_eq!(out.status, Status::Failed);
    assert!(out.message.unwrap().contains("tol_step"));
    let out = s.solve(&[0.1, 0.0], &t, &SqpSettings::default(), (None, None));
    assert_eq!(out.status, Status::Failed);
}

#[test]
fn an_initial_guess_gives_the_same_answer_in_fewer_iterations() {
    // The controller's use: the plan of the sample before, shifted by one, as the guess
    // for the next sample's state (here: its first predicted state).
    let d = design();
    let settings = SqpSettings::default();
    let (x0, r) = ([0.2, 0.0, 0.0], -0.3);
    let t = target(&d, r);
    let mut s = solver(&d, 22);
    let before = s.solve(&x0, &t, &settings, (None, None));
    check_plan(&d, x0, r, &before);
    let states = before.states.as_ref().unwrap();
    let next = [states[1][0], states[1][1], states[1][2]];
    let shifted = Rows::from(
        before
            .inputs
            .as_ref()
            .unwrap()
            .iter()
            .skip(1)
            .map(<[f64]>::to_vec)
            .collect::<Vec<_>>(),
    );
    let cold = s.solve(&next, &t, &settings, (None, None));
    let guessed = s.solve(&next, &t, &settings, (None, Some(&shifted)));
    check_plan(&d, next, r, &cold);
    check_plan(&d, next, r, &guessed);
    assert_same_answer_in_fewer_iterations(&cold, &guessed);
    // A guess of the wrong width is ignored, not an error: the cold start's answer.
    let wide = Rows::from(vec![vec![0.0, 0.0]; 3]);
    assert_eq!(s.solve(&next, &t, &settings, (None, Some(&wide))), cold);
}
