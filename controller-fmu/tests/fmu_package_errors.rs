//! `fmu-package` on bad input: one line on stderr and exit code 2, never an abort, and
//! no FMU written. A spec may come from anyone; its expressions are bounded
//! (`plant_model::expr`, "Limits").

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use plant_model::expr::MAX_DEPTH;

fn dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fmu-package-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn package(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fmu-package"))
        .args(args)
        .arg("--no-build")
        .env_remove("CARGO")
        .output()
        .unwrap()
}

/// The nonlinear ball and beam with `f[0]` replaced, written as JSON.
fn spec_with_f0(dir: &Path, text: &str) -> PathBuf {
    let mut raw = plant_model::catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.dynamics.as_mut().unwrap().f[0] = text.into();
    let path = dir.join("deep.json");
    std::fs::write(&path, serde_json::to_string(&raw).unwrap()).unwrap();
    path
}

fn assert_one_line_exit_2(out: &Output, words: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.starts_with("error: "), "{err}");
    for w in words {
        assert!(err.contains(w), "{w:?} not in {err}");
    }
}

#[test]
fn a_spec_nested_past_the_limit_is_exit_2_and_writes_nothing() {
    let dir = dir("deep");
    let spec = spec_with_f0(
        &dir,
        &format!("{}v{}", "(".repeat(10_000), ")".repeat(10_000)),
    );
    let fmu = dir.join("Deep.fmu");
    for extra in [&[][..], &["--variables-md"][..]] {
        let mut args = vec![
            "--problem",
            spec.to_str().unwrap(),
            "--out",
            fmu.to_str().unwrap(),
        ];
        args.extend(extra);
        let out = package(&args);
        assert_one_line_exit_2(
            &out,
            &[
                "deep.json",
                "dynamics.f[0]",
                &format!("nested more than {MAX_DEPTH} levels deep"),
            ],
        );
        assert!(out.stdout.is_empty());
        assert!(!fmu.exists());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unknown_problems_and_bad_identifiers_are_exit_2() {
    let out = package(&["--problem", "no-such-problem"]);
    assert_one_line_exit_2(&out, &["--problem", "no-such-problem"]);
    let out = package(&["--model-identifier", "not an identifier"]);
    assert_one_line_exit_2(&out, &["not an identifier"]);
    let out = package(&["--no-such-flag"]);
    assert_eq!(out.status.code(), Some(2));
}
