//! Nonlinear specs: exact derivatives against hand-derived Jacobians, the
//! linearization against the linear catalog spec, the integrator's order against a
//! closed-form solution, fingerprints, and every bad input with its message.

use std::path::Path;

use plant_model::dynamics::Dynamics;
use plant_model::{Design, Plant, PlantConfig, ProblemSpec, SpecError, catalog};
use proptest::prelude::*;

const G: f64 = catalog::GRAVITY_M_S2;

fn quad_tank_nonlinear() -> ProblemSpec {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/python/specs/quad-tank-nonlinear.toml");
    ProblemSpec::from_path(&path).unwrap()
}

fn quad_tank_linear() -> ProblemSpec {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/specs/quad-tank.toml");
    ProblemSpec::from_path(&path).unwrap()
}

fn dynamics(spec: &ProblemSpec) -> &Dynamics {
    spec.dynamics.as_deref().expect("a nonlinear spec")
}

#[test]
fn ball_and_beam_nonlinear_linearized_at_rest_is_ball_and_beam() {
    let linear = catalog::get("ball-and-beam").unwrap();
    let nonlinear = catalog::get("ball-and-beam-nonlinear").unwrap();
    assert!(
        (&nonlinear.a - &linear.a).amax() < 1e-12,
        "{} vs {}",
        nonlinear.a,
        linear.a
    );
    assert!(
        (&nonlinear.b - &linear.b).amax() < 1e-12,
        "{} vs {}",
        nonlinear.b,
        linear.b
    );
    // Costs, bounds, outputs and names are ball-and-beam's.
    assert_eq!(nonlinear.q, linear.q);
    assert_eq!(nonlinear.c, linear.c);
    assert_eq!(
        (&nonlinear.x_min, &nonlinear.u_max),
        (&linear.x_min, &linear.u_max)
    );
    assert_eq!(nonlinear.names, linear.names);
    // So is the design derived from it, to rounding.
    let (dl, dn) = (
        Design::new(linear).unwrap(),
        Design::new(nonlinear).unwrap(),
    );
    assert!((&dl.k - &dn.k).amax() < 1e-8, "{} vs {}", dl.k, dn.k);
}

#[test]
fn quad_tank_nonlinear_linearized_at_its_operating_point_is_quad_tank() {
    let spec = quad_tank_nonlinear();
    let d = dynamics(&spec);
    let (x_op, u_op) = d.operating_point();
    let (f, jx, ju) = d.rhs_jacobian(x_op, u_op);
    assert!(f.iter().all(|v| v.abs() < 1e-13), "an equilibrium: {f:?}");
    let linear = quad_tank_linear();
    let raw: toml::Value = toml::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/specs/quad-tank.toml"),
        )
        .unwrap(),
    )
    .unwrap();
    let matrix = |key: &str| -> Vec<Vec<f64>> {
        raw[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|row| {
                row.as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_float().unwrap())
                    .collect()
            })
            .collect()
    };
    let (ac, bc) = (matrix("Ac"), matrix("Bc"));
    for i in 0..4 {
        for j in 0..4 {
            assert!(
                (jx[(i, j)] - ac[i][j]).abs() < 1e-12,
                "df/dx[{i}][{j}] {} vs {}",
                jx[(i, j)],
                ac[i][j]
            );
        }
        for j in 0..2 {
            assert!((ju[(i, j)] - bc[i][j]).abs() < 1e-12, "df/du[{i}][{j}]");
        }
    }
    // The discrete linearization is RK4's (two steps of 0.05 s), within RK4's error
    // of the exact zero-order hold of the linear spec: (0.05 s)^5 / 120 per step.
    assert!(
        (&spec.a - &linear.a).amax() < 1e-7,
        "{} vs {}",
        spec.a,
        linear.a
    );
    assert!(
        (&spec.b - &linear.b).amax() < 1e-7,
        "{} vs {}",
        spec.b,
        linear.b
    );
    assert_ne!(spec.fingerprint(), linear.fingerprint());
    Design::new(spec).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn ball_and_beam_jacobians_are_the_hand_derived_ones(
        r in -0.6..0.6f64, v in -2.0..2.0f64, a in -1.0..1.0f64, u in -10.0..10.0f64,
    ) {
        let spec = catalog::get("ball-and-beam-nonlinear").unwrap();
        let (f, jx, ju) = dynamics(&spec).rhs_jacobian(&[r, v, a], &[u]);
        let c = 5.0 / 7.0;
        let w = 0.44 * u;
        let want_f = [v, c * (r * w * w - G * a.sin()), 0.44 * u];
        let want_jx = [[0.0, 1.0, 0.0], [c * w * w, 0.0, -c * G * a.cos()], [0.0, 0.0, 0.0]];
        let want_ju = [0.0, c * r * 2.0 * 0.44 * w, 0.44];
        for i in 0..3 {
            prop_assert!((f[i] - want_f[i]).abs() < 1e-13);
            for j in 0..3 {
                prop_assert!((jx[(i, j)] - want_jx[i][j]).abs() < 1e-13, "df{}/dx{}", i, j);
            }
            prop_assert!((ju[(i, 0)] - want_ju[i]).abs() < 1e-13, "df{}/du", i);
        }
    }

    #[test]
    fn four_tank_jacobians_are_the_hand_derived_ones(
        h in prop::array::uniform4(0.5..12.0f64), v in prop::array::uniform2(0.0..20.0f64),
    ) {
        let spec = quad_tank_nonlinear();
        let d = dynamics(&spec);
        let p = |name: &str| d.parameters().iter().find(|(n, _)| n == name).unwrap().1;
        let (k1, k13, k2, k24, k3, k4) = (p("k1"), p("k13"), p("k2"), p("k24"), p("k3"), p("k4"));
        let (f, jx, ju) = d.rhs_jacobian(&h, &v);
        let s: Vec<f64> = h.iter().map(|x| x.sqrt()).collect();
        let want_f = [
            -k1 * s[0] + k13 * s[2] + 0.7 * v[0],
            -k2 * s[1] + k24 * s[3] + 0.6 * v[1],
            -k3 * s[2] + 0.4 * v[1],
            -k4 * s[3] + 0.3 * v[0],
        ];
        let half = |k: f64, i: usize| k / (2.0 * s[i]);
        let want_jx = [
            [-half(k1, 0), 0.0, half(k13, 2), 0.0],
            [0.0, -half(k2, 1), 0.0, half(k24, 3)],
            [0.0, 0.0, -half(k3, 2), 0.0],
            [0.0, 0.0, 0.0, -half(k4, 3)],
        ];
        let want_ju = [[0.7, 0.0], [0.0, 0.6], [0.0, 0.4], [0.3, 0.0]];
        for i in 0..4 {
            prop_assert!((f[i] - want_f[i]).abs() < 1e-12);
            for j in 0..4 {
                prop_assert!((jx[(i, j)] - want_jx[i][j]).abs() < 1e-12, "df{}/dx{}", i, j);
            }
            for j in 0..2 {
                prop_assert!((ju[(i, j)] - want_ju[i][j]).abs() < 1e-15, "df{}/du{}", i, j);
            }
        }
    }

    /// The linearization is the first-order part of the step: near rest the nonlinear
    /// and the linear ball and beam differ by at most a constant times |z|^2.
    #[test]
    fn the_linearization_error_of_one_sample_is_second_order(
        z in prop::array::uniform4(-1.0..1.0f64), scale in 1e-4..1e-1f64,
    ) {
        let spec = catalog::get("ball-and-beam-nonlinear").unwrap();
        let x = nalgebra::DVector::from_fn(3, |i, _| z[i] * scale);
        let u = nalgebra::DVector::from_element(1, z[3] * scale * 10.0);
        let nonlinear = spec.model_step(&x, &u);
        let linear = &spec.a * &x + &spec.b * &u;
        let size = x.amax().max(u[0].abs() / 10.0);
        // 5/7 (r adot^2 + g (a - sin a)) over 50 ms, with |adot| <= 4.4 |u| / 10:
        // the bound below is about twice the largest second-order term.
        prop_assert!((nonlinear - linear).amax() <= 0.1 * size * size + 1e-15);
    }
}

#[test]
fn rk4_is_fourth_order_against_the_closed_form_solution() {
    // x' = -2 x + u: x(t) = u/2 + (x0 - u/2) e^{-2t}.
    let spec = ProblemSpec::from_toml(
        r#"
name = "first-order"
dt = 1.0
Q = 1.0
R = 1.0
[dynamics]
states = ["x"]
inputs = ["u"]
f = ["-2*x + u"]
integrator = { method = "rk4", substeps = 1 }
"#,
    )
    .unwrap();
    let d = dynamics(&spec);
    let exact = 0.5 + (1.0 - 0.5) * (-2.0f64).exp();
    let error = |steps: u32| (d.integrate::<f64>(&[1.0], &[1.0], 1.0, steps)[0] - exact).abs();
    let orders: Vec<f64> = [8, 16, 32]
        .iter()
        .map(|&s| (error(s) / error(2 * s)).log2())
        .collect();
    for p in &orders {
        assert!((p - 4.0).abs() < 0.2, "observed orders {orders:?}");
    }
    assert!(error(64) < 1e-8);
}

#[test]
fn the_true_plant_of_a_nonlinear_spec_is_the_nonlinear_physics() {
    // The ball at rest on a tilted beam: it rolls as 5/7 g sin(a), not 5/7 g a.
    let spec = catalog::get("ball-and-beam-nonlinear").unwrap();
    let a0 = 0.6;
    let mut plant = Plant::new(&spec, &PlantConfig::at(vec![0.0, 0.0, a0])).unwrap();
    for _ in 0..4 {
        plant.step(&nalgebra::DVector::zeros(1)).unwrap();
    }
    let t = 0.2;
    let want = -0.5 * (5.0 / 7.0) * G * a0.sin() * t * t;
    let x = plant.state();
    assert!((x[0] - want).abs() < 1e-12, "{} vs {want}", x[0]);
    assert!((x[2] - a0).abs() < 1e-15);
    // The linear model would have rolled it as far as 5/7 g a.
    let linear = -0.5 * (5.0 / 7.0) * G * a0 * t * t;
    assert!((x[0] - linear).abs() > 1e-3);
}

#[test]
fn fingerprints_cover_the_mathematics_not_the_spelling() {
    let base = catalog::get("ball-and-beam-nonlinear").unwrap();
    let fp = base.fingerprint();
    assert_ne!(
        fp,
        catalog::get("ball-and-beam").unwrap().fingerprint(),
        "same A, B; other physics"
    );
    // The document written back, in JSON and in TOML, is the same spec.
    let json = ProblemSpec::from_json(&base.to_json()).unwrap();
    assert_eq!(json, base);
    assert_eq!(json.fingerprint(), fp);
    let toml = ProblemSpec::from_toml(&base.to_toml().unwrap()).unwrap();
    assert_eq!(toml.fingerprint(), fp);
    let mut raw = base.to_raw();
    let d = raw.dynamics.as_mut().unwrap();
    d.f[1] = " 5/7 * ( r*(0.44*V)^2 - (g*sin(a)) )".into();
    assert_eq!(
        ProblemSpec::from_raw(&raw).unwrap().fingerprint(),
        fp,
        "spacing and parentheses"
    );
    let mut renamed = base.to_raw();
    let d = renamed.dynamics.as_mut().unwrap();
    d.states = vec!["pos".into(), "vel".into(), "ang".into()];
    d.f = vec![
        "vel".into(),
        "5/7*(pos*(0.44*V)^2 - g*sin(ang))".into(),
        "0.44*V".into(),
    ];
    assert_eq!(
        ProblemSpec::from_raw(&renamed).unwrap().fingerprint(),
        fp,
        "renamed symbols"
    );

    type Change = Box<dyn Fn(&mut plant_model::RawDynamics)>;
    let changes: Vec<(&str, Change)> = vec![
        (
            "an expression",
            Box::new(|d| d.f[1] = "5/7*(r*(0.44*V)^2 - g*a)".into()),
        ),
        (
            "a parameter",
            Box::new(|d| *d.parameters.get_mut("g").unwrap() = 9.81),
        ),
        (
            "the method",
            Box::new(|d| d.integrator.method = "euler".into()),
        ),
        (
            "the sub-steps",
            Box::new(|d| d.integrator.substeps = Some(5)),
        ),
    ];
    for (what, change) in changes {
        let mut raw = base.to_raw();
        change(raw.dynamics.as_mut().unwrap());
        let spec = ProblemSpec::from_raw(&raw).unwrap();
        assert_ne!(spec.fingerprint(), fp, "changing {what} must change it");
    }
}

#[test]
fn linear_fingerprints_are_unchanged() {
    // Pinned before nonlinear specs existed: a linear spec's canonical form did not
    // change.
    let spec = catalog::get("ball-and-beam").unwrap();
    assert_eq!(
        spec.fingerprint(),
        "sha256:b5b7e35c49011b7a1545a53fbcc93d0430a8a69176c992167a8dc3c907635051"
    );
}

fn error_of(toml_dynamics: &str) -> SpecError {
    let text = format!(
        r#"
name = "bad"
dt = 0.05
Q = [[1.0, 0.0], [0.0, 1.0]]
R = 1.0
[dynamics]
{toml_dynamics}
"#
    );
    ProblemSpec::from_toml(&text).unwrap_err()
}

#[test]
fn bad_dynamics_name_the_field_and_the_column() {
    let ok = r#"states = ["x", "v"]
inputs = ["u"]
integrator = { method = "rk4", substeps = 2 }"#;
    let cases: Vec<(String, &str, &str)> = vec![
        (
            format!("{ok}\nf = [\"v\", \"-sin(x) + u*\"]"),
            "dynamics.f[1]",
            "at column 13: the expression ends",
        ),
        (
            format!("{ok}\nf = [\"v\", \"-k*x + u\"]"),
            "dynamics.f[1]",
            "at column 2: unknown symbol `k` (states: x, v; inputs: u; parameters: none)",
        ),
        (
            format!("{ok}\nf = [\"v\"]"),
            "dynamics.f",
            "has 1 expressions, there are 2 states",
        ),
        (
            format!("{ok}\nf = [\"v\", \"u\"]\nx_op = [0.0]"),
            "dynamics.x_op",
            "must have 2 entries, got 1",
        ),
        (
            format!("{ok}\nf = [\"v\", \"sqrt(x - 1) + u\"]"),
            "dynamics.f[1]",
            "at column 1: not finite at the operating point",
        ),
        (
            format!("{ok}\nf = [\"v\", \"-x + u\"]\nx_op = [1.0, 0.0]"),
            "dynamics.x_op",
            "the operating point is not an equilibrium: f[1] = -1.000000e0",
        ),
        (
            // The input drives nothing and x' = v, v' = x is unstable.
            format!("{ok}\nf = [\"v\", \"x + 0*u\"]"),
            "dynamics",
            "the linearization at the operating point (A, B) is not stabilizable",
        ),
        (
            r#"states = ["x", "v"]
inputs = ["u"]
f = ["v", "u"]
integrator = { method = "rk5" }"#
                .into(),
            "dynamics.integrator.method",
            "must be \"rk4\" or \"euler\", got \"rk5\"",
        ),
        (
            r#"states = ["x", "v"]
inputs = ["u"]
f = ["v", "u"]
integrator = { method = "rk4", substeps = 0 }"#
                .into(),
            "dynamics.integrator.substeps",
            "must be 1 to 1000, got 0",
        ),
        (
            r#"states = ["x", "x"]
inputs = ["u"]
f = ["x", "u"]
integrator = { method = "rk4" }"#
                .into(),
            "dynamics.states[1]",
            "`x` is used twice",
        ),
        (
            r#"states = ["x", "sin"]
inputs = ["u"]
f = ["x", "u"]
integrator = { method = "rk4" }"#
                .into(),
            "dynamics.states[1]",
            "`sin` is reserved",
        ),
        (
            format!("{ok}\nf = [\"v\", \"1/x + u\"]\nx_op = [0.0, 0.0]"),
            "dynamics.f[1]",
            "at column 2: not finite at the operating point",
        ),
    ];
    for (text, field, message) in cases {
        let e = error_of(&text);
        assert_eq!(e.field_name(), Some(field), "{text}\n{e}");
        assert!(e.to_string().contains(message), "{text}\n{e}");
    }
}

#[test]
fn a_nonlinear_spec_gives_no_linear_model_beside_it() {
    let text = r#"
name = "both"
dt = 0.05
A = 1.0
B = 1.0
Q = 1.0
R = 1.0
[dynamics]
states = ["x"]
inputs = ["u"]
f = ["u"]
integrator = { method = "rk4" }
"#;
    let e = ProblemSpec::from_toml(text).unwrap_err();
    assert_eq!(e.field_name(), Some("dynamics"), "{e}");
    // A plant section with dynamics of other dimensions is refused too.
    let text = r#"
name = "plant"
dt = 0.05
A = 1.0
B = 1.0
Q = 1.0
R = 1.0
[plant.dynamics]
states = ["x", "y"]
inputs = ["u"]
f = ["u", "x"]
integrator = { method = "rk4" }
"#;
    let e = ProblemSpec::from_toml(text).unwrap_err();
    assert_eq!(e.field_name(), Some("plant.dynamics"), "{e}");
    assert!(
        e.to_string()
            .contains("has 2 states and 1 inputs, the model has 1 and 1"),
        "{e}"
    );
}

#[test]
fn a_linear_model_may_have_a_nonlinear_true_plant() {
    let mut raw = catalog::raw("ball-and-beam").unwrap();
    raw.plant = Some(plant_model::spec::RawPlant {
        a: None,
        b: None,
        dynamics: catalog::raw("ball-and-beam-nonlinear").unwrap().dynamics,
    });
    let spec = ProblemSpec::from_raw(&raw).unwrap();
    assert!(spec.dynamics.is_none() && spec.plant_dynamics().is_some());
    assert_eq!(
        spec.fingerprint(),
        catalog::get("ball-and-beam").unwrap().fingerprint()
    );
    let back = ProblemSpec::from_json(&spec.to_json()).unwrap();
    assert_eq!(back, spec);
}
