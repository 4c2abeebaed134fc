//! What the end-to-end tests of the harness binary share: running it.

use std::process::{Command, Output};

/// Runs the harness binary with `args` and returns its exit status and output.
pub fn harness(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(args)
        .output()
        .expect("the harness binary runs")
}

/// Runs the harness binary with `args` and asserts that it succeeds (its stderr in the
/// message if not).
pub fn harness_ok(args: &[&str]) -> Output {
    let out = harness(args);
    assert!(
        out.status.success(),
        "harness {} failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
