//! A model that is NaN on part of its bounds: the ball and beam with
//! `f[0] = v + 0*sqrt(0.01 - r^2)`, the same physics where `|r| <= 0.1` and NaN where
//! `|r| > 0.1` (inside the bounds `|r| <= 0.55`). The tape of `f`, which the function's
//! nonlinear MPC rolls plans out with, is NaN where the tree, which the controller
//! certifies with, is (it computed `v` there before `0 a` was kept); and the robust
//! design claims no terminal set over the bounds (its enclosure held `0 * NaN = 0`).

use plant_model::{Design, ProblemSpec, RawSpec, catalog};

/// The spec with `|r| <= r_bound`, `|v| <= v_bound`.
fn nan_beyond_a_tenth(terminal: &str, r_bound: f64, v_bound: f64) -> RawSpec {
    let mut raw = catalog::raw("ball-and-beam-nonlinear").expect("in the catalog");
    raw.dynamics.as_mut().expect("nonlinear").f[0] = "v + 0*sqrt(0.01 - r^2)".into();
    raw.terminal = Some(terminal.into());
    let (lo, hi) = (
        raw.x_min.as_mut().expect("bounds"),
        raw.x_max.as_mut().expect("bounds"),
    );
    (lo[0], hi[0], lo[1], hi[1]) = (-r_bound, r_bound, -v_bound, v_bound);
    raw
}

fn same(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits())
}

#[test]
fn the_tape_of_f_is_nan_where_the_tree_is() {
    let spec =
        ProblemSpec::from_raw(&nan_beyond_a_tenth("none", 0.55, 10.0)).expect("a valid spec");
    let d = spec.dynamics.clone().expect("nonlinear");
    let mut ws = d.workspace();
    let w = [1.0, 1.0, 1.0];
    for (r, finite) in [(0.3, false), (-0.12, false), (0.05, true), (-0.09, true)] {
        let (x, u) = ([r, 0.1, 0.02], [0.5]);
        let tree = d.step::<f64>(&x, &u);
        assert_eq!(
            tree.iter().all(|v| v.is_finite()),
            finite,
            "the tree at r = {r}"
        );
        let tape = d.step_in(&mut ws, &x, &u).to_vec();
        assert!(
            same(&tape, &tree),
            "r = {r}: the tape {tape:?}, the tree {tree:?}"
        );
        let lin = d.linearize_in(&mut ws, &x, &u, Some(&w));
        assert!(same(lin.f, &tree), "r = {r}: linearized {:?}", lin.f);
    }
}

#[test]
fn the_robust_design_claims_no_set_where_the_model_is_nan() {
    // Over |r| <= 0.55 the linearization error is not finite: no robust set.
    let refused = Design::new(
        ProblemSpec::from_raw(&nan_beyond_a_tenth("invariant", 0.55, 10.0)).expect("a valid spec"),
    );
    let Err(e) = refused else {
        panic!("a robust set over a box where the model is NaN");
    };
    assert!(e.to_string().contains("terminal"), "{e}");
    // Nor over |r| <= 0.09 with the ball as fast as 10 m/s: one sample (four RK4 steps)
    // from there reaches r > 0.1, where the model is NaN.
    let spec = ProblemSpec::from_raw(&nan_beyond_a_tenth("invariant", 0.09, 10.0)).expect("valid");
    let d = spec.dynamics.clone().expect("nonlinear");
    assert!(d.step::<f64>(&[0.09, 10.0, 0.0], &[0.0])[0].is_nan());
    assert!(Design::new(spec).is_err());
    // Within |r| <= 0.05, |v| <= 0.5, where every sample stays finite, the set is
    // designed.
    let design = Design::new(
        ProblemSpec::from_raw(&nan_beyond_a_tenth("invariant", 0.05, 0.5)).expect("valid"),
    )
    .expect("a robust set where the model is finite");
    let robust = design.robust.expect("nonlinear: robust");
    assert!(robust.setpoint_range.1 <= 0.05, "{robust:?}");
}
