//! Steady-state targets for set-points on tracked states (`plant_model::steady`): the
//! linear target is the steady state of the linear model closest to the operating
//! point, the nonlinear one the fixed point of the spec's own step, checked here
//! against the four tanks' steady state in closed form.

use nalgebra::DVector;
use plant_model::{Design, ProblemSpec, ReferenceError, catalog};

fn quad_tank() -> Design {
    let spec = ProblemSpec::from_path(std::path::Path::new(
        "../tests/python/specs/quad-tank-nonlinear.toml",
    ))
    .expect("the four tanks");
    Design::new(spec).expect("designed")
}

fn parameter(d: &Design, name: &str) -> f64 {
    let dynamics = d.spec.dynamics.as_ref().expect("nonlinear");
    dynamics
        .parameters()
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, v)| *v)
        .expect("a parameter of the spec")
}

/// The four tanks at rest with levels `h1`, `h2` (physical): every outflow equals its
/// inflows, `k3 √h3 = 0.4 v2`, `k4 √h4 = 0.3 v1`, `k1 √h1 = k13 √h3 + 0.7 v1`,
/// `k2 √h2 = k24 √h4 + 0.6 v2`, linear in the pumps once `√h3`, `√h4` are replaced.
fn four_tanks_at_rest(d: &Design, h1: f64, h2: f64) -> ([f64; 4], [f64; 2]) {
    let k = |n| parameter(d, n);
    let (a11, a12) = (0.7, 0.4 * k("k13") / k("k3"));
    let (a21, a22) = (0.3 * k("k24") / k("k4"), 0.6);
    let (b1, b2) = (k("k1") * h1.sqrt(), k("k2") * h2.sqrt());
    let det = a11 * a22 - a12 * a21;
    let v1 = (b1 * a22 - a12 * b2) / det;
    let v2 = (a11 * b2 - a21 * b1) / det;
    let h3 = (0.4 * v2 / k("k3")).powi(2);
    let h4 = (0.3 * v1 / k("k4")).powi(2);
    ([h1, h2, h3, h4], [v1, v2])
}

fn fixed_point_residual(d: &Design, x: &DVector<f64>, u: &DVector<f64>) -> f64 {
    let next = d
        .spec
        .dynamics
        .as_ref()
        .unwrap()
        .step::<f64>(x.as_slice(), u.as_slice());
    next.iter()
        .zip(x.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_linear_target_of_the_first_state_is_the_first_state_equilibrium() {
    for name in ["paper-example", "ball-and-beam", "ball-and-beam-nonlinear"] {
        let d = Design::new(catalog::get(name).unwrap()).unwrap();
        for r in [0.3, -0.17, 0.0] {
            let old = d.equilibrium_for_first_state(r).unwrap();
            let new = d.linear_steady_state(&[0], &[r]).unwrap();
            for (a, b) in [(&old.x, &new.x), (&old.u, &new.u), (&old.theta, &new.theta)] {
                assert!(
                    (a - b).amax() <= 1e-14 * (1.0 + a.amax()),
                    "{name} r = {r}: {a} {b}"
                );
            }
        }
    }
}

#[test]
fn two_levels_get_the_exact_steady_state_of_the_four_tanks() {
    let d = quad_tank();
    let dynamics = d.spec.dynamics.clone().unwrap();
    let (x_op, u_op) = dynamics.operating_point();
    for r in [[0.8, -0.6], [-0.9, 0.9], [0.3, 0.2], [0.0, 0.0]] {
        let target = d.steady_state(&[0, 1], &r).expect("a steady state");
        assert!(
            fixed_point_residual(&d, &target.x, &target.u) <= 1e-12,
            "r = {r:?}: not a fixed point"
        );
        assert!((target.x[0] - r[0]).abs() <= 1e-12 && (target.x[1] - r[1]).abs() <= 1e-12);
        let (x, u) = four_tanks_at_rest(&d, x_op[0] + r[0], x_op[1] + r[1]);
        for i in 0..4 {
            assert!(
                (target.x[i] - (x[i] - x_op[i])).abs() <= 1e-9,
                "r = {r:?}: h{}",
                i + 1
            );
        }
        for j in 0..2 {
            assert!(
                (target.u[j] - (u[j] - u_op[j])).abs() <= 1e-9,
                "r = {r:?}: v{}",
                j + 1
            );
        }
        // The linear model's target is off by more than the steady state's own size
        // would allow a controller to ignore (this is what the exact target fixes).
        let linear = d.linear_steady_state(&[0, 1], &r).unwrap();
        if r != [0.0, 0.0] {
            assert!(
                fixed_point_residual(&d, &linear.x, &linear.u) > 1e-5,
                "r = {r:?}"
            );
        }
    }
}

#[test]
fn one_tracked_level_pins_the_free_direction_where_the_linear_target_put_it() {
    let d = quad_tank();
    let linear = d.linear_steady_state(&[1], &[0.5]).unwrap();
    let target = d.steady_state(&[1], &[0.5]).unwrap();
    assert!(fixed_point_residual(&d, &target.x, &target.u) <= 1e-12);
    assert!((target.x[1] - 0.5).abs() <= 1e-12);
    // Near the linear target (the same free direction), not at another steady state.
    assert!(
        (&target.x - &linear.x).amax() < 0.1,
        "{} {}",
        target.x,
        linear.x
    );
}

#[test]
fn bad_tracked_states_and_set_points_are_named() {
    let d = quad_tank();
    let err = |tracked: &[usize], r: &[f64]| d.steady_state(tracked, r).unwrap_err();
    assert!(matches!(
        err(&[0, 0], &[0.1, 0.1]),
        ReferenceError::Tracked { .. }
    ));
    let e = err(&[0, 4], &[0.1, 0.1]);
    assert!(e.to_string().contains("[1, 5]"), "{e}");
    assert!(matches!(
        err(&[0, 1], &[0.1]),
        ReferenceError::Dimension { got: 1, want: 2 }
    ));
    assert!(matches!(
        err(&[0, 1], &[0.1, f64::NAN]),
        ReferenceError::NonFinite(1)
    ));
    // Three levels with two pumps: no steady state for every set-point.
    let e = err(&[0, 1, 2], &[0.1, 0.1, 0.1]);
    assert!(matches!(e, ReferenceError::TrackedTied { .. }), "{e}");
    assert!(e.to_string().contains("[1, 2, 3]"), "{e}");
    // A level below the tank's bottom: the square root is NaN there, no steady state.
    let e = err(&[0, 1], &[-20.0, 0.0]);
    assert!(matches!(e, ReferenceError::NoSteadyState { .. }), "{e}");
}

#[test]
fn a_model_whose_linear_equilibria_are_exact_keeps_them() {
    let d = Design::new(catalog::get("ball-and-beam-nonlinear").unwrap()).unwrap();
    for r in [0.3, -0.4] {
        let linear = d.linear_steady_state(&[0], &[r]).unwrap();
        let target = d.steady_state(&[0], &[r]).unwrap();
        assert!(
            (&target.x - &linear.x).amax() <= 1e-12,
            "{} {}",
            target.x,
            linear.x
        );
        assert!((&target.u - &linear.u).amax() <= 1e-12);
    }
}

#[test]
fn the_function_completes_an_exact_target_state_with_its_input() {
    let mut raw = quad_tank().spec.to_raw();
    raw.terminal = Some("none".into());
    let d = Design::new(ProblemSpec::from_raw(&raw).unwrap()).unwrap();
    assert!(d.exact_targets());
    let target = d.setpoint_equilibrium(0.8).unwrap();
    assert!(fixed_point_residual(&d, &target.x, &target.u) <= 1e-12);
    // What the controller sends as `reference` (the state), the function completes with
    // the input that holds it.
    let completed = d.reference_equilibrium(target.x.as_slice()).unwrap();
    assert!(
        (&completed.u - &target.u).amax() <= 1e-9,
        "{} {}",
        completed.u,
        target.u
    );
    assert!((&completed.theta - &target.theta).amax() <= 1e-9);
    // A state no input holds: the first level up, the others at the operating point.
    let e = d.reference_equilibrium(&[0.5, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(matches!(e, ReferenceError::NotEquilibrium { .. }), "{e}");
    assert!(matches!(
        d.reference_equilibrium(&[0.5, 0.0, f64::INFINITY, 0.0]),
        Err(ReferenceError::NonFinite(2))
    ));
    // A design with a robust set keeps the linear model's equilibria, as before.
    let robust = quad_tank();
    assert!(!robust.exact_targets());
    let linear = robust.equilibrium_for_first_state(0.8).unwrap();
    assert_eq!(robust.setpoint_equilibrium(0.8).unwrap(), linear);
    assert_eq!(
        robust.reference_equilibrium(linear.x.as_slice()).unwrap(),
        robust.equilibrium_for_state(linear.x.as_slice()).unwrap()
    );
}
