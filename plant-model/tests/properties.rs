//! Properties of the terminal set (invariance and maximality) and of the spec format.

use std::sync::OnceLock;

use nalgebra::DVector;
use plant_model::polytope::LpSolver;
use plant_model::spec::RawMatrix;
use plant_model::{Design, Equilibrium, Polytope, ProblemSpec, RawSpec, catalog};
use proptest::prelude::*;

fn design(name: &'static str) -> &'static Design {
    static PAPER: OnceLock<Design> = OnceLock::new();
    static BALL: OnceLock<Design> = OnceLock::new();
    let cell = if name == "paper-example" {
        &PAPER
    } else {
        &BALL
    };
    cell.get_or_init(|| Design::new(catalog::get(name).unwrap()).unwrap())
}

/// Runs the unsaturated LQR closed loop from `x0` and returns the first step at which
/// a state or input bound is violated by more than `tol`.
fn first_violation(
    d: &Design,
    eq: &Equilibrium,
    x0: &DVector<f64>,
    steps: usize,
    tol: f64,
) -> Option<usize> {
    let mut x = x0.clone();
    for k in 0..steps {
        let u = d.lqr_input(&x, eq);
        if !d.state_admissible(&x, tol) || !d.input_admissible(&u, tol) {
            return Some(k);
        }
        x = &d.spec.a * &x + &d.spec.b * &u;
    }
    None
}

/// Maps a point of the unit cube into the box `bbox`.
fn in_box(bbox: &[(f64, f64)], unit: &[f64]) -> DVector<f64> {
    DVector::from_fn(bbox.len(), |i, _| {
        bbox[i].0 + unit[i] * (bbox[i].1 - bbox[i].0)
    })
}

fn slice_box(slice: &Polytope) -> Vec<(f64, f64)> {
    LpSolver::new(&slice.h_mat, &slice.h_vec).bounding_box()
}

fn unit3() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0.0..1.0f64, 3)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, max_global_rejects: 20_000, ..ProptestConfig::default() })]

    #[test]
    fn paper_example_lqr_stays_admissible_from_inside(unit in prop::collection::vec(0.0..1.0f64, 2)) {
        let d = design("paper-example");
        let eq = d.origin();
        let slice = d.terminal.as_ref().unwrap().slice(&eq.theta).unwrap();
        let x0 = in_box(&slice_box(&slice), &unit);
        prop_assume!(slice.contains(&x0, 0.0));
        prop_assert_eq!(first_violation(d, &eq, &x0, 500, 1e-7), None);
    }

    #[test]
    fn paper_example_lqr_leaves_from_outside(unit in prop::collection::vec(0.0..1.0f64, 2)) {
        let d = design("paper-example");
        let eq = d.origin();
        let slice = d.terminal.as_ref().unwrap().slice(&eq.theta).unwrap();
        // Sample the admissible box of the states, keep points clearly outside the set.
        let x0 = in_box(&[(-5.0, 5.0), (-0.2, 0.2)], &unit);
        prop_assume!(slice.max_violation(&x0) > 1e-4);
        prop_assert!(first_violation(d, &eq, &x0, 500, 0.0).is_some(), "x0 = {x0}");
    }

    #[test]
    fn ball_and_beam_tracking_lqr_stays_admissible_from_inside(unit in unit3(), r in -0.53..0.53f64) {
        let d = design("ball-and-beam");
        let eq = d.equilibrium_for_state(&[r, 0.0, 0.0]).unwrap();
        let slice = d.terminal.as_ref().unwrap().slice(&eq.theta).unwrap();
        let e0 = in_box(&slice_box(&slice), &unit);
        prop_assume!(slice.contains(&e0, 0.0));
        let x0 = &e0 + &eq.x;
        prop_assert_eq!(first_violation(d, &eq, &x0, 500, 1e-7), None);
    }

    #[test]
    fn ball_and_beam_tracking_lqr_leaves_from_outside(unit in unit3(), r in -0.53..0.53f64) {
        let d = design("ball-and-beam");
        let eq = d.equilibrium_for_state(&[r, 0.0, 0.0]).unwrap();
        let slice = d.terminal.as_ref().unwrap().slice(&eq.theta).unwrap();
        // Points near the set: its box grown by half on every side.
        let grown: Vec<(f64, f64)> = slice_box(&slice)
            .iter()
            .map(|&(lo, hi)| (lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo)))
            .collect();
        let e0 = in_box(&grown, &unit);
        prop_assume!(slice.max_violation(&e0) > 1e-4);
        let x0 = &e0 + &eq.x;
        prop_assert!(first_violation(d, &eq, &x0, 500, 0.0).is_some(), "x0 = {x0}, r = {r}");
    }
}

fn matrix(rows: usize, cols: usize) -> impl Strategy<Value = Vec<Vec<f64>>> {
    prop::collection::vec(prop::collection::vec(-2.0..2.0f64, cols), rows)
}

prop_compose! {
    fn raw_spec()(n in 1usize..4, m in 1usize..3)
        (a in matrix(n, n), b in matrix(n, m),
         q in prop::collection::vec(0.0..10.0f64, n), r in prop::collection::vec(0.1..5.0f64, m),
         xb in prop::collection::vec(0.1..10.0f64, n), ub in prop::collection::vec(0.1..10.0f64, m),
         dt in 0.001..1.0f64, bounded in any::<bool>(), n in Just(n))
        -> RawSpec
    {
        RawSpec {
            name: format!("random-{n}"),
            description: Some("generated".into()),
            dt,
            a: Some(RawMatrix::Rows(a)),
            b: Some(RawMatrix::Rows(b)),
            ac: None,
            bc: None,
            dynamics: None,
            c: None,
            q: RawMatrix::diagonal(&q),
            r: RawMatrix::diagonal(&r),
            x_min: bounded.then(|| xb.iter().map(|x| -x).collect()),
            x_max: bounded.then(|| xb.clone()),
            u_min: Some(ub.iter().map(|x| -x).collect()),
            u_max: Some(ub),
            terminal: Some(if bounded { "invariant" } else { "none" }.into()),
            plant: None,
            state_names: None,
            input_names: None,
            output_names: None,
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn spec_round_trips_through_json_and_toml(raw in raw_spec()) {
        let Ok(spec) = ProblemSpec::from_raw(&raw) else {
            return Ok(()); // e.g. an unstabilizable random pair: rejected, nothing to round trip
        };
        let json = spec.to_json();
        prop_assert_eq!(&ProblemSpec::from_json(&json).unwrap(), &spec);
        let toml = spec.to_toml().unwrap();
        prop_assert_eq!(&ProblemSpec::from_toml(&toml).unwrap(), &spec);
    }
}

#[test]
fn catalog_specs_round_trip_including_continuous_and_plant_overrides() {
    for name in catalog::NAMES {
        let spec = catalog::get(name).unwrap();
        assert_eq!(
            ProblemSpec::from_json(&spec.to_json()).unwrap(),
            spec,
            "{name} json"
        );
        assert_eq!(
            ProblemSpec::from_toml(&spec.to_toml().unwrap()).unwrap(),
            spec,
            "{name} toml"
        );
    }
}
