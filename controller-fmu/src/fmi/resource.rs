//! The spec an FMU is made for: packaged as `resources/problem.json`, read back by
//! `fmi2Instantiate` through its `fmuResourceLocation`, and the source of the FMU's
//! variable table and GUID.
//!
//! ```
//! use controller_fmu::fmi::FmuSpec;
//! use plant_model::catalog;
//!
//! let fmu = FmuSpec::new(&catalog::get("paper-example").unwrap());
//! assert_eq!(fmu.table().dims().states, 2);
//! assert_eq!(fmu.table().vr("x_hat[3]"), None);
//! // What the packager writes is what an instance reads back.
//! let again = FmuSpec::from_bytes(fmu.bytes().to_vec()).unwrap();
//! assert_eq!(again.guid(), fmu.guid());
//! ```

use std::path::{Path, PathBuf};
use std::sync::Arc;

use percent_encoding::{AsciiSet, CONTROLS, percent_decode_str, utf8_percent_encode};
use plant_model::{ProblemSpec, catalog};
use sha2::{Digest, Sha256};

use super::VERSION;
use super::variables::VariableTable;

/// The file name of the spec inside the FMU's `resources/` folder.
pub const RESOURCE_SPEC_FILE: &str = "problem.json";

/// The spec of one FMU with its variable table and GUID.
#[derive(Debug, Clone)]
pub struct FmuSpec {
    spec: Arc<ProblemSpec>,
    bytes: Vec<u8>,
    table: VariableTable,
    guid: String,
}

impl FmuSpec {
    /// The FMU for `spec`; its resource file is the spec as JSON (discrete form).
    #[must_use]
    pub fn new(spec: &ProblemSpec) -> FmuSpec {
        FmuSpec::made(SpecFile::of(spec))
    }

    /// The FMU for a catalog problem.
    #[must_use]
    pub fn catalog(name: &str) -> Option<FmuSpec> {
        catalog::get(name).map(|spec| FmuSpec::new(&spec))
    }

    fn made(file: SpecFile) -> FmuSpec {
        FmuSpec {
            table: VariableTable::for_spec(&file.spec),
            guid: guid_of(&file.bytes),
            spec: file.spec,
            bytes: file.bytes,
        }
    }

    /// Reads the bytes of a resource spec file.
    ///
    /// # Errors
    ///
    /// A message naming what is wrong (not UTF-8, not a valid spec, naming the field).
    pub fn from_bytes(bytes: Vec<u8>) -> Result<FmuSpec, String> {
        SpecFile::from_bytes(bytes).map(FmuSpec::made)
    }

    /// Reads `problem.json` from the resources folder named by `fmuResourceLocation`.
    ///
    /// # Errors
    ///
    /// A message naming the location or file and what is wrong with it.
    pub fn from_resource_location(location: Option<&str>) -> Result<FmuSpec, String> {
        let Some(location) = location.filter(|l| !l.trim().is_empty()) else {
            return Err(
                "fmuResourceLocation is NULL or empty; this FMU needs its resources folder \
                 (it holds the spec the FMU is made for)"
                    .to_owned(),
            );
        };
        let dir = resource_dir(location)?;
        let file = dir.join(RESOURCE_SPEC_FILE);
        let bytes = std::fs::read(&file).map_err(|e| {
            format!(
                "cannot read the FMU's spec {} (fmuResourceLocation {location:?}): {e}",
                file.display()
            )
        })?;
        FmuSpec::from_bytes(bytes)
            .map_err(|e| format!("the FMU's spec {} is malformed: {e}", file.display()))
    }

    /// The spec.
    #[must_use]
    pub fn spec(&self) -> &Arc<ProblemSpec> {
        &self.spec
    }

    /// The resource file's bytes.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The variable table of this FMU.
    #[must_use]
    pub fn table(&self) -> &VariableTable {
        &self.table
    }

    /// The GUID: a hash of the resource spec and the crate version.
    #[must_use]
    pub fn guid(&self) -> &str {
        &self.guid
    }

    /// Writes the resources folder of this FMU (`dir/problem.json`, `dir` created) and
    /// returns its `file://` URI, the `fmuResourceLocation` of an FMU unzipped there.
    ///
    /// # Errors
    ///
    /// The I/O error; a relative `dir` is made absolute against the working directory.
    pub fn write_resources(&self, dir: &Path) -> std::io::Result<String> {
        write_resource(dir, RESOURCE_SPEC_FILE, &self.bytes)
    }
}

/// A spec as an FMU carries it in `resources/`: the spec and the bytes of its file.
#[derive(Debug, Clone)]
pub(crate) struct SpecFile {
    pub(crate) spec: Arc<ProblemSpec>,
    pub(crate) bytes: Vec<u8>,
}

impl SpecFile {
    /// The file of `spec`: its JSON (discrete form) and a newline.
    pub(crate) fn of(spec: &ProblemSpec) -> SpecFile {
        let mut text = spec.to_json();
        text.push('\n');
        SpecFile {
            spec: Arc::new(spec.clone()),
            bytes: text.into_bytes(),
        }
    }

    /// Reads the bytes of a spec file.
    pub(crate) fn from_bytes(bytes: Vec<u8>) -> Result<SpecFile, String> {
        let text = std::str::from_utf8(&bytes).map_err(|e| format!("not UTF-8 text ({e})"))?;
        let spec = ProblemSpec::from_json(text).map_err(|e| e.to_string())?;
        Ok(SpecFile {
            spec: Arc::new(spec),
            bytes,
        })
    }
}

/// Writes `dir/file` (`dir` created) and returns the `file://` URI of `dir`, the
/// `fmuResourceLocation` of an FMU unzipped there.
pub(crate) fn write_resource(dir: &Path, file: &str, bytes: &[u8]) -> std::io::Result<String> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join(file), bytes)?;
    Ok(file_uri(&std::path::absolute(dir)?))
}

/// What a path segment of a `file:` URI must not hold literally.
const URI_PATH: &AsciiSet = &CONTROLS
    .add(b' ')
    .add(b'"')
    .add(b'#')
    .add(b'%')
    .add(b'<')
    .add(b'>')
    .add(b'?')
    .add(b'[')
    .add(b']')
    .add(b'^')
    .add(b'`')
    .add(b'{')
    .add(b'|')
    .add(b'}');

/// The `file:///...` URI of an absolute path, percent-encoded.
#[must_use]
pub fn file_uri(path: &Path) -> String {
    format!(
        "file://{}",
        utf8_percent_encode(&path.to_string_lossy(), URI_PATH)
    )
}

/// `{8-4-4-4-12}` of the first 128 bits of SHA-256 over the crate version and the spec
/// file: two FMUs of different specs, or of different builds, never share one.
fn guid_of(spec_bytes: &[u8]) -> String {
    guid_for(b"controller-fmu ", spec_bytes)
}

/// As [`guid_of`], for an FMU of the kind `kind` (the plant FMU's GUID differs from the
/// controller FMU's of the same spec).
pub(crate) fn guid_for(kind: &[u8], spec_bytes: &[u8]) -> String {
    let mut hash = Sha256::new();
    hash.update(kind);
    hash.update(VERSION.as_bytes());
    hash.update(b"\0");
    hash.update(spec_bytes);
    let d = hash.finalize();
    let hex: String = d[..16].iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// The folder named by an `fmuResourceLocation`: a `file:` URI, percent-encoded, in
/// any of the forms tools pass (`file:///dir`, `file://localhost/dir`, `file:/dir`),
/// with or without a trailing slash; a plain absolute path is taken as is.
///
/// # Errors
///
/// A message for another scheme or host, bad percent-encoding, or a relative path.
pub fn resource_dir(location: &str) -> Result<PathBuf, String> {
    let bad = |why: &str| format!("fmuResourceLocation {location:?}: {why}");
    let path = if let Some(rest) = strip_prefix_ignore_case(location, "file:") {
        let path = if let Some(authority_and_path) = rest.strip_prefix("//") {
            let (host, path) = match authority_and_path.find('/') {
                Some(i) => authority_and_path.split_at(i),
                None => (authority_and_path, ""),
            };
            if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
                return Err(bad(&format!("host {host:?} is not this machine")));
            }
            path
        } else {
            rest
        };
        percent_decode_str(path)
            .decode_utf8()
            .map_err(|_| bad("the percent-encoded path is not UTF-8"))?
            .into_owned()
    } else if location.contains("://") {
        return Err(bad("only file: URIs are supported"));
    } else {
        location.to_owned()
    };
    let path = Path::new(&path);
    if !path.is_absolute() {
        return Err(bad("not an absolute file: URI or path"));
    }
    Ok(path.to_path_buf())
}

fn strip_prefix_ignore_case<'a>(s: &'a str, prefix: &str) -> Option<&'a str> {
    let head = s.get(..prefix.len())?;
    head.eq_ignore_ascii_case(prefix)
        .then(|| &s[prefix.len()..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_locations_in_every_form() {
        for uri in [
            "file:///tmp/my%20fmu/resources",
            "file:///tmp/my%20fmu/resources/",
            "file://localhost/tmp/my%20fmu/resources",
            "FILE:/tmp/my%20fmu/resources",
            "/tmp/my fmu/resources",
        ] {
            let dir = resource_dir(uri).unwrap();
            assert_eq!(
                dir.components(),
                Path::new("/tmp/my fmu/resources").components(),
                "{uri}"
            );
        }
        assert_eq!(
            resource_dir("file:///tmp/%C3%A9t%C3%A9").unwrap(),
            PathBuf::from("/tmp/été")
        );
        for path in ["/tmp/a b/%20/#x?y/é", "/plain"] {
            let uri = file_uri(Path::new(path));
            assert_eq!(resource_dir(&uri).unwrap(), PathBuf::from(path), "{uri}");
        }
        assert_eq!(file_uri(Path::new("/a b")), "file:///a%20b");
        for bad in [
            "file://server/share/resources",
            "http://x/resources",
            "file:resources",
            "relative/resources",
            "file:///tmp/%FF",
        ] {
            assert!(resource_dir(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn guids_differ_by_spec_and_are_stable() {
        let a = FmuSpec::catalog("ball-and-beam").unwrap();
        let b = FmuSpec::catalog("paper-example").unwrap();
        assert_ne!(a.guid(), b.guid());
        assert_eq!(a.guid(), FmuSpec::catalog("ball-and-beam").unwrap().guid());
        assert_eq!(a.guid().len(), 38);
        let mut other = a.bytes().to_vec();
        other.push(b' ');
        assert_ne!(FmuSpec::from_bytes(other).unwrap().guid(), a.guid());
    }

    #[test]
    fn missing_and_malformed_resources_are_messages() {
        let e = FmuSpec::from_resource_location(None).unwrap_err();
        assert!(e.contains("NULL or empty"), "{e}");
        let dir = std::env::temp_dir().join(format!("fmu-resource-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let uri = format!("file://{}", dir.display());
        let e = FmuSpec::from_resource_location(Some(&uri)).unwrap_err();
        assert!(
            e.contains("cannot read") && e.contains("problem.json"),
            "{e}"
        );
        std::fs::write(
            dir.join(RESOURCE_SPEC_FILE),
            b"{\"name\": \"x\", \"dt\": -1}",
        )
        .unwrap();
        let e = FmuSpec::from_resource_location(Some(&uri)).unwrap_err();
        assert!(e.contains("malformed"), "{e}");
        let good = FmuSpec::catalog("ball-and-beam").unwrap();
        let uri = good.write_resources(&dir).unwrap();
        let read = FmuSpec::from_resource_location(Some(&uri)).unwrap();
        assert_eq!(read.guid(), good.guid());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
