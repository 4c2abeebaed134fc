//! The FMU's variable documentation cannot drift: `controller-fmu/docs/variables.md` is
//! what the generator writes for the default FMU, and it lists exactly the variables
//! of the `modelDescription.xml` inside the FMU that the packager writes, with the same
//! value references, types, causalities, variabilities, start values and descriptions.

use std::io::{Cursor, Read};

use controller_fmu::fmi::package::{
    VARIABLES_MD_COMMAND, VARIABLES_MD_FILE, variables_markdown, write_fmu,
};
use controller_fmu::fmi::{Call, FmuSpec, MODEL_IDENTIFIER};

/// The committed file.
const COMMITTED: &str = include_str!("../docs/variables.md");

/// The FMU that `fmu-package` writes by default.
fn default_fmu() -> FmuSpec {
    FmuSpec::catalog("ball-and-beam").unwrap()
}

/// One variable as a document states it.
#[derive(Debug, Clone, PartialEq)]
struct Row {
    name: String,
    value_reference: String,
    ty: String,
    causality: String,
    variability: String,
    start: String,
    description: String,
}

/// A stand-in for the cdylib: the packager only checks that it names every export.
fn fake_binary() -> Vec<u8> {
    let mut binary = b"\x7fELF".to_vec();
    for call in Call::ALL {
        binary.extend_from_slice(call.name().as_bytes());
        binary.push(0);
    }
    binary
}

/// `modelDescription.xml` as the packager writes it into the FMU archive.
fn packaged_model_description(fmu: &FmuSpec, model_identifier: &str) -> String {
    let archive = write_fmu(
        &fake_binary(),
        fmu,
        model_identifier,
        Cursor::new(Vec::new()),
    )
    .unwrap()
    .into_inner();
    let mut zip = zip::ZipArchive::new(Cursor::new(archive)).unwrap();
    let mut xml = String::new();
    zip.by_name("modelDescription.xml")
        .unwrap()
        .read_to_string(&mut xml)
        .unwrap();
    xml
}

/// The variables of a `modelDescription.xml`, in document order.
fn xml_rows(xml: &str) -> Vec<Row> {
    let doc = roxmltree::Document::parse(xml).unwrap();
    let vars = doc
        .descendants()
        .find(|n| n.has_tag_name("ModelVariables"))
        .expect("ModelVariables");
    vars.children()
        .filter(|n| n.has_tag_name("ScalarVariable"))
        .map(|v| {
            let typed = v
                .children()
                .find(roxmltree::Node::is_element)
                .expect("a type element");
            let attr = |name: &str| v.attribute(name).unwrap_or_default().to_owned();
            Row {
                name: attr("name"),
                value_reference: attr("valueReference"),
                ty: typed.tag_name().name().to_owned(),
                causality: attr("causality"),
                variability: attr("variability"),
                start: typed.attribute("start").unwrap_or_default().to_owned(),
                description: attr("description"),
            }
        })
        .collect()
}

/// The cells of a Markdown table row, split at the pipes that are not escaped.
fn cells(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cell = String::new();
    let mut chars = line.trim().chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' => {
                if let Some(next) = chars.next() {
                    cell.push(next);
                }
            }
            '|' => out.push(std::mem::take(&mut cell).trim().to_owned()),
            c => cell.push(c),
        }
    }
    // A row starts and ends with a pipe: drop the empty cell before the first.
    out.remove(0);
    out
}

fn unquote(cell: &str) -> String {
    let code = cell.trim_matches('`');
    if code.starts_with('"') {
        serde_json::from_str::<String>(code).unwrap_or_else(|e| panic!("{cell}: {e}"))
    } else {
        code.to_owned()
    }
}

/// The variables of a generated Markdown document, in table order.
fn markdown_rows(md: &str) -> Vec<Row> {
    let mut lines = md.lines().skip_while(|l| !l.starts_with("| name |"));
    let header = lines.next().expect("the table header");
    assert_eq!(
        cells(header),
        [
            "name",
            "value reference",
            "type",
            "causality",
            "variability",
            "start",
            "description"
        ]
    );
    lines
        .skip(1)
        .take_while(|l| l.starts_with('|'))
        .map(|line| {
            let c = cells(line);
            assert_eq!(c.len(), 7, "{line}");
            Row {
                name: unquote(&c[0]),
                value_reference: c[1].clone(),
                ty: c[2].clone(),
                causality: c[3].clone(),
                variability: c[4].clone(),
                start: unquote(&c[5]),
                description: c[6].clone(),
            }
        })
        .collect()
}

#[test]
fn the_committed_variables_md_is_current() {
    let generated = variables_markdown(&default_fmu(), MODEL_IDENTIFIER);
    assert!(
        COMMITTED == generated,
        "{VARIABLES_MD_FILE} is stale: run `{VARIABLES_MD_COMMAND}` (from the workspace root) \
         and commit the result"
    );
}

#[test]
fn the_committed_variables_md_lists_exactly_the_packaged_model_description() {
    let xml = packaged_model_description(&default_fmu(), MODEL_IDENTIFIER);
    let documented = markdown_rows(COMMITTED);
    let declared = xml_rows(&xml);
    assert!(!declared.is_empty());
    let names = |rows: &[Row]| rows.iter().map(|r| r.name.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&documented),
        names(&declared),
        "{VARIABLES_MD_FILE} and modelDescription.xml list different variables"
    );
    for (doc, decl) in documented.iter().zip(&declared) {
        assert_eq!(doc, decl, "{VARIABLES_MD_FILE}: variable {}", decl.name);
    }
}

#[test]
fn the_generator_matches_the_model_description_of_any_spec() {
    // Two inputs, one measured output, names with a pipe: every indexed variable and
    // the escaping are exercised.
    let spec = plant_model::ProblemSpec::from_json(
        r#"{"name": "two-inputs", "dt": 0.1, "A": [[1, 0.1], [0, 1]],
            "B": [[0.1, 0], [0, 0.1]], "C": [[1, 0]], "Q": [[1, 0], [0, 1]],
            "R": [[1, 0], [0, 1]], "u_min": [-1, -1], "u_max": [1, 1],
            "state_names": ["position m", "speed | m/s"],
            "input_names": ["force N", "brake"], "output_names": ["position m"]}"#,
    )
    .unwrap();
    let fmu = FmuSpec::new(&spec);
    let md = variables_markdown(&fmu, "TwoInputs");
    assert!(md.starts_with("# Variables of the TwoInputs FMU"));
    let documented = markdown_rows(&md);
    let declared = xml_rows(&packaged_model_description(&fmu, "TwoInputs"));
    assert_eq!(documented, declared);
    assert!(documented.iter().any(|r| r.name == "u[2]"));
    assert!(
        documented
            .iter()
            .any(|r| r.description.ends_with(": speed | m/s"))
    );
}

#[test]
fn the_readme_and_the_crate_docs_show_the_generated_table() {
    let readme = include_str!("../../README.md");
    assert!(
        readme.contains("(controller-fmu/docs/variables.md)"),
        "the FMU section of README.md links to {VARIABLES_MD_FILE}"
    );
    // The crate docs include the file itself (`controller_fmu::fmi::variables`).
    let module = include_str!("../src/fmi/variables.rs");
    assert!(module.contains(r#"#![doc = include_str!("../../docs/variables.md")]"#));
    // Every parameter the README's FMU section names is a parameter of the table.
    let params: Vec<String> = markdown_rows(COMMITTED)
        .into_iter()
        .filter(|r| r.causality == "parameter")
        .map(|r| r.name)
        .collect();
    let fmu_section = readme
        .split("## The controller FMU")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("README.md has a `## The controller FMU` section");
    for p in &params {
        assert!(
            fmu_section.contains(&format!("`{p}`")),
            "README's FMU section does not name the parameter {p}"
        );
    }
}
