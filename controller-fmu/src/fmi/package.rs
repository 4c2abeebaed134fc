//! The FMU archive for one spec: `modelDescription.xml`, the binary, the spec, the
//! header and documentation, written by the `fmu-package` bin.
//!
//! ```text
//! <ID>.fmu                         (ID: the model identifier, AssistedController by default)
//! ├── modelDescription.xml
//! ├── binaries/linux64/<ID>.so
//! ├── resources/problem.json       (the spec; the `problem` parameter's start value)
//! └── documentation/
//!     ├── index.html               (usage, semantics, this FMU's variables and spec)
//!     └── <ID>.h                   (the cbindgen header of the 44 functions)
//! ```
//!
//! The archive is reproducible: entries in a fixed order, all dated 1980-01-01.

use std::fmt::Write as _;
use std::io::{Seek, Write};

use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

use super::calls::Call;
use super::plant::{PlantFmuSpec, RESOURCE_PLANT_FILE};
use super::resource::{FmuSpec, RESOURCE_SPEC_FILE};
use super::{HEADER, MODEL_IDENTIFIER, VERSION, model_description_as};

/// Path of the binary inside the FMU for `model_identifier`.
#[must_use]
pub fn binary_path(model_identifier: &str) -> String {
    format!("binaries/linux64/{model_identifier}.so")
}

/// The hand-written part of `documentation/index.html`; `<!-- VARIABLES -->`,
/// `<!-- SPEC -->`, `<!-- GUID -->`, `<!-- VERSION -->`, `<!-- MODEL -->` and
/// `<!-- PROBLEM -->` are filled in.
const DOC_TEMPLATE: &str = include_str!("../../docs/index.html");

/// Why an FMU cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    /// The binary does not export every `fmi2*` function (wrong file, or stale build).
    #[error("the FMU binary does not export {0} (is it libcontroller_fmu.so of this build?)")]
    MissingSymbol(&'static str),
    /// Writing the archive failed.
    #[error("cannot write the FMU archive: {0}")]
    Zip(#[from] zip::result::ZipError),
    /// I/O error.
    #[error("cannot write the FMU archive: {0}")]
    Io(#[from] std::io::Error),
    /// The model identifier is not a C identifier.
    #[error(
        "model identifier {0:?}: expected a C identifier (letters, digits, _; not starting with a digit)"
    )]
    ModelIdentifier(String),
}

/// Checks that `id` can name the shared library and its functions' prefix: a C
/// identifier of at most 64 characters.
///
/// # Errors
///
/// [`PackageError::ModelIdentifier`].
pub fn check_model_identifier(id: &str) -> Result<(), PackageError> {
    let mut chars = id.chars();
    let ok = id.len() <= 64
        && chars
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(PackageError::ModelIdentifier(id.to_owned()))
    }
}

fn escape_html(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `documentation/index.html`: the hand-written text with the variables, spec and
/// GUID of the FMU for `fmu` filled in.
#[must_use]
pub fn documentation_html(fmu: &FmuSpec, model_identifier: &str) -> String {
    let table = fmu.table();
    let spec = fmu.spec();
    let mut rows = String::new();
    let _ = writeln!(
        rows,
        "<table>\n<tr><th>name</th><th>value reference</th><th>type</th><th>causality</th>\
         <th>variability</th><th>start</th><th>description</th></tr>"
    );
    for v in table.variables() {
        let _ = writeln!(
            rows,
            "<tr><td><code>{}</code></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td><code>{}</code></td><td>{}</td></tr>",
            escape_html(&v.name),
            v.value_reference,
            v.ty.as_str(),
            v.causality.as_str(),
            v.variability.as_str(),
            escape_html(&format!("{:?}", v.start.to_xml_value())),
            escape_html(&v.description)
        );
    }
    let _ = writeln!(rows, "</table>");
    let mut about = format!(
        "<p>Made for the problem <code>{}</code>{}: {}, sample period {} s. This spec is \
         <code>resources/{RESOURCE_SPEC_FILE}</code>, the start value of \
         <code>problem</code>:</p>\n",
        escape_html(&spec.name),
        spec.description
            .as_deref()
            .map(|d| format!(" ({})", escape_html(d)))
            .unwrap_or_default(),
        table.dims(),
        spec.dt_s
    );
    let _ = writeln!(
        about,
        "<pre>{}</pre>",
        escape_html(&String::from_utf8_lossy(fmu.bytes()))
    );
    DOC_TEMPLATE
        .replace("<!-- VARIABLES -->", &rows)
        .replace("<!-- SPEC -->", &about)
        .replace("<!-- GUID -->", &escape_html(fmu.guid()))
        .replace("<!-- VERSION -->", VERSION)
        .replace("<!-- MODEL -->", &escape_html(model_identifier))
        .replace("<!-- DT -->", &format!("{}", spec.dt_s))
}

/// The command that regenerates [`VARIABLES_MD_FILE`] (a test fails when the
/// committed file is stale and names it).
pub const VARIABLES_MD_COMMAND: &str = "cargo run --release -p controller-fmu --bin fmu-package -- --variables-md > controller-fmu/docs/variables.md";

/// The committed Markdown reference of the default FMU's variables, relative to the
/// workspace root: [`variables_markdown`] of `ball-and-beam` with the default model
/// identifier.
pub const VARIABLES_MD_FILE: &str = "controller-fmu/docs/variables.md";

/// Escapes text for a cell of a Markdown table: pipes, brackets (which rustdoc would
/// read as links) and backslashes; line breaks become spaces.
fn markdown_cell(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '\\' | '|' | '[' | ']' => {
                out.push('\\');
                out.push(c);
            }
            '\n' | '\r' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// The variables of the FMU for `fmu` as a Markdown document: what the variables are
/// and one table row per variable of its [`VariableTable`](super::VariableTable), the
/// table that `modelDescription.xml` is written from (name, value reference, type,
/// causality, variability, start value, description).
///
/// `fmu-package --variables-md` prints it; for the default FMU it is committed as
/// [`VARIABLES_MD_FILE`].
#[must_use]
pub fn variables_markdown(fmu: &FmuSpec, model_identifier: &str) -> String {
    let table = fmu.table();
    let spec = fmu.spec();
    let dims = table.dims();
    let mut md = String::new();
    let _ = writeln!(md, "# Variables of the {model_identifier} FMU\n");
    let _ = writeln!(
        md,
        "<!-- Generated from the FMU's variable table: do not edit. Regenerate with\n     \
         {VARIABLES_MD_COMMAND}\n     (controller-fmu/tests/fmi_variables_doc.rs fails when this file is stale.) -->\n"
    );
    let _ = writeln!(
        md,
        "The variables of the FMI 2.0 co-simulation FMU made for the problem `{}` \
         ({dims}, sample period {} s), exactly as its `modelDescription.xml` declares them. \
         An FMU made for another spec (`fmu-package --problem SPEC`) has the same \
         parameters, `r`, `mode`, `horizon` and `beta`, and one `y[i]` per measured output \
         (row of `C`), one `u[j]` per input and one `x_hat[i]` per state of its spec; \
         `fmu-package --problem SPEC --variables-md` prints its table, and the FMU's \
         `documentation/index.html` holds it too. Descriptions end with the spec's \
         `state_names`, `input_names` and `output_names` where it gives them.\n",
        spec.name, spec.dt_s
    );
    md.push_str(
        "* **Parameters** (causality `parameter`, variability `fixed`) are set after \
         `fmi2Instantiate` and before `fmi2ExitInitializationMode`; later writes are \
         refused with `fmi2Error`. Each value is checked when set (a refused one changes \
         nothing), and all of them together at `fmi2ExitInitializationMode`, which fails \
         with a logged message when they do not make a controller (a `problem` of other \
         dimensions, for instance).\n\
         * **Inputs** are set before every `fmi2DoStep`: the measured outputs `y[i]` of the \
         plant at the step's start time and the set-point `r` of the first state. They must \
         be finite.\n\
         * **Outputs** change only at communication points: after `fmi2DoStep(t, h)` they \
         hold the controller's decision for `t + h` (`u` is applied over `[t + h, t + 2h)`). \
         Before the first step they are their start values.\n\
         * The **value reference** of a variable is its position in the table (0-based). \
         The parameters keep theirs for every spec; the others follow the spec's \
         dimensions, so look them up by name.\n\
         * A start value is `initial=\"exact\"` for parameters and outputs; inputs have a \
         start value and no `initial` attribute, as FMI 2.0 requires.\n\n",
    );
    md.push_str(
        "| name | value reference | type | causality | variability | start | description |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for v in table.variables() {
        let start = match v.start {
            super::variables::Start::String(s) => format!("`{s:?}`"),
            other => format!("`{}`", other.to_xml_value()),
        };
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {} | {} | {start} | {} |",
            v.name,
            v.value_reference,
            v.ty.as_str(),
            v.causality.as_str(),
            v.variability.as_str(),
            markdown_cell(&v.description)
        );
    }
    md
}

/// Checks that `binary` names every one of the 44 `fmi2*` functions in its symbol
/// table (a cheap guard against packaging the wrong file).
///
/// # Errors
///
/// [`PackageError::MissingSymbol`] with the first function not found.
pub fn check_exports(binary: &[u8]) -> Result<(), PackageError> {
    for call in Call::ALL {
        let mut name = call.name().as_bytes().to_vec();
        // In .dynstr every name is NUL-terminated; this also tells `fmi2GetReal` from
        // `fmi2GetRealStatus`.
        name.push(0);
        if !binary.windows(name.len()).any(|w| w == name.as_slice()) {
            return Err(PackageError::MissingSymbol(call.name()));
        }
    }
    Ok(())
}

/// Writes the FMU for `fmu` with `binary` (the cdylib) named `model_identifier` into
/// `out`.
///
/// # Errors
///
/// [`PackageError`] when the binary lacks an export, the identifier is not a C
/// identifier or writing fails.
pub fn write_fmu<W: Write + Seek>(
    binary: &[u8],
    fmu: &FmuSpec,
    model_identifier: &str,
    out: W,
) -> Result<W, PackageError> {
    write_archive(
        &Archive {
            binary,
            model_identifier,
            model_description: &model_description_as(fmu, model_identifier),
            resource: (RESOURCE_SPEC_FILE, fmu.bytes()),
            documentation: &documentation_html(fmu, model_identifier),
            binary_stored: false,
        },
        out,
    )
}

/// Writes the plant FMU for `fmu` (`fmu-package --plant`) with `binary`, the same
/// cdylib as the controller's, named `model_identifier` into `out`:
/// `resources/plant.json` instead of `problem.json` makes its instances plants.
///
/// # Errors
///
/// As [`write_fmu`].
pub fn write_plant_fmu<W: Write + Seek>(
    binary: &[u8],
    fmu: &PlantFmuSpec,
    model_identifier: &str,
    out: W,
) -> Result<W, PackageError> {
    write_archive(
        &Archive {
            binary,
            model_identifier,
            model_description: &fmu.model_description(model_identifier),
            resource: (RESOURCE_PLANT_FILE, fmu.bytes()),
            documentation: &plant_documentation_html(fmu, model_identifier),
            // Stored, not deflated: a master that unpacks the plant for every scenario
            // (the harness) copies 6 MB instead of inflating them (about 30 ms).
            binary_stored: true,
        },
        out,
    )
}

/// `documentation/index.html` of a plant FMU: what a step does, its variables and
/// the spec.
#[must_use]
pub fn plant_documentation_html(fmu: &PlantFmuSpec, model_identifier: &str) -> String {
    let spec = fmu.spec();
    let mut html = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head><meta charset=\"utf-8\"><title>{id}: plant FMU</title></head>\n<body>\n\
         <h1>{id}: the true plant of <code>{name}</code></h1>\n\
         <p>An FMI 2.0 Co-Simulation FMU made by <code>fmu-package --plant</code> (controller-fmu \
         {VERSION}), GUID <code>{guid}</code>. <code>fmi2DoStep(t, h)</code> advances the plant \
         over one sample, <code>h</code> = dt = {dt} s, with the inputs <code>u</code> held \
         as set (neither saturated nor disturbed); afterwards <code>x</code> is the state at \
         <code>t + h</code> and <code>y = C x</code>. The parameters <code>x0</code> are the \
         initial state. Coupled with the assisted controller FMU of the same spec: feed its \
         <code>u</code> to this FMU's <code>u</code>, and this FMU's <code>y</code> to its \
         <code>y</code>; the controller's <code>u</code> after its step at <code>t</code> \
         applies over <code>[t + h, t + 2h)</code>.</p>\n<table>\n\
         <tr><th>name</th><th>value reference</th><th>description</th></tr>\n",
        id = escape_html(model_identifier),
        name = escape_html(&spec.name),
        guid = escape_html(fmu.guid()),
        dt = spec.dt_s,
    );
    for (vr, v) in fmu.variables().iter().enumerate() {
        let _ = writeln!(
            html,
            "<tr><td><code>{}</code></td><td>{vr}</td><td>{}</td></tr>",
            escape_html(&v.name),
            escape_html(&v.description)
        );
    }
    let _ = writeln!(
        html,
        "</table>\n<p>The spec, <code>resources/{RESOURCE_PLANT_FILE}</code>:</p>\n<pre>{}</pre>\n</body>\n</html>",
        escape_html(&String::from_utf8_lossy(fmu.bytes()))
    );
    html
}

/// The parts of an FMU archive.
struct Archive<'a> {
    binary: &'a [u8],
    model_identifier: &'a str,
    model_description: &'a str,
    /// The file in `resources/` and its bytes.
    resource: (&'a str, &'a [u8]),
    documentation: &'a str,
    /// The binary without compression.
    binary_stored: bool,
}

fn write_archive<W: Write + Seek>(a: &Archive<'_>, out: W) -> Result<W, PackageError> {
    check_model_identifier(a.model_identifier)?;
    check_exports(a.binary)?;
    let options = SimpleFileOptions::default()
        .compression_method(CompressionMethod::Deflated)
        .last_modified_time(DateTime::DEFAULT);
    let mut zip = ZipWriter::new(out);
    zip.start_file("modelDescription.xml", options.unix_permissions(0o644))?;
    zip.write_all(a.model_description.as_bytes())?;
    zip.add_directory("binaries/", options.unix_permissions(0o755))?;
    zip.add_directory("binaries/linux64/", options.unix_permissions(0o755))?;
    let binary_options = if a.binary_stored {
        options.compression_method(CompressionMethod::Stored)
    } else {
        options
    };
    zip.start_file(
        binary_path(a.model_identifier),
        binary_options.unix_permissions(0o755),
    )?;
    zip.write_all(a.binary)?;
    zip.add_directory("resources/", options.unix_permissions(0o755))?;
    zip.start_file(
        format!("resources/{}", a.resource.0),
        options.unix_permissions(0o644),
    )?;
    zip.write_all(a.resource.1)?;
    zip.add_directory("documentation/", options.unix_permissions(0o755))?;
    zip.start_file("documentation/index.html", options.unix_permissions(0o644))?;
    zip.write_all(a.documentation.as_bytes())?;
    zip.start_file(
        format!("documentation/{}.h", a.model_identifier),
        options.unix_permissions(0o644),
    )?;
    zip.write_all(header_for(a.model_identifier).as_bytes())?;
    Ok(zip.finish()?)
}

/// The C header of an FMU named `model_identifier`, `documentation/<ID>.h`: [`HEADER`]
/// (its file is [`super::HEADER_FILE`]) with the identifier in its comment, which names the FMU
/// and its library; the prototypes are the same for every identifier (the plain `fmi2*`
/// names).
#[must_use]
pub fn header_for(model_identifier: &str) -> String {
    HEADER.replace(MODEL_IDENTIFIER, model_identifier)
}

/// File name of the FMU with the default identifier, `AssistedController.fmu`.
#[must_use]
pub fn fmu_file_name() -> String {
    format!("{MODEL_IDENTIFIER}.fmu")
}

#[cfg(test)]
mod tests {
    use std::io::{Cursor, Read};

    use super::*;

    fn fake_binary() -> Vec<u8> {
        let mut b = b"\x7fELF....".to_vec();
        for call in Call::ALL {
            b.extend_from_slice(call.name().as_bytes());
            b.push(0);
        }
        b
    }

    fn ball_and_beam() -> FmuSpec {
        FmuSpec::catalog("ball-and-beam").unwrap()
    }

    fn read(zip: &mut zip::ZipArchive<Cursor<Vec<u8>>>, name: &str) -> Vec<u8> {
        let mut out = Vec::new();
        zip.by_name(name).unwrap().read_to_end(&mut out).unwrap();
        out
    }

    #[test]
    fn archive_has_the_fmi_layout() {
        let binary = fake_binary();
        let fmu = ball_and_beam();
        let out = write_fmu(&binary, &fmu, "MyPlant", Cursor::new(Vec::new())).unwrap();
        let mut zip = zip::ZipArchive::new(Cursor::new(out.into_inner())).unwrap();
        let names: Vec<String> = zip.file_names().map(str::to_owned).collect();
        for want in [
            "modelDescription.xml",
            "binaries/linux64/MyPlant.so",
            "resources/problem.json",
            "documentation/index.html",
            "documentation/MyPlant.h",
        ] {
            assert!(
                names.iter().any(|n| n == want),
                "{want} missing in {names:?}"
            );
        }
        assert!(names.iter().all(|n| !n.contains('\\')));
        assert_eq!(read(&mut zip, "binaries/linux64/MyPlant.so"), binary);
        assert_eq!(read(&mut zip, "resources/problem.json"), fmu.bytes());
        assert!(
            names.iter().all(|n| !n.contains("AssistedController")),
            "{names:?}"
        );
        let header = String::from_utf8(read(&mut zip, "documentation/MyPlant.h")).unwrap();
        assert_eq!(header, header_for("MyPlant"));
        assert!(
            header.contains("binaries/linux64/MyPlant.so")
                && !header.contains("AssistedController"),
            "{header}"
        );
        assert_eq!(header_for(MODEL_IDENTIFIER), HEADER);
        let xml = String::from_utf8(read(&mut zip, "modelDescription.xml")).unwrap();
        assert_eq!(xml, model_description_as(&fmu, "MyPlant"));
    }

    #[test]
    fn archives_are_reproducible() {
        let binary = fake_binary();
        let fmu = ball_and_beam();
        let write = || {
            write_fmu(&binary, &fmu, MODEL_IDENTIFIER, Cursor::new(Vec::new()))
                .unwrap()
                .into_inner()
        };
        assert_eq!(write(), write());
    }

    #[test]
    fn a_binary_without_the_exports_or_a_bad_identifier_is_refused() {
        let mut binary = fake_binary();
        let fmu = ball_and_beam();
        for bad in ["", "1abc", "my-plant", "a b", "Ü"] {
            assert!(matches!(
                write_fmu(&binary, &fmu, bad, Cursor::new(Vec::new())),
                Err(PackageError::ModelIdentifier(_))
            ));
        }
        let cut = binary.len() - "fmi2GetStringStatus".len() - 1;
        binary.truncate(cut);
        assert!(matches!(
            write_fmu(&binary, &fmu, MODEL_IDENTIFIER, Cursor::new(Vec::new())),
            Err(PackageError::MissingSymbol("fmi2GetStringStatus"))
        ));
    }

    #[test]
    fn documentation_lists_every_variable_and_the_spec() {
        let fmu = ball_and_beam();
        let html = documentation_html(&fmu, "MyPlant");
        for v in fmu.table().variables() {
            assert!(
                html.contains(&format!("<code>{}</code>", v.name)),
                "{}",
                v.name
            );
        }
        assert!(html.contains(fmu.guid()));
        assert!(html.contains("beam angle rad"));
        assert!(html.contains("<h1>MyPlant</h1>"));
        assert!(!html.contains("<!--"), "a placeholder is left");
    }
}
