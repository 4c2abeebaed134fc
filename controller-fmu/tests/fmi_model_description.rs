//! `modelDescription.xml` read back as XML and checked against the FMI 2.0 rules that
//! fmpy's `validate_fmu` applies (the Python tests run fmpy itself on the packaged FMU).

use std::collections::HashSet;

use controller_fmu::fmi::{FmuSpec, model_description};

fn fmu() -> FmuSpec {
    FmuSpec::catalog("ball-and-beam").unwrap()
}

fn xml() -> String {
    model_description(&fmu())
}

#[test]
fn root_and_capabilities() {
    let text = xml();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "fmiModelDescription");
    assert_eq!(root.attribute("fmiVersion"), Some("2.0"));
    assert_eq!(root.attribute("modelName"), Some("AssistedController"));
    assert_eq!(root.attribute("guid"), Some(fmu().guid()));
    assert_eq!(
        root.attribute("variableNamingConvention"),
        Some("structured")
    );
    let cs = root
        .children()
        .find(|n| n.has_tag_name("CoSimulation"))
        .unwrap();
    assert_eq!(cs.attribute("modelIdentifier"), Some("AssistedController"));
    assert_eq!(cs.attribute("canGetAndSetFMUstate"), Some("true"));
    assert_eq!(cs.attribute("canSerializeFMUstate"), Some("true"));
    assert_eq!(
        cs.attribute("canHandleVariableCommunicationStepSize"),
        Some("false")
    );
    assert_eq!(
        cs.attribute("canBeInstantiatedOnlyOncePerProcess"),
        Some("false")
    );
    let de = root
        .children()
        .find(|n| n.has_tag_name("DefaultExperiment"))
        .unwrap();
    assert_eq!(de.attribute("stepSize"), Some("0.05"));
    // The schema's element order.
    let order: Vec<&str> = root
        .children()
        .filter(roxmltree::Node::is_element)
        .map(|n| n.tag_name().name())
        .collect();
    assert_eq!(
        order,
        [
            "CoSimulation",
            "LogCategories",
            "DefaultExperiment",
            "ModelVariables",
            "ModelStructure"
        ]
    );
}

/// FMI 2.0 structured names: identifiers with optional `[i,j]` indices, dot-separated.
fn structured_name(name: &str) -> bool {
    name.split('.').all(|part| {
        let (base, index) = match part.find('[') {
            Some(i) => (&part[..i], Some(&part[i..])),
            None => (part, None),
        };
        let ident = base
            .chars()
            .next()
            .is_some_and(|c| c == '_' || c.is_ascii_alphabetic())
            && base.chars().all(|c| c == '_' || c.is_ascii_alphanumeric());
        let index_ok = index.is_none_or(|ix| {
            ix.ends_with(']')
                && ix[1..ix.len() - 1]
                    .split(',')
                    .all(|d| !d.is_empty() && d.chars().all(|c| c.is_ascii_digit()))
        });
        ident && index_ok
    })
}

#[test]
fn variables_follow_the_fmi_rules() {
    let text = xml();
    let doc = roxmltree::Document::parse(&text).unwrap();
    let vars: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.has_tag_name("ScalarVariable"))
        .collect();
    assert_eq!(vars.len(), fmu().table().variables().len());
    let legal: HashSet<(&str, &str, &str)> = [
        ("parameter", "fixed", "exact"),
        ("parameter", "tunable", "exact"),
        // No `initial` on inputs (FMI 2.0 section 2.2.7).
        ("input", "discrete", ""),
        ("input", "continuous", ""),
        ("output", "discrete", "exact"),
        ("output", "continuous", "exact"),
    ]
    .into_iter()
    .collect();
    let mut names = HashSet::new();
    let mut vrs = HashSet::new();
    let mut output_indices = Vec::new();
    for (i, v) in vars.iter().enumerate() {
        let name = v.attribute("name").unwrap();
        assert!(names.insert(name), "duplicate name {name}");
        assert!(structured_name(name), "{name}");
        assert!(vrs.insert(v.attribute("valueReference").unwrap()));
        let combo = (
            v.attribute("causality").unwrap(),
            v.attribute("variability").unwrap(),
            v.attribute("initial").unwrap_or(""),
        );
        assert!(legal.contains(&combo), "{name}: {combo:?}");
        let ty = v.children().find(roxmltree::Node::is_element).unwrap();
        assert!(ty.attribute("start").is_some(), "{name} has no start value");
        if ty.tag_name().name() != "Real" {
            assert_ne!(combo.1, "continuous", "{name}: only Real may be continuous");
        }
        if combo.0 == "output" {
            output_indices.push((i + 1).to_string());
        }
    }
    let listed: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("Outputs"))
        .flat_map(|n| n.children().filter(|c| c.has_tag_name("Unknown")))
        .map(|u| u.attribute("index").unwrap().to_owned())
        .collect();
    assert_eq!(listed, output_indices);
    // Every output has an exact start, so none is an initial unknown.
    assert!(!doc.descendants().any(|n| n.has_tag_name("InitialUnknowns")));
}

#[test]
fn structured_names_are_checked() {
    assert!(structured_name("x_hat[3]") && structured_name("a.b[1,2]"));
    assert!(!structured_name("3x") && !structured_name("y[]") && !structured_name("y[a]"));
}
