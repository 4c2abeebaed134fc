//! Every class of bad spec is rejected with a message that names the field.

use plant_model::{Design, ProblemSpec, SpecError};

const GOOD: &str = r#"{
  "name": "t", "dt": 0.05,
  "A": [[0.9752, 1.4544], [-0.0327, 0.9315]],
  "B": [[0.0248], [0.0327]],
  "Q": [[10, 0], [0, 10]], "R": [[1]],
  "x_min": [-5, -0.2], "x_max": [5, 0.2], "u_min": [-1.75], "u_max": [1.75]
}"#;

fn with(key: &str, value: serde_json::Value) -> String {
    let mut v: serde_json::Value = serde_json::from_str(GOOD).unwrap();
    if value.is_null() {
        v.as_object_mut().unwrap().remove(key);
    } else {
        v[key] = value;
    }
    v.to_string()
}

fn field_of(text: &str) -> (String, String) {
    match ProblemSpec::from_json(text) {
        Err(e @ SpecError::Field { .. }) => (e.field_name().unwrap().to_string(), e.to_string()),
        Err(e) => panic!("expected a field error, got {e}"),
        Ok(_) => panic!("spec was accepted"),
    }
}

#[track_caller]
fn assert_field(text: &str, field: &str, words: &str) {
    let (f, msg) = field_of(text);
    assert_eq!(f, field, "message: {msg}");
    assert!(
        msg.contains(field) && msg.contains(words),
        "message {msg:?} should name `{field}` and say {words:?}"
    );
}

#[test]
fn good_spec_parses() {
    let spec = ProblemSpec::from_json(GOOD).unwrap();
    assert_eq!((spec.states(), spec.inputs(), spec.outputs()), (2, 1, 2));
}

#[test]
fn ragged_matrix_names_the_field() {
    assert_field(&with("A", serde_json::json!([[1, 2], [3]])), "A", "ragged");
}

#[test]
fn mismatched_dimensions_name_the_field() {
    assert_field(
        &with("B", serde_json::json!([[1], [2], [3]])),
        "B",
        "2 rows",
    );
    assert_field(
        &with("Q", serde_json::json!([[1, 0, 0], [0, 1, 0], [0, 0, 1]])),
        "Q",
        "2x2",
    );
    assert_field(&with("R", serde_json::json!([[1, 0], [0, 1]])), "R", "1x1");
    assert_field(&with("C", serde_json::json!([[1, 0, 0]])), "C", "2 columns");
    assert_field(
        &with("x_min", serde_json::json!([-5])),
        "x_min",
        "2 entries",
    );
    assert_field(&with("A", serde_json::json!([[1, 2]])), "A", "square");
}

#[test]
fn non_finite_numbers_name_the_field() {
    // JSON cannot spell NaN, TOML can.
    let toml = r#"
name = "t"
dt = 0.05
A = [[1.0, nan], [0.0, 1.0]]
B = [[0.0], [1.0]]
Q = [[1.0, 0.0], [0.0, 1.0]]
R = [[1.0]]
"#;
    let e = ProblemSpec::from_toml(toml).unwrap_err();
    assert_eq!(e.field_name(), Some("A[0][1]"), "{e}");
    assert!(e.to_string().contains("finite"));
    let toml_inf = toml
        .replace("A = [[1.0, nan]", "A = [[1.0, 0.0]")
        .replace("R = [[1.0]]", "R = [[1.0]]\nu_max = [inf]");
    let e = ProblemSpec::from_toml(&toml_inf).unwrap_err();
    assert_eq!(e.field_name(), Some("u_max[0]"), "{e}");
}

#[test]
fn inverted_bounds_name_the_field() {
    assert_field(
        &with("x_min", serde_json::json!([6, -0.2])),
        "x_min[0]",
        "above x_max[0]",
    );
    assert_field(
        &with("u_min", serde_json::json!([2])),
        "u_min[0]",
        "above u_max[0]",
    );
}

#[test]
fn r_must_be_positive_definite() {
    assert_field(
        &with("R", serde_json::json!([[0]])),
        "R",
        "positive definite",
    );
    assert_field(
        &with("R", serde_json::json!([[-1]])),
        "R",
        "positive definite",
    );
}

#[test]
fn q_must_be_positive_semidefinite_and_symmetric() {
    assert_field(
        &with("Q", serde_json::json!([[1, 0], [0, -1]])),
        "Q",
        "positive semidefinite",
    );
    assert_field(
        &with("Q", serde_json::json!([[1, 1], [0, 1]])),
        "Q",
        "symmetric",
    );
}

#[test]
fn unstabilizable_pair_names_b() {
    // The unstable mode x1 (eigenvalue 1.2) is not reached by the input.
    let text = with("A", serde_json::json!([[1.2, 0], [0, 0.5]]));
    let text = {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["B"] = serde_json::json!([[0], [1]]);
        v.to_string()
    };
    assert_field(&text, "B", "not stabilizable");
}

#[test]
fn dt_must_be_positive() {
    assert_field(&with("dt", serde_json::json!(0)), "dt", "positive");
    assert_field(&with("dt", serde_json::json!(-0.1)), "dt", "positive");
}

#[test]
fn model_must_be_given_once() {
    assert_field(&with("B", serde_json::Value::Null), "B", "missing");
    let both = {
        let mut v: serde_json::Value = serde_json::from_str(GOOD).unwrap();
        v["Ac"] = serde_json::json!([[0, 1], [0, 0]]);
        v["Bc"] = serde_json::json!([[0], [1]]);
        v.to_string()
    };
    assert_field(&both, "Ac", "not both");
}

#[test]
fn unknown_terminal_kind_and_unknown_fields_are_rejected() {
    assert_field(
        &with("terminal", serde_json::json!("ellipsoid")),
        "terminal",
        "invariant",
    );
    let e = ProblemSpec::from_json(&with("x_mx", serde_json::json!([1, 1]))).unwrap_err();
    assert!(e.to_string().contains("x_mx"), "{e}");
}

#[test]
fn undetectable_cost_is_rejected_by_the_design_naming_q() {
    // Unstable, controllable, but Q does not see the unstable mode.
    let text =
        r#"{"name":"t","dt":0.1,"A":[[1.1,0],[0,0.5]],"B":[[1],[1]],"Q":[[0,0],[0,1]],"R":[[1]]}"#;
    let spec = ProblemSpec::from_json(text).unwrap();
    let e = Design::new(spec).unwrap_err();
    assert!(e.to_string().contains("`Q`"), "{e}");
}

#[test]
fn no_finite_invariant_set_names_terminal() {
    // A lightly damped, slowly rotating closed loop (radius 0.9999, 0.01 rad per
    // step; the input is so expensive that the LQR barely acts): the bound on x1 keeps
    // cutting new faces for about 2*pi/0.01 = 628 steps, beyond the step budget.
    let text = r#"{"name":"t","dt":0.1,"A":[[0.9998500054166236,-0.009998833350833248],[0.009998833350833248,0.9998500054166236]],"B":[[0],[1]],
        "Q":[[1e-6,0],[0,1e-6]],"R":[[1e8]],"x_min":[-1,-1000],"x_max":[1,1000]}"#;
    let spec = ProblemSpec::from_json(text).unwrap();
    let e = Design::new(spec).unwrap_err();
    assert!(
        e.to_string().contains("`terminal`") && e.to_string().contains("finitely determined"),
        "{e}"
    );
}

#[test]
fn names_are_optional_checked_and_kept() {
    let spec = ProblemSpec::from_json(&with(
        "state_names",
        serde_json::json!(["position m", "velocity m/s"]),
    ))
    .unwrap();
    assert_eq!(spec.names.state(1), Some("velocity m/s"));
    assert_eq!(spec.names.input(0), None);
    // They survive the round trip through the document (the FMU packages it).
    let again = ProblemSpec::from_json(&spec.to_json()).unwrap();
    assert_eq!(again.names, spec.names);
    assert_field(
        &with("state_names", serde_json::json!(["only one"])),
        "state_names",
        "has 1 names, the model has 2 states",
    );
    assert_field(
        &with("input_names", serde_json::json!(["u", "v"])),
        "input_names",
        "1 inputs",
    );
    assert_field(
        &with("output_names", serde_json::json!(["a", ""])),
        "output_names",
        "empty",
    );
}

#[test]
fn a_discretization_that_overflows_says_what_overflowed_not_an_entry_of_ac() {
    let continuous = |ac: serde_json::Value, dt: f64| {
        let mut v: serde_json::Value = serde_json::from_str(GOOD).unwrap();
        let object = v.as_object_mut().unwrap();
        object.remove("A");
        object.remove("B");
        v["Ac"] = ac;
        v["Bc"] = serde_json::json!([[0], [1]]);
        v["dt"] = dt.into();
        v.to_string()
    };
    // exp(Ac dt) overflows although Ac[0][0] = 1 is finite.
    let (field, message) = field_of(&continuous(
        serde_json::json!([[1.0, 1.0], [0, 800.0]]),
        1.0,
    ));
    assert_eq!(field, "Ac", "{message}");
    assert!(
        message.contains("discretized") && message.contains("overflows"),
        "{message}"
    );
    assert!(!message.contains("Ac[0][0]"), "{message}");
    // Beyond the norm the exponential is tried at: refused before it is computed.
    let (field, message) = field_of(&continuous(serde_json::json!([[1.0, 0], [0, 1e31]]), 1.0));
    assert_eq!(field, "Ac", "{message}");
    assert!(message.contains("too large to discretize"), "{message}");
    // An entry times dt that overflows.
    let (field, message) = field_of(&continuous(serde_json::json!([[1.0, 0], [0, 1e300]]), 1e10));
    assert_eq!(field, "Ac", "{message}");
    assert!(message.contains("Ac[1][1] dt overflows"), "{message}");
}
