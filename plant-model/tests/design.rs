//! The paper's numbers and closed forms that the control design must reproduce.

use nalgebra::DVector;
use plant_model::{Design, ReferenceError, catalog, linalg};

fn design(name: &str) -> Design {
    Design::new(catalog::get(name).unwrap()).unwrap()
}

#[test]
fn paper_example_lqr_gain_matches_eq_exlqr() {
    let d = design("paper-example");
    assert_eq!(d.k.shape(), (1, 2));
    assert!((d.k[(0, 0)] - 1.6478).abs() < 5e-5, "K = {}", d.k);
    assert!((d.k[(0, 1)] - 11.8344).abs() < 5e-5, "K = {}", d.k);
}

#[test]
fn dare_residual_is_tiny_for_every_catalog_problem() {
    for name in catalog::NAMES {
        let d = design(name);
        assert!(
            d.dare_residual < 1e-9,
            "{name}: relative residual {:e}",
            d.dare_residual
        );
        let spec = &d.spec;
        let abs = linalg::dare_residual(&spec.a, &spec.b, &spec.q, &spec.r, &d.p);
        assert!(abs / d.p.norm() < 1e-9, "{name}");
        assert!(linalg::spectral_radius(&d.closed_loop()) < 1.0, "{name}");
    }
}

#[test]
fn paper_example_terminal_set_has_the_eight_vertices_of_fig_cloudcontrol() {
    let d = design("paper-example");
    let slice = d
        .terminal
        .as_ref()
        .unwrap()
        .slice(&d.origin().theta)
        .unwrap()
        .remove_redundant(1e-9);
    let vertices = slice.vertices_2d(1e-7);
    let expected = [
        (-1.4742, 0.0574),
        (-1.3214, 0.1572),
        (-1.0521, 0.2),
        (-0.3744, 0.2),
        (1.4742, -0.0574),
        (1.3214, -0.1572),
        (1.0521, -0.2),
        (0.3744, -0.2),
    ];
    assert_eq!(vertices.len(), 8, "vertices: {vertices:?}");
    for (x1, x2) in expected {
        assert!(
            vertices
                .iter()
                .any(|v| (v[0] - x1).abs() < 5e-5 && (v[1] - x2).abs() < 5e-5),
            "vertex ({x1}, {x2}) missing from {vertices:?}"
        );
    }
    assert_eq!(slice.rows(), 8, "an octagon has eight edges after pruning");
}

#[test]
fn alpha_is_inside_and_beta_outside_the_terminal_set() {
    let d = design("paper-example");
    let t = d.terminal.as_ref().unwrap();
    let theta = d.origin().theta;
    assert!(t.contains(&DVector::from_column_slice(&[-1.0, 0.16]), &theta, 0.0));
    assert!(!t.contains(&DVector::from_column_slice(&[3.0, 0.15]), &theta, 0.0));
    assert!(!t.contains(&DVector::from_column_slice(&[3.2, 0.15]), &theta, 0.0));
}

#[test]
fn ball_and_beam_zoh_equals_the_triple_integrator_closed_form() {
    let spec = catalog::get("ball-and-beam").unwrap();
    let h: f64 = 0.05;
    let c = -(5.0 / 7.0) * catalog::GRAVITY_M_S2;
    let kb = 0.44;
    let a_exact = [
        [1.0, h, c * h * h / 2.0],
        [0.0, 1.0, c * h],
        [0.0, 0.0, 1.0],
    ];
    let b_exact = [c * kb * h.powi(3) / 6.0, c * kb * h * h / 2.0, kb * h];
    for (i, row) in a_exact.iter().enumerate() {
        for (j, exact) in row.iter().enumerate() {
            assert!(
                (spec.a[(i, j)] - exact).abs() < 1e-13,
                "A[{i}][{j}] = {}",
                spec.a[(i, j)]
            );
        }
        assert!(
            (spec.b[(i, 0)] - b_exact[i]).abs() < 1e-13,
            "B[{i}] = {}",
            spec.b[(i, 0)]
        );
    }
    assert_eq!(spec.c.shape(), (2, 3));
}

#[test]
fn ball_and_beam_tracking_terminal_set_admits_the_paper_references() {
    let d = design("ball-and-beam");
    let t = d.terminal.as_ref().unwrap();
    for r in [0.0, 0.52, -0.52] {
        let eq = d.equilibrium_for_state(&[r, 0.0, 0.0]).unwrap();
        assert!((eq.x[0] - r).abs() < 1e-12 && eq.u[0].abs() < 1e-12);
        // The equilibrium itself (e = 0) is in the set.
        assert!(t.contains(&DVector::zeros(3), &eq.theta, 1e-12), "r = {r}");
        assert!(t.slice(&eq.theta).is_some());
    }
    // Beyond the beam's end there is no admissible steady state.
    let eq = d.equilibrium_for_state(&[0.56, 0.0, 0.0]).unwrap();
    assert!(t.slice(&eq.theta).is_none());
}

#[test]
fn references_that_are_not_equilibria_are_rejected() {
    let d = design("ball-and-beam");
    // A moving ball is not at rest.
    let e = d.equilibrium_for_state(&[0.1, 0.5, 0.0]).unwrap_err();
    assert!(matches!(e, ReferenceError::NotEquilibrium { .. }), "{e}");
    assert!(matches!(
        d.equilibrium_for_state(&[0.1, 0.0]),
        Err(ReferenceError::Dimension { got: 2, want: 3 })
    ));
    assert!(matches!(
        d.equilibrium_for_state(&[f64::NAN, 0.0, 0.0]),
        Err(ReferenceError::NonFinite(0))
    ));
    // paper-example: x_r = (x1, 0) with u_r = x1 (the null space of [A - I, B]).
    let p = design("paper-example");
    let eq = p.equilibrium_for_first_state(0.5).unwrap();
    assert!((eq.x[0] - 0.5).abs() < 1e-12 && eq.x[1].abs() < 1e-12 && (eq.u[0] - 0.5).abs() < 1e-9);
    let x_next = &p.spec.a * &eq.x + &p.spec.b * &eq.u;
    assert!((x_next - &eq.x).norm() < 1e-12);
}

#[test]
fn terminal_none_skips_the_set() {
    let mut raw = catalog::raw("paper-example").unwrap();
    raw.terminal = Some("none".into());
    let d = Design::new(plant_model::ProblemSpec::from_raw(&raw).unwrap()).unwrap();
    assert!(d.terminal.is_none());
}

#[test]
fn a_spec_beyond_the_size_limits_is_refused_before_anything_is_computed() {
    use plant_model::spec::{MAX_INPUTS, MAX_STATES, RawMatrix};
    let n = 1000;
    let mut raw = catalog::raw("paper-example").unwrap();
    raw.a = Some(RawMatrix::diagonal(&vec![0.5; n]));
    raw.b = Some(RawMatrix::Rows(vec![vec![1.0]; n]));
    raw.q = RawMatrix::diagonal(&vec![1.0; n]);
    raw.x_min = Some(vec![-1.0; n]);
    raw.x_max = Some(vec![1.0; n]);
    let started = std::time::Instant::now();
    let err = plant_model::ProblemSpec::from_raw(&raw)
        .unwrap_err()
        .to_string();
    assert!(started.elapsed() < std::time::Duration::from_millis(100));
    assert!(
        err.contains("`Q`")
            && err.contains(&format!("{n} rows: a spec has at most {MAX_STATES} states")),
        "{err}"
    );
    let mut inputs = catalog::raw("paper-example").unwrap();
    inputs.r = RawMatrix::diagonal(&vec![1.0; MAX_INPUTS + 1]);
    let err = plant_model::ProblemSpec::from_raw(&inputs)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!("at most {MAX_INPUTS} inputs")),
        "{err}"
    );
    // At the limit the size is no reason (this spec fails later, on its mismatched B).
    let mut at = catalog::raw("paper-example").unwrap();
    at.q = RawMatrix::diagonal(&vec![1.0; MAX_STATES]);
    let err = plant_model::ProblemSpec::from_raw(&at)
        .unwrap_err()
        .to_string();
    assert!(!err.contains("at most"), "{err}");
}
