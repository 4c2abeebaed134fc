//! Which files of a `--problems` directory are specs.
//!
//! A directory may hold other `.json` and `.toml` files beside the specs: harness
//! scenarios (the harness docs invite keeping them there), run summaries. The rule: a
//! file is taken as a spec when the top level of its document has at least one field
//! that only a spec has ([`SPEC_ONLY_FIELDS`]: `dt`, `A`, `Q`, `R`, ...; a spec's
//! `name`, `description` and `plant` are left out, since a harness scenario has them
//! too). A file without any is not a spec, and [`not_a_spec`] says why; a harness
//! scenario is named as one by its `problem` key, which every scenario has and no spec
//! may have. A file that is not well-formed enough to tell (a JSON syntax error, an
//! unterminated TOML string or array) is taken as a spec, so that the spec parser says
//! what is wrong with it.
//!
//! [`crate::Engine::load_problems`] skips the files of a directory that are not specs,
//! and refuses a single file given by name that is not one.

use std::collections::BTreeSet;
use std::path::Path;

/// The fields of a spec that a harness scenario never has: every spec field but
/// `name`, `description` and `plant` (the spec format, `plant_model::RawSpec`).
pub const SPEC_ONLY_FIELDS: [&str; 17] = [
    "dt",
    "A",
    "B",
    "Ac",
    "Bc",
    "dynamics",
    "C",
    "Q",
    "R",
    "x_min",
    "x_max",
    "u_min",
    "u_max",
    "terminal",
    "state_names",
    "input_names",
    "output_names",
];

/// Why the document `text` of `path` (TOML when the name ends in `.toml`, else JSON,
/// as [`plant_model::ProblemSpec::from_path`] reads it) is not a spec, or `None` when
/// it is taken as one (see the module docs for the rule).
#[must_use]
pub fn not_a_spec(path: &Path, text: &str) -> Option<String> {
    let is_toml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("toml"));
    let keys = if is_toml {
        toml_top_level_keys(text)?
    } else {
        match serde_json::from_str::<serde_json::Value>(text).ok()? {
            serde_json::Value::Object(map) => map.keys().cloned().collect(),
            _ => return Some("not a spec: the JSON document is not an object".to_owned()),
        }
    };
    if SPEC_ONLY_FIELDS.iter().any(|f| keys.contains(*f)) {
        return None;
    }
    Some(if keys.contains("problem") {
        "not a spec but a harness scenario: it has `problem` and none of a spec's fields `dt`, `A`, `Ac`, `dynamics`, `Q`, `R`, ...".to_owned()
    } else {
        "not a spec: none of a spec's fields `dt`, `A`, `Ac`, `dynamics`, `Q`, `R`, ... at its top level".to_owned()
    })
}

/// The keys of a TOML document's top-level table (`toml` parses it); `None` when it is
/// not TOML.
fn toml_top_level_keys(text: &str) -> Option<BTreeSet<String>> {
    let table: toml::Table = toml::from_str(text).ok()?;
    Some(table.keys().cloned().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(text: &str) -> Vec<String> {
        toml_top_level_keys(text)
            .expect("lexically TOML")
            .into_iter()
            .collect()
    }

    #[test]
    fn toml_top_level_keys_are_the_top_level_table_s() {
        let text = r#"
# a comment = 1
name = "x # not a comment" # a comment
"dt" = 0.1
description = """
problem = "inside a string"
[cloud]
"""
A = [
  [1.0, 0.1], # problem = 2
  [0.0, 1.0],
]
lit = 'C:\path'
plant.dynamics = { f = ["v"] }

[dynamics]
f = ["x1 + u1"]
[[steps]]
Q = 1
[ "x_min" . sub ]
"#;
        assert_eq!(
            keys(text),
            [
                "A",
                "description",
                "dt",
                "dynamics",
                "lit",
                "name",
                "plant",
                "steps",
                "x_min"
            ]
        );
    }

    #[test]
    fn malformed_toml_is_left_to_the_spec_parser() {
        for text in [
            "name = \"open",
            "A = [[1.0]",
            "just words\n",
            "[cloud",
            "x = ]",
        ] {
            assert_eq!(toml_top_level_keys(text), None, "{text:?}");
            assert_eq!(not_a_spec(Path::new("s.toml"), text), None, "{text:?}");
        }
    }

    #[test]
    fn every_harness_scenario_is_not_a_spec_and_every_catalog_spec_is_one() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../harness/scenarios");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            let why = not_a_spec(&path, &text).unwrap_or_else(|| panic!("{}", path.display()));
            assert!(
                why.contains("harness scenario"),
                "{}: {why}",
                path.display()
            );
            seen += 1;
        }
        assert!(seen > 10, "{seen} scenarios");
        for name in plant_model::catalog::NAMES {
            let raw = plant_model::catalog::raw(name).unwrap();
            let json = serde_json::to_string(&raw).unwrap();
            assert_eq!(not_a_spec(Path::new("s.json"), &json), None, "{name}");
            let toml = plant_model::ProblemSpec::from_raw(&raw)
                .unwrap()
                .to_toml()
                .unwrap();
            assert_eq!(not_a_spec(Path::new("s.toml"), &toml), None, "{name}");
            // Every field a spec serializes is known here, as spec-only or shared.
            let value = serde_json::to_value(&raw).unwrap();
            for key in value.as_object().unwrap().keys() {
                assert!(
                    SPEC_ONLY_FIELDS.contains(&key.as_str())
                        || ["name", "description", "plant"].contains(&key.as_str()),
                    "{name}: {key}"
                );
            }
        }
    }

    #[test]
    fn other_documents_say_why_they_are_not_specs() {
        let why = not_a_spec(Path::new("summary.json"), r#"{"name": "run", "rows": []}"#);
        assert!(why.unwrap().contains("none of a spec's fields"));
        let why = not_a_spec(Path::new("list.json"), "[1, 2]");
        assert!(why.unwrap().contains("not an object"));
        assert_eq!(not_a_spec(Path::new("broken.json"), "{\"dt\": "), None);
        let why = not_a_spec(Path::new("notes.toml"), "[tool]\ndt = 1\n");
        assert!(why.unwrap().contains("none of a spec's fields"));
    }
}
