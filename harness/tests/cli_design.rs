//! `harness design` end to end: the binary's JSON, and one-line errors with exit code 2.

mod common;

use std::process::Output;

use common::{harness, harness_ok};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A failure is exit code 2 and exactly one line on stderr, nothing on stdout.
fn assert_one_line_error(out: &Output, needles: &[&str]) {
    assert_eq!(out.status.code(), Some(2), "stderr: {}", stderr(out));
    let err = stderr(out);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in {err:?}");
    }
    assert!(out.stdout.is_empty());
}

#[test]
fn paper_example_json_has_the_documented_shape() {
    let out = harness_ok(&["design", "paper-example", "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["K", "P", "A", "B", "terminal_set"] {
        assert!(!doc[key].is_null(), "{key} missing");
    }
    let k: Vec<f64> = serde_json::from_value(doc["K"][0].clone()).unwrap();
    assert!(
        (k[0] - 1.6478).abs() < 5e-5 && (k[1] - 11.8344).abs() < 5e-5,
        "{k:?}"
    );
    let h: Vec<Vec<f64>> = serde_json::from_value(doc["terminal_set"]["H"].clone()).unwrap();
    let hv: Vec<f64> = serde_json::from_value(doc["terminal_set"]["h"].clone()).unwrap();
    assert_eq!(h.len(), 8, "the paper's terminal set has 8 facets");
    assert_eq!(hv.len(), 8);
    assert_the_paper_vertex_is_on_the_boundary(&h, &hv);
}

/// The paper's vertex (-1.0521, 0.2) is on the boundary of `{x : H x <= h}`: inside, and
/// tight on a row.
fn assert_the_paper_vertex_is_on_the_boundary(h: &[Vec<f64>], hv: &[f64]) {
    let v = [-1.0521, 0.2];
    let slack: Vec<f64> = h
        .iter()
        .zip(hv)
        .map(|(r, b)| b - r[0] * v[0] - r[1] * v[1])
        .collect();
    assert!(slack.iter().all(|s| *s > -1e-3), "{slack:?}");
    assert!(slack.iter().any(|s| s.abs() < 1e-3), "{slack:?}");
}

/// The tracking design: `x_r = M_x θ` is an equilibrium of `A`, `B` with `u_r = M_u θ`,
/// and the tracking set at `θ = 0` holds the regulator set's vertex and is tight there.
#[test]
fn the_tracking_design_gives_equilibria_and_the_set_of_every_reference() {
    let out = harness_ok(&["design", "paper-example", "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows =
        |v: &serde_json::Value| -> Vec<Vec<f64>> { serde_json::from_value(v.clone()).unwrap() };
    let t = &doc["tracking"];
    let (mx, mu, a, b) = (
        rows(&t["M_x"]),
        rows(&t["M_u"]),
        rows(&doc["A"]),
        rows(&doc["B"]),
    );
    let p = mx[0].len();
    for j in 0..p {
        for i in 0..2 {
            let ax: f64 = (0..2).map(|l| a[i][l] * mx[l][j]).sum::<f64>() + b[i][0] * mu[0][j];
            assert!(
                (ax - mx[i][j]).abs() < 1e-9,
                "column {j}: A x_r + B u_r != x_r"
            );
        }
    }
    let (h, g) = (rows(&t["H"]), rows(&t["G"]));
    let hv: Vec<f64> = serde_json::from_value(t["h"].clone()).unwrap();
    assert_eq!((h.len(), g.len()), (hv.len(), hv.len()));
    assert!(g.iter().all(|row| row.len() == p));
    assert_the_paper_vertex_is_on_the_boundary(&h, &hv);
}

#[test]
fn a_nonlinear_spec_prints_its_safe_setpoint_limit() {
    let out = harness_ok(&["design", "ball-and-beam-nonlinear", "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let limit = doc["robust"]["setpoint_limit"].as_f64().unwrap();
    let range: Vec<f64> = serde_json::from_value(doc["robust"]["setpoint_range"].clone()).unwrap();
    assert!(
        limit > 0.0 && limit < range[1] - range[0],
        "{limit} {range:?}"
    );
    assert!(range[0] < -0.45 && range[1] > 0.45, "{range:?}");
    let text = harness(&["design", "ball-and-beam-nonlinear"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains(&format!("safe set-point limit {limit:.4}")),
        "{text}"
    );
    // Linear specs have no such key.
    let linear = harness(&["design", "ball-and-beam", "--json"]);
    let linear: serde_json::Value = serde_json::from_slice(&linear.stdout).unwrap();
    assert!(linear.get("robust").is_none());
}

#[test]
fn ball_and_beam_is_discretized() {
    let out = harness_ok(&["design", "ball-and-beam", "--json"]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let a: Vec<Vec<f64>> = serde_json::from_value(doc["A"].clone()).unwrap();
    let h = 0.05;
    let g = 9.80665;
    assert!((a[0][1] - h).abs() < 1e-12);
    assert!((a[0][2] - (-(5.0 / 7.0) * g * h * h / 2.0)).abs() < 1e-12);
    assert_eq!(doc["B"].as_array().unwrap().len(), 3);
}

#[test]
fn spec_files_work_in_json_and_toml() {
    let dir = tempdir("spec-files");
    let json = dir.join("p.json");
    std::fs::write(
        &json,
        r#"{"name":"tiny","dt":0.1,"A":[[1.0]],"B":[[0.1]],"Q":[[1]],"R":[[1]],"x_min":[-1],"x_max":[1],"u_min":[-1],"u_max":[1]}"#,
    )
    .unwrap();
    harness_ok(&["design", json.to_str().unwrap(), "--json"]);
    let toml = dir.join("p.toml");
    std::fs::write(
        &toml,
        "name = \"tiny\"\ndt = 0.1\nA = [[1.0]]\nB = [[0.1]]\nQ = [[1]]\nR = [[1]]\nx_min = [-1]\nx_max = [1]\nu_min = [-1]\nu_max = [1]\n",
    )
    .unwrap();
    harness_ok(&["design", toml.to_str().unwrap(), "--json"]);
    // Text mode works too.
    let out = harness_ok(&["design", toml.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("K (u = -K x)"));
}

#[test]
fn unknown_problem_is_one_line_exit_2() {
    let out = harness(&["design", "x", "--json"]);
    assert_one_line_error(&out, &["error: unknown problem \"x\"", "ball-and-beam"]);
}

#[test]
fn bad_spec_file_names_the_field() {
    let dir = tempdir("bad-spec");
    let bad = dir.join("bad.json");
    std::fs::write(
        &bad,
        r#"{"name":"bad","dt":0.1,"A":[[1.0]],"B":[[0.1]],"Q":[[1]],"R":[[1]],"x_min":[2],"x_max":[1]}"#,
    )
    .unwrap();
    let out = harness(&["design", bad.to_str().unwrap(), "--json"]);
    assert_one_line_error(&out, &["error:", "bad.json", "x_min"]);

    let garbage = dir.join("garbage.json");
    std::fs::write(&garbage, "{ not json").unwrap();
    let out = harness(&["design", garbage.to_str().unwrap(), "--json"]);
    assert_one_line_error(&out, &["error:", "garbage.json", "cannot parse spec"]);
}

#[test]
fn usage_errors_are_one_line_exit_2() {
    assert_one_line_error(&harness(&["design"]), &["error:"]);
    assert_one_line_error(
        &harness(&["design", "paper-example", "--bogus"]),
        &["--bogus"],
    );
    assert_one_line_error(&harness(&["no-such-command"]), &["no-such-command"]);
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("harness-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
