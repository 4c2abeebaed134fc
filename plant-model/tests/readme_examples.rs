//! The spec format documented in `plant-model/README.md` is the one the crate reads:
//! every `json` and `toml` block parses and designs, the examples mean what the text
//! says, and the field table lists exactly the keys of [`RawSpec`].

use std::collections::BTreeSet;

use plant_model::design::{MAX_DETERMINEDNESS_INDEX, STEADY_STATE_MARGIN};
use plant_model::dynamics::{RawDynamics, RawIntegrator};
use plant_model::spec::{RawMatrix, RawPlant};
use plant_model::{Design, ProblemSpec, RawSpec, TerminalKind, catalog};

const README: &str = include_str!("../README.md");

/// The fenced blocks of `README` whose info string is exactly `lang`.
fn blocks(lang: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    for line in README.lines() {
        match &mut current {
            None => {
                if line.trim_start().strip_prefix("```") == Some(lang) {
                    current = Some(String::new());
                }
            }
            Some(text) => {
                if line.trim_start().starts_with("```") {
                    out.push(std::mem::take(text));
                    current = None;
                } else {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
    }
    assert!(
        current.is_none(),
        "an unclosed ```{lang} block in README.md"
    );
    out
}

fn design(spec: ProblemSpec) -> Design {
    let name = spec.name.clone();
    Design::new(spec).unwrap_or_else(|e| panic!("README example {name:?} has no design: {e}"))
}

#[test]
fn every_json_block_is_a_spec_with_a_design() {
    let examples = blocks("json");
    assert!(!examples.is_empty(), "README.md has no ```json example");
    for text in examples {
        let spec = ProblemSpec::from_json(&text)
            .unwrap_or_else(|e| panic!("README ```json block does not parse: {e}\n{text}"));
        design(spec);
    }
}

#[test]
fn every_toml_block_is_a_spec_with_a_design() {
    let examples = blocks("toml");
    assert!(!examples.is_empty(), "README.md has no ```toml example");
    for text in examples {
        let spec = ProblemSpec::from_toml(&text)
            .unwrap_or_else(|e| panic!("README ```toml block does not parse: {e}\n{text}"));
        design(spec);
    }
}

#[test]
fn the_json_example_is_the_catalogs_paper_example() {
    let text = &blocks("json")[0];
    let spec = ProblemSpec::from_json(text).unwrap();
    let builtin = catalog::get("paper-example").unwrap();
    assert_eq!(
        spec, builtin,
        "README says the JSON example is `paper-example`"
    );
    assert_eq!(spec.fingerprint(), builtin.fingerprint());
}

#[test]
fn the_toml_example_is_continuous_with_the_plant_it_describes() {
    let text = &blocks("toml")[0];
    let spec = ProblemSpec::from_toml(text).unwrap();
    let raw: RawSpec = toml::from_str(text).unwrap();
    assert!(
        raw.ac.is_some() && raw.a.is_none(),
        "README says the TOML model is continuous"
    );
    assert_eq!((spec.states(), spec.inputs(), spec.outputs()), (2, 1, 1));
    assert_eq!(spec.terminal, TerminalKind::Invariant);
    assert_eq!(spec.r[(0, 0)], 1.0, "R = 1.0 is a 1x1 matrix");
    // The comment in the example gives the discretization of Bc.
    assert!((spec.b[(0, 0)] - 0.1065).abs() < 1e-4, "{}", spec.b);
    assert!((spec.b[(1, 0)] - 3.9347).abs() < 1e-4, "{}", spec.b);
    // The true plant: the model's A, and 0.8 times its B (to the digits written).
    let (pa, pb) = spec.plant_model();
    assert!(
        (pa - &spec.a).amax() < 1e-6,
        "plant.A is not the model's A: {pa}"
    );
    for i in 0..2 {
        let want = 0.8 * spec.b[(i, 0)];
        assert!(
            (pb[(i, 0)] - want).abs() < 1e-4 * want.abs().max(1.0),
            "{pb}"
        );
    }
    assert_eq!(spec.names.state(1), Some("speed rad/s"));
    // The discrete form written back reads as the same spec (the plant included).
    let back = ProblemSpec::from_toml(&spec.to_toml().unwrap()).unwrap();
    assert_eq!(back.fingerprint(), spec.fingerprint());
    assert_eq!(back.plant, spec.plant);
}

/// A `dynamics` section with every optional field present.
fn dynamics() -> RawDynamics {
    RawDynamics {
        states: vec![],
        inputs: vec![],
        parameters: [("g".to_string(), 1.0)].into_iter().collect(),
        f: vec![],
        x_op: Some(vec![]),
        u_op: Some(vec![]),
        integrator: RawIntegrator {
            method: "rk4".into(),
            substeps: Some(1),
        },
    }
}

/// Every key a spec may have, from a document with every optional field present.
fn every_key() -> BTreeSet<String> {
    let m = || RawMatrix::Scalar(1.0);
    let raw = RawSpec {
        name: "n".into(),
        description: Some(String::new()),
        dt: 1.0,
        a: Some(m()),
        b: Some(m()),
        ac: Some(m()),
        bc: Some(m()),
        dynamics: Some(dynamics()),
        c: Some(m()),
        q: m(),
        r: m(),
        x_min: Some(vec![]),
        x_max: Some(vec![]),
        u_min: Some(vec![]),
        u_max: Some(vec![]),
        terminal: Some("none".into()),
        plant: Some(RawPlant {
            a: Some(m()),
            b: Some(m()),
            dynamics: Some(dynamics()),
        }),
        state_names: Some(vec![]),
        input_names: Some(vec![]),
        output_names: Some(vec![]),
    };
    let value = serde_json::to_value(&raw).unwrap();
    let mut keys = BTreeSet::new();
    for (key, v) in value.as_object().unwrap() {
        keys.insert(key.clone());
        if let Some(inner) = v.as_object() {
            for sub in inner.keys() {
                keys.insert(format!("{key}.{sub}"));
            }
        }
    }
    keys
}

/// The keys of the README's field table (first column of the `### Fields` section).
fn documented_keys() -> BTreeSet<String> {
    let section = README
        .split("### Fields")
        .nth(1)
        .expect("README.md has a `### Fields` section");
    let section = section.split("\n### ").next().unwrap_or(section);
    section
        .lines()
        .filter_map(|line| line.strip_prefix("| `"))
        .filter_map(|rest| rest.split_once('`'))
        .map(|(key, _)| key.to_owned())
        .collect()
}

#[test]
fn the_field_table_lists_exactly_the_keys_of_a_spec() {
    assert_eq!(
        documented_keys(),
        every_key(),
        "the field table of plant-model/README.md differs from RawSpec's keys"
    );
}

#[test]
fn the_catalog_table_lists_the_catalog() {
    let section = README
        .split("### The catalog")
        .nth(1)
        .expect("README.md has a `### The catalog` section");
    let listed: Vec<&str> = section
        .lines()
        .filter_map(|line| line.strip_prefix("| `"))
        .filter_map(|rest| rest.split_once('`'))
        .map(|(name, _)| name)
        .collect();
    assert_eq!(listed, catalog::NAMES);
}

#[test]
fn the_documented_constants_are_the_crates() {
    assert!(README.contains("within\n  400 closed-loop steps"));
    assert_eq!(MAX_DETERMINEDNESS_INDEX, 400);
    assert!(README.contains("keeps 1 % of each bound's half-range"));
    assert_eq!(STEADY_STATE_MARGIN, 0.01);
}

#[test]
fn the_documented_rules_hold() {
    let base = |extra: &str| {
        format!(
            r#"{{"name": "p", "dt": 0.1, "A": [[1, 0.1], [0, 1]], "B": [[0], [0.1]],
                "Q": [[1, 0], [0, 1]], "R": 1{extra}}}"#
        )
    };
    let field = |extra: &str| {
        ProblemSpec::from_json(&base(extra))
            .err()
            .and_then(|e| e.field_name().map(str::to_owned))
    };
    // Defaults: C = I, no bounds, invariant terminal set, no names, no plant.
    let spec = ProblemSpec::from_json(&base("")).unwrap();
    assert_eq!(spec.c, nalgebra::DMatrix::identity(2, 2));
    assert!(
        spec.x_min
            .iter()
            .chain(spec.u_max.iter())
            .all(|x| x.is_infinite())
    );
    assert_eq!(spec.terminal, TerminalKind::Invariant);
    assert!(spec.plant.is_none() && spec.names.states.is_none());
    // One bound side may be given alone; equal bounds are allowed.
    assert!(field(r#", "x_min": [-1, -1]"#).is_none());
    assert!(field(r#", "u_min": [0.5], "u_max": [0.5]"#).is_none());
    // Errors name the field.
    assert_eq!(field(r#", "x_min": [-1]"#).as_deref(), Some("x_min"));
    assert_eq!(field(r#", "terminal": "box""#).as_deref(), Some("terminal"));
    assert_eq!(
        field(r#", "Ac": [[0]], "Bc": [[1]]"#).as_deref(),
        Some("Ac")
    );
    assert_eq!(
        field(r#", "state_names": ["x"]"#).as_deref(),
        Some("state_names")
    );
    assert_eq!(
        field(r#", "plant": {"A": [[1]]}"#).as_deref(),
        Some("plant.A")
    );
    // Unknown keys are refused, at the top level and in `plant`.
    assert!(matches!(
        ProblemSpec::from_json(&base(r#", "x_mx": [1, 1]"#)),
        Err(plant_model::SpecError::Parse(_))
    ));
    assert!(
        ProblemSpec::from_json(&base(r#", "plant": {"A": [[1, 0], [0, 1]], "C": 1}"#)).is_err()
    );
    // TOML's inf is refused with the advice the README gives.
    let toml = "name = \"p\"\ndt = 0.1\nA = 1.0\nB = 1.0\nQ = 1.0\nR = 1.0\nx_max = [inf]\n";
    let err = ProblemSpec::from_toml(toml).unwrap_err();
    assert_eq!(err.field_name(), Some("x_max[0]"));
    assert!(err.to_string().contains("omit the field"), "{err}");
}
