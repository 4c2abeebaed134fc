//! The FMU archive: `modelDescription.xml`, the binary, the header and documentation,
//! written by the `fmu-package` bin.
//!
//! ```text
//! AssistedController.fmu
//! ├── modelDescription.xml
//! ├── binaries/linux64/AssistedController.so
//! └── documentation/
//!     ├── index.html              (usage, semantics, the variable table)
//!     └── AssistedController.h    (the cbindgen header of the 44 functions)
//! ```
//!
//! The archive is reproducible: entries in a fixed order, all dated 1980-01-01.

use std::fmt::Write as _;
use std::io::{Seek, Write};

use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

use super::calls::Call;
use super::variables::VariableTable;
use super::{HEADER, HEADER_FILE, MODEL_IDENTIFIER, VERSION, model_description};

/// Path of the binary inside the FMU.
pub const BINARY_PATH: &str = "binaries/linux64/AssistedController.so";

/// The hand-written part of `documentation/index.html`; `<!-- VARIABLES -->` is
/// replaced by the table and `<!-- GUID -->` by the GUID.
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
}

fn escape_html(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `documentation/index.html`: the hand-written text with the variable table of
/// `table` and its GUID filled in.
#[must_use]
pub fn documentation_html(table: &VariableTable) -> String {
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
    DOC_TEMPLATE
        .replace("<!-- VARIABLES -->", &rows)
        .replace("<!-- GUID -->", &escape_html(&super::guid(table)))
        .replace("<!-- VERSION -->", VERSION)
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

/// Writes the FMU with `binary` (the cdylib) into `out`.
///
/// # Errors
///
/// [`PackageError`] when the binary lacks an export or writing fails.
pub fn write_fmu<W: Write + Seek>(binary: &[u8], out: W) -> Result<W, PackageError> {
    check_exports(binary)?;
    let table = VariableTable::fmu();
    let options = SimpleFileOptions::default()
        .compression_method(CompressionMethod::Deflated)
        .last_modified_time(DateTime::DEFAULT);
    let mut zip = ZipWriter::new(out);
    zip.start_file("modelDescription.xml", options.unix_permissions(0o644))?;
    zip.write_all(model_description(&table).as_bytes())?;
    zip.add_directory("binaries/", options.unix_permissions(0o755))?;
    zip.add_directory("binaries/linux64/", options.unix_permissions(0o755))?;
    zip.start_file(BINARY_PATH, options.unix_permissions(0o755))?;
    zip.write_all(binary)?;
    zip.add_directory("documentation/", options.unix_permissions(0o755))?;
    zip.start_file("documentation/index.html", options.unix_permissions(0o644))?;
    zip.write_all(documentation_html(&table).as_bytes())?;
    zip.start_file(
        format!("documentation/{HEADER_FILE}"),
        options.unix_permissions(0o644),
    )?;
    zip.write_all(HEADER.as_bytes())?;
    Ok(zip.finish()?)
}

/// File name of the FMU, `AssistedController.fmu`.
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

    #[test]
    fn archive_has_the_fmi_layout() {
        let binary = fake_binary();
        let out = write_fmu(&binary, Cursor::new(Vec::new())).unwrap();
        let mut zip = zip::ZipArchive::new(Cursor::new(out.into_inner())).unwrap();
        let names: Vec<String> = zip.file_names().map(str::to_owned).collect();
        for want in [
            "modelDescription.xml",
            BINARY_PATH,
            "documentation/index.html",
            "documentation/AssistedController.h",
        ] {
            assert!(
                names.iter().any(|n| n == want),
                "{want} missing in {names:?}"
            );
        }
        assert!(names.iter().all(|n| !n.contains('\\')));
        let mut so = Vec::new();
        zip.by_name(BINARY_PATH)
            .unwrap()
            .read_to_end(&mut so)
            .unwrap();
        assert_eq!(so, binary);
        let mut xml = String::new();
        zip.by_name("modelDescription.xml")
            .unwrap()
            .read_to_string(&mut xml)
            .unwrap();
        assert_eq!(xml, model_description(&VariableTable::fmu()));
    }

    #[test]
    fn archives_are_reproducible() {
        let binary = fake_binary();
        let a = write_fmu(&binary, Cursor::new(Vec::new()))
            .unwrap()
            .into_inner();
        let b = write_fmu(&binary, Cursor::new(Vec::new()))
            .unwrap()
            .into_inner();
        assert_eq!(a, b);
    }

    #[test]
    fn a_binary_without_the_exports_is_refused() {
        let mut binary = fake_binary();
        let cut = binary.len() - "fmi2GetStringStatus".len() - 1;
        binary.truncate(cut);
        assert!(matches!(
            write_fmu(&binary, Cursor::new(Vec::new())),
            Err(PackageError::MissingSymbol("fmi2GetStringStatus"))
        ));
    }

    #[test]
    fn documentation_lists_every_variable() {
        let table = VariableTable::fmu();
        let html = documentation_html(&table);
        for v in table.variables() {
            assert!(
                html.contains(&format!("<code>{}</code>", v.name)),
                "{}",
                v.name
            );
        }
        assert!(html.contains(&super::super::guid(&table)));
        assert!(!html.contains("<!-- VARIABLES -->"));
    }
}
