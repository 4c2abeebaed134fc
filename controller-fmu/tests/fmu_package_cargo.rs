//! `cargo run --release -p controller-fmu --bin fmu-package` rebuilds nothing that is
//! current: the `cargo build -p controller-fmu --lib` the packager starts gets none of
//! the variables `cargo run` sets to describe the package. With them (ring's build
//! script declares `rerun-if-env-changed` on `CARGO_MANIFEST_DIR` and `CARGO_PKG_*`,
//! and cargo compares those against its own environment) every call reran ring's build
//! script and rebuilt the TLS stack and this crate, and the next shell-started build
//! rebuilt them back. The packager is run here as `cargo run` runs it, with a stand-in
//! for cargo that records the command and environment it is given.

use std::fs;
use std::path::Path;
use std::process::Command;

/// The stand-in for cargo: writes its arguments and environment next to itself.
fn fake_cargo(dir: &Path) -> std::path::PathBuf {
    let script = dir.join("cargo");
    fs::write(
        &script,
        "#!/bin/sh\nprintf '%s\\n' \"$@\" > \"$0.args\"\nenv > \"$0.env\"\n",
    )
    .unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(&script, fs::Permissions::from_mode(0o755)).unwrap();
    }
    script
}

#[test]
fn the_inner_cargo_build_gets_none_of_the_package_variables_of_cargo_run() {
    let packager = Path::new(env!("CARGO_BIN_EXE_fmu-package"));
    let dir = std::env::temp_dir().join(format!("fmu-package-cargo-{}", std::process::id()));
    fs::create_dir_all(&dir).unwrap();
    let cargo = fake_cargo(&dir);
    let out = dir.join("AssistedController.fmu");
    // What `cargo run` sets (a manifest directory other than the shell's: none) and
    // what the user set, which the inner build must keep.
    let done = Command::new(packager)
        .arg("--out")
        .arg(&out)
        .env("CARGO", &cargo)
        .env("CARGO_MANIFEST_DIR", "/elsewhere/controller-fmu")
        .env(
            "CARGO_MANIFEST_PATH",
            "/elsewhere/controller-fmu/Cargo.toml",
        )
        .env("CARGO_PKG_NAME", "controller-fmu")
        .env("CARGO_PKG_VERSION", "0.1.0")
        .env("CARGO_PKG_VERSION_PRE", "")
        .env("CARGO_CRATE_NAME", "fmu_package")
        .env("CARGO_BIN_NAME", "fmu-package")
        .env("CARGO_PRIMARY_PACKAGE", "1")
        .env("CARGO_TERM_COLOR", "never")
        .env("CARGO_BUILD_JOBS", "2")
        .output()
        .unwrap();
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let args = fs::read_to_string(dir.join("cargo.args")).unwrap();
    let args: Vec<&str> = args.lines().collect();
    let profile = packager.parent().unwrap();
    let mut want = vec![
        "build".to_string(),
        "--manifest-path".into(),
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("Cargo.toml")
            .display()
            .to_string(),
        "-p".into(),
        "controller-fmu".into(),
        "--lib".into(),
    ];
    match profile.file_name().unwrap().to_str().unwrap() {
        "debug" => {}
        "release" => want.push("--release".into()),
        other => want.extend(["--profile".into(), other.to_string()]),
    }
    assert_eq!(args, want);
    let env = fs::read_to_string(dir.join("cargo.env")).unwrap();
    let names: Vec<&str> = env
        .lines()
        .filter_map(|line| line.split_once('=').map(|(name, _)| name))
        .collect();
    for gone in [
        "CARGO_MANIFEST_DIR",
        "CARGO_MANIFEST_PATH",
        "CARGO_PKG_NAME",
        "CARGO_PKG_VERSION",
        "CARGO_PKG_VERSION_PRE",
        "CARGO_CRATE_NAME",
        "CARGO_BIN_NAME",
        "CARGO_PRIMARY_PACKAGE",
    ] {
        assert!(!names.contains(&gone), "{gone} reached the inner cargo");
    }
    let target_dir = format!("CARGO_TARGET_DIR={}", profile.parent().unwrap().display());
    for kept in [
        "CARGO_TERM_COLOR=never",
        "CARGO_BUILD_JOBS=2",
        target_dir.as_str(),
    ] {
        assert!(env.lines().any(|line| line == kept), "{kept} is missing");
    }
    // It packaged the library next to it, as after a real no-op build.
    assert!(out.is_file());
    fs::remove_dir_all(&dir).unwrap();
}
