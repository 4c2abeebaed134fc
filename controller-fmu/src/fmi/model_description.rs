//! `modelDescription.xml` and the GUID, both generated from the [`VariableTable`].
//!
//! The GUID is a hash of the description itself (written with an empty GUID), so any
//! change of a name, value reference, type, causality, variability, start value or
//! capability flag gives a new GUID, and `fmi2Instantiate` rejects a description that
//! does not match the binary.

use std::fmt::Write as _;

use super::log::Category;
use super::variables::{Causality, DEFAULT_STEP_SIZE_S, VariableTable};
use super::{MODEL_IDENTIFIER, VERSION};

/// `DefaultExperiment stopTime`: the length of the paper's reference schedule, 12 s.
pub const DEFAULT_STOP_TIME_S: f64 = 12.0;

/// The GUID of the FMU described by `table`, in the usual `{8-4-4-4-12}` form.
#[must_use]
pub fn guid(table: &VariableTable) -> String {
    let text = render(table, "");
    // Two FNV-1a passes with different offsets make 128 bits; FNV is stable across
    // platforms and Rust versions (std's hasher is not).
    let hi = fnv1a64(text.as_bytes(), 0xcbf2_9ce4_8422_2325);
    let lo = fnv1a64(text.as_bytes(), 0x6c62_272e_07bb_0142);
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        hi >> 32,
        (hi >> 16) & 0xffff,
        hi & 0xffff,
        lo >> 48,
        lo & 0xffff_ffff_ffff
    )
}

fn fnv1a64(bytes: &[u8], offset: u64) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes
        .iter()
        .fold(offset, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// The complete `modelDescription.xml` of the FMU described by `table`.
#[must_use]
pub fn model_description(table: &VariableTable) -> String {
    render(table, &guid(table))
}

/// Escapes text for an XML attribute value.
fn attr(text: &str) -> String {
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

fn render(table: &VariableTable, guid: &str) -> String {
    let dims = table.dims();
    let mut x = String::with_capacity(8192);
    // `write!` into a String cannot fail.
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        x,
        r#"<fmiModelDescription
  fmiVersion="2.0"
  modelName="{MODEL_IDENTIFIER}"
  guid="{}"
  description="{}"
  version="{VERSION}"
  generationTool="controller-fmu {VERSION}"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">"#,
        attr(guid),
        attr(&format!(
            "Assisted controller: a local LQR assisted by a stateless cloud MPC function \
             (HTTP/JSON), for problems with {dims}"
        )),
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation
    modelIdentifier="{MODEL_IDENTIFIER}"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="false"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false"/>"#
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
        r#"  <DefaultExperiment startTime="0" stopTime="{DEFAULT_STOP_TIME_S}" stepSize="{DEFAULT_STEP_SIZE_S}"/>"#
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
    use super::super::variables::{Dims, FMU_DIMS};
    use super::*;

    #[test]
    fn guid_is_stable_and_follows_the_table() {
        let table = VariableTable::fmu();
        let g = guid(&table);
        assert_eq!(g, guid(&VariableTable::fmu()));
        assert_eq!(g.len(), 38, "{g}");
        assert!(g.starts_with('{') && g.ends_with('}'));
        let other = VariableTable::new(Dims {
            states: 2,
            ..FMU_DIMS
        });
        assert_ne!(g, guid(&other));
        assert!(model_description(&table).contains(&format!("guid=\"{g}\"")));
    }

    #[test]
    fn fnv_matches_the_reference_vectors() {
        // FNV-1a 64 test vectors (Fowler, Noll, Vo).
        assert_eq!(fnv1a64(b"", 0xcbf2_9ce4_8422_2325), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a", 0xcbf2_9ce4_8422_2325), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(
            fnv1a64(b"foobar", 0xcbf2_9ce4_8422_2325),
            0x8594_4171_f739_67e8
        );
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
        let table = VariableTable::fmu();
        let xml = model_description(&table);
        let outputs = table
            .variables()
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .count();
        assert_eq!(outputs, 1 + 3 + 3);
        assert_eq!(xml.matches("<Unknown ").count(), outputs);
        assert!(xml.contains(r#"stepSize="0.05""#));
        assert!(xml.contains(r#"modelIdentifier="AssistedController""#));
    }
}
