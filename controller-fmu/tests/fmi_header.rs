//! The committed C header (`include/AssistedController.h`) is exactly what cbindgen
//! generates from `src/fmi/abi.rs` with `cbindgen.toml`, declares the 44 functions and
//! defines no FMI type of its own (so it compiles together with `fmi2Functions.h`; the
//! Python tests compile it with gcc against fmpy's copy of the official headers).
//!
//! After changing the ABI, regenerate it with
//! `UPDATE_HEADER=1 cargo test -p controller-fmu --test fmi_header`.

use std::path::PathBuf;

use controller_fmu::fmi::{Call, HEADER};

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn generate() -> String {
    let dir = crate_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml"))
        .unwrap_or_else(|e| panic!("cbindgen.toml: {e}"));
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/fmi/abi.rs"))
        .generate()
        .unwrap_or_else(|e| panic!("cbindgen: {e}"));
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).expect("cbindgen writes UTF-8")
}

#[test]
fn committed_header_is_current() {
    let fresh = generate();
    let path = crate_dir().join("include/AssistedController.h");
    if std::env::var_os("UPDATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).unwrap();
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap();
    assert!(
        committed == fresh,
        "{} is stale: regenerate it with `UPDATE_HEADER=1 cargo test -p controller-fmu --test fmi_header`",
        path.display()
    );
    // The copy compiled into the packager is the committed file.
    assert_eq!(HEADER, committed);
}

#[test]
fn header_declares_exactly_the_44_functions() {
    let header = generate();
    for call in Call::ALL {
        let name = call.name();
        let declared = header
            .lines()
            .filter(|l| !l.starts_with([' ', '/']))
            .filter(|l| l.contains(&format!(" {name}(")) || l.contains(&format!("*{name}(")))
            .count();
        assert_eq!(declared, 1, "{name} declared {declared} times");
    }
    // A prototype starts at column 0 with its return type; its arguments follow.
    let prototypes = header
        .lines()
        .filter(|l| {
            !l.starts_with([' ', '/', '#', '}', '*']) && l.contains("fmi2") && l.contains('(')
        })
        .count();
    assert_eq!(prototypes, 44, "{header}");
}

#[test]
fn header_defines_no_fmi_type_and_includes_the_official_one() {
    let header = generate();
    assert!(header.contains("#include \"fmi2Functions.h\""), "{header}");
    for bad in ["typedef", "struct fmi2", "enum"] {
        let hit = header
            .lines()
            .find(|l| !l.starts_with([' ', '/']) && l.contains(bad));
        assert!(hit.is_none(), "the header must not define types: {hit:?}");
    }
    // Prototypes use the FMI type names, never Rust's underlying C types.
    assert!(header.contains("fmi2Status fmi2DoStep("), "{header}");
    assert!(
        header.contains("fmi2Component fmi2Instantiate("),
        "{header}"
    );
    assert!(!header.contains("uintptr_t"), "size_t expected: {header}");
}
