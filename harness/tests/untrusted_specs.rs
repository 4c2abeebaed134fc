//! `harness design FILE` on a spec whose expression is past a limit of
//! `plant_model::expr` ("Limits"): exit code 2 and one line naming the file, the
//! expression, the column and the limit; the same expression at the limit is designed.

mod common;

use std::path::PathBuf;
use std::process::Output;

use common::{harness, harness_ok};
use plant_model::catalog;
use plant_model::expr::{MAX_DEPTH, MAX_TERMS, MAX_TEXT_BYTES};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The ball and beam with `f[0] = text`, written as a TOML file `name`.
fn spec_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("harness-untrusted-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.dynamics.as_mut().unwrap().f[0] = text.to_owned();
    let path = dir.join(name);
    std::fs::write(&path, toml::to_string(&raw).unwrap()).unwrap();
    path
}

#[test]
fn an_expression_past_a_limit_is_one_line_exit_2() {
    for (name, text, words) in [
        (
            "parentheses.toml",
            format!("{}v{}", "(".repeat(2000), ")".repeat(2000)),
            vec![
                format!("at column {}: ", MAX_DEPTH + 1),
                format!("nested more than {MAX_DEPTH} levels deep"),
            ],
        ),
        (
            "signs.toml",
            format!("{}v", "-".repeat(20_000)),
            vec![format!("more than {MAX_TERMS} terms")],
        ),
        (
            "sum.toml",
            format!("v{}", "+0".repeat(100_000)),
            vec![format!("more than the limit of {MAX_TEXT_BYTES} bytes")],
        ),
    ] {
        let path = spec_file(name, &text);
        let out = harness(&["design", path.to_str().unwrap(), "--json"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{}", &err[..err.len().min(300)]);
        assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
        assert!(out.stdout.is_empty());
        assert!(err.len() < 1000, "{} bytes: {}", err.len(), &err[..300]);
        for w in words
            .iter()
            .map(String::as_str)
            .chain(["error:", name, "dynamics.f[0]"])
        {
            assert!(err.contains(w), "{w:?} not in {err:?}");
        }
    }
}

#[test]
fn an_expression_at_the_limit_is_designed() {
    let text = format!(
        "{}v{}",
        "(".repeat(MAX_DEPTH - 1),
        ")".repeat(MAX_DEPTH - 1)
    );
    let path = spec_file("at-the-limit.toml", &text);
    let out = harness_ok(&["design", path.to_str().unwrap(), "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(!doc["terminal_set"].is_null(), "{doc}");
}
