//! `modelDescription.xml`, generated from the [`VariableTable`](super::variables::VariableTable) of an [`FmuSpec`].
//!
//! The GUID is the spec's ([`FmuSpec::guid`]: the packaged spec file and the crate
//! version), so `fmi2Instantiate`, which reads the same file from the FMU's resources,
//! rejects a description that belongs to another spec or build.

use std::fmt::Write as _;

use super::log::Category;
use super::resource::FmuSpec;
use super::variables::Causality;
use super::{MODEL_IDENTIFIER, VERSION};

/// `DefaultExperiment stopTime`: the length of the paper's reference schedule, 12 s.
pub const DEFAULT_STOP_TIME_S: f64 = 12.0;

/// The complete `modelDescription.xml` of the FMU for `fmu` with the default model
/// identifier ([`MODEL_IDENTIFIER`]).
#[must_use]
pub fn model_description(fmu: &FmuSpec) -> String {
    model_description_as(fmu, MODEL_IDENTIFIER)
}

/// The complete `modelDescription.xml` of the FMU for `fmu`, with `model_identifier`
/// as `modelName` and `modelIdentifier` (the caller checked it is a C identifier).
#[must_use]
pub fn model_description_as(fmu: &FmuSpec, model_identifier: &str) -> String {
    render(fmu, model_identifier)
}

/// Escapes text for an XML attribute value.
pub(crate) fn attr(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
    out
}

/// What differs between the FMUs of this library in the part of `modelDescription.xml`
/// before `<ModelVariables>`.
pub(crate) struct Preamble<'a> {
    pub(crate) model_identifier: &'a str,
    pub(crate) guid: &'a str,
    pub(crate) description: &'a str,
    /// `canGetAndSetFMUstate` and `canSerializeFMUstate`.
    pub(crate) fmu_states: bool,
    /// `DefaultExperiment stepSize`: the spec's `dt`.
    pub(crate) dt_s: f64,
}

/// Writes the XML declaration, `<fmiModelDescription ...>`, `<CoSimulation/>`, the log
/// categories and the default experiment.
pub(crate) fn preamble(x: &mut String, p: &Preamble<'_>) {
    // `write!` into a String cannot fail.
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription
  fmiVersion="2.0"
  modelName="{}"
  guid="{}"
  description="{}"
  version="{VERSION}"
  generationTool="controller-fmu {VERSION}"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">"#,
        attr(p.model_identifier),
        attr(p.guid),
        attr(p.description),
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation
    modelIdentifier="{}"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="false"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="{states}"
    canSerializeFMUstate="{states}"
    providesDirectionalDerivative="false"/>"#,
        attr(p.model_identifier),
        states = p.fmu_states,
    );
    let _ = writeln!(x, "  <LogCategories>");
    for c in Category::ALL {
        let _ = writeln!(
            x,
            r#"    <Category name="{}" description="{}"/>"#,
            attr(c.name()),
            attr(c.description())
        );
    }
    let _ = writeln!(x, "  </LogCategories>");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0" stopTime="{DEFAULT_STOP_TIME_S}" stepSize="{}"/>"#,
        p.dt_s
    );
}

fn render(fmu: &FmuSpec, model_identifier: &str) -> String {
    let table = fmu.table();
    let spec = fmu.spec();
    let dims = table.dims();
    let mut x = String::with_capacity(8192);
    let description = format!(
        "Assisted controller: a local LQR assisted by a stateless cloud MPC function \
         (HTTP/JSON), made for the problem {:?} ({dims}, sample period {} s)",
        spec.name, spec.dt_s
    );
    preamble(
        &mut x,
        &Preamble {
            model_identifier,
            guid: fmu.guid(),
            description: &description,
            fmu_states: true,
            dt_s: spec.dt_s,
        },
    );
    let _ = writeln!(x, "  <ModelVariables>");
    for (i, v) in table.variables().iter().enumerate() {
        let _ = writeln!(x, "    <!-- index {} -->", i + 1);
        // FMI 2.0 (section 2.2.7) does not allow `initial` on inputs; their start value
        // is required instead. Parameters and outputs start exactly at `start`.
        let initial = if v.causality.as_str() == "input" {
            ""
        } else {
            r#" initial="exact""#
        };
        let _ = writeln!(
            x,
            r#"    <ScalarVariable name="{}" valueReference="{}" causality="{}" variability="{}"{initial} description="{}">"#,
            attr(&v.name),
            v.value_reference,
            v.causality.as_str(),
            v.variability.as_str(),
            attr(&v.description),
        );
        let _ = writeln!(
            x,
            r#"      <{} start="{}"/>"#,
            v.ty.as_str(),
            attr(&v.start.to_xml_value())
        );
        let _ = writeln!(x, "    </ScalarVariable>");
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    let _ = writeln!(x, "    <Outputs>");
    for (i, v) in table.variables().iter().enumerate() {
        if v.causality == Causality::Output {
            // No direct feedthrough: the outputs at t + h come from the inputs at t.
            let _ = writeln!(x, r#"      <Unknown index="{}" dependencies=""/>"#, i + 1);
        }
    }
    let _ = writeln!(x, "    </Outputs>");
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_guid_is_the_specs() {
        let fmu = FmuSpec::catalog("ball-and-beam").unwrap();
        let xml = model_description(&fmu);
        assert!(xml.contains(&format!("guid=\"{}\"", fmu.guid())));
        let other = FmuSpec::catalog("paper-example").unwrap();
        assert!(!model_description(&other).contains(fmu.guid()));
    }

    #[test]
    fn attributes_are_escaped() {
        assert_eq!(
            attr(r#"a<b & "c" 'd'>"#),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;"
        );
        assert_eq!(attr("|r - x|"), "|r - x|");
    }

    #[test]
    fn every_output_is_listed_once_in_the_model_structure() {
        let fmu = FmuSpec::catalog("ball-and-beam").unwrap();
        let table = fmu.table();
        let xml = model_description(&fmu);
        let outputs = table
            .variables()
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .count();
        assert_eq!(outputs, 1 + 3 + 3);
        assert_eq!(xml.matches("<Unknown ").count(), outputs);
        assert!(xml.contains(r#"stepSize="0.05""#));
        assert!(xml.contains(r#"modelIdentifier="AssistedController""#));
        let named = model_description_as(&fmu, "MyPlant");
        assert!(named.contains(r#"modelIdentifier="MyPlant""#));
        assert!(named.contains(r#"modelName="MyPlant""#));
    }
}
