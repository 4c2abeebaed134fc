//! Every count a user gives the harness is capped (issue 27): one past a cap is exit
//! code 2 with one line naming the flag, before anything is allocated or run; at the
//! cap the count is taken; `--help` states each cap.

mod common;

use std::path::PathBuf;
use std::process::Output;

use common::{harness, harness_ok};
use harness::sweep::{MAX_PARAM_VALUES, MAX_RUNS, MAX_SEEDS};

fn out_dir(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("harness-limits-{name}-{}", std::process::id()))
}

/// Exit code `code`, one line on stderr starting with `error:` and naming `needle`.
fn assert_one_line(out: &Output, code: i32, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    assert!(
        err.starts_with("error:") && err.contains(needle),
        "{needle:?} not in {err:?}"
    );
}

fn values(n: usize) -> String {
    let v: Vec<String> = (0..n).map(|i| i.to_string()).collect();
    v.join(",")
}

#[test]
fn sweep_seeds_beyond_the_cap_are_refused() {
    let dir = out_dir("seeds");
    let d = dir.to_str().unwrap();
    let past = (MAX_SEEDS + 1).to_string();
    let out = harness(&["sweep", "lqr-limited", "--seeds", &past, "--out", d]);
    assert_one_line(&out, 2, "--seeds");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!("1..={MAX_SEEDS}")),
        "the range is not named"
    );
    // u64::MAX seeds used to be collected into a vector before anything else.
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        &u64::MAX.to_string(),
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "--seeds");
    // At the cap the seeds are taken: the error is the bad parameter's, found before
    // any run.
    let at = MAX_SEEDS.to_string();
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        &at,
        "--param",
        "no.such.field=1",
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "no.such.field");
    assert!(!dir.exists(), "nothing was written");
}

#[test]
fn a_param_with_too_many_values_is_refused() {
    let dir = out_dir("param");
    let d = dir.to_str().unwrap();
    let list = format!("cloud.latency.offset_ms={}", values(MAX_PARAM_VALUES + 1));
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        "1",
        "--param",
        &list,
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "--param");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!(
            "{} values, at most {MAX_PARAM_VALUES}",
            MAX_PARAM_VALUES + 1
        )),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A range of MAX_PARAM_VALUES + 1 values (0, 1, ..., MAX_PARAM_VALUES).
    let range = format!("cloud.latency.offset_ms=0:{MAX_PARAM_VALUES}:1");
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        "1",
        "--param",
        &range,
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "--param");
    // At the cap: taken, and the error is the unknown field's.
    let at = format!("no.such.field={}", values(MAX_PARAM_VALUES));
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        "1",
        "--param",
        &at,
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "no.such.field");
    assert!(!dir.exists(), "nothing was written");
}

#[test]
fn a_sweep_of_too_many_runs_is_refused() {
    let dir = out_dir("runs");
    let d = dir.to_str().unwrap();
    // MAX_SEEDS seeds times 11 values is one value past MAX_RUNS (10 values are at it).
    assert_eq!(MAX_SEEDS * 10, MAX_RUNS, "the test's arithmetic");
    let seeds = MAX_SEEDS.to_string();
    let past = format!("cloud.latency.offset_ms={}", values(11));
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        &seeds,
        "--param",
        &past,
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "--seeds");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!("more than {MAX_RUNS} runs")),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let at = format!("no.such.field={}", values(10));
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        &seeds,
        "--param",
        &at,
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "no.such.field");
    assert!(!dir.exists(), "nothing was written");
}

#[test]
fn seeds_that_would_pass_the_largest_seed_are_refused() {
    let dir = out_dir("first-seed");
    let d = dir.to_str().unwrap();
    let last = u64::MAX.to_string();
    let out = harness(&[
        "sweep",
        "lqr-limited",
        "--first-seed",
        &last,
        "--seeds",
        "2",
        "--out",
        d,
    ]);
    assert_one_line(&out, 2, "--first-seed");
    assert!(!dir.exists(), "nothing was written");
}

#[test]
fn probe_counts_beyond_the_cap_are_refused() {
    let dir = out_dir("probe");
    let file = dir.join("trace.csv");
    let f = file.to_str().unwrap();
    // Nothing listens on port 1: a count that passes fails on the connection instead.
    let url = "http://127.0.0.1:1";
    let out = harness(&["probe", url, "--out", f, "--count", "1000001"]);
    assert_one_line(&out, 2, "--count");
    let out = harness(&["probe", url, "--out", f, "--count", "0"]);
    assert_one_line(&out, 2, "--count");
    let out = harness(&["probe", url, "--out", f, "--count", "1000000"]);
    assert_one_line(&out, 1, "/health");
    assert!(!file.exists(), "nothing was written");
}

#[test]
fn help_states_the_caps() {
    let help = |cmd: &str| {
        let out = harness_ok(&[cmd, "--help"]);
        // Help wraps its lines: compare with single spaces.
        String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
    };
    let sweep = help("sweep");
    for needle in [
        format!("Number of seeds, 1 to {MAX_SEEDS}"),
        format!("at most {MAX_RUNS} runs"),
        format!("at most {MAX_PARAM_VALUES} values"),
    ] {
        assert!(sweep.contains(&needle), "{needle:?} not in {sweep}");
    }
    let probe = help("probe");
    assert!(probe.contains("Number of probes, 1 to 1000000"), "{probe}");
}
