//! `harness run`, `sweep` and `scenarios` end to end, and their one-line errors.

mod common;

use std::path::PathBuf;
use std::process::Output;

use common::{harness, harness_ok};

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("harness-cmd-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn assert_one_line_error(out: &Output, code: i32, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    assert!(
        err.starts_with("error:") && err.contains(needle),
        "{needle:?} not in {err:?}"
    );
}

#[test]
fn run_writes_the_trajectory_table_summary_and_plot() {
    let dir = tempdir("run");
    let out = harness_ok(&["run", "lqr-limited", "--out", dir.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with("scenario,closed_loop_pct,"), "{stdout}");
    assert!(stdout.contains("\nlqr-limited,0.00,"), "{stdout}");
    for f in [
        "lqr-limited.csv",
        "table1.csv",
        "summary.json",
        "lqr-limited.svg",
        "lqr-limited.png",
        "invocations/lqr-limited.csv",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["scenario"], "lqr-limited");
    assert_eq!(summary["metrics"]["samples"], 241);
}

/// The one-line summary on stderr says when x1 left its bound, as summary.json does.
#[test]
fn run_summary_line_says_when_a_bound_was_left() {
    let dir = tempdir("bound");
    let d = dir.to_str().unwrap();
    let summary_line = |out: &Output| {
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        err.lines()
            .find(|l| l.contains(": max |x1| "))
            .unwrap_or_else(|| panic!("no summary line in {err}"))
            .to_owned()
    };
    let metrics = || {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        s["metrics"].clone()
    };

    // The LQR with full set-point steps leaves the beam's +-0.55 m.
    let line = summary_line(&harness_ok(&["run", "lqr-full", "--out", d]));
    let m = metrics();
    assert_eq!(m["leaves_x1_bounds"], true);
    let max = m["max_abs_x1"].as_f64().unwrap();
    assert!(
        line.starts_with(&format!(
            "harness: lqr-full: max |x1| {max:.4} (beyond its bound 0.55), outside the state bounds for "
        )),
        "{line}"
    );
    assert!(
        line.contains(&format!(
            " s (by up to {:.4}), IAE ",
            m["max_violation"].as_f64().unwrap()
        )),
        "{line}"
    );
    assert!(line.ends_with(&format!("; wrote {d}")), "{line}");

    // The limited one stays within it, and the line says nothing of bounds.
    let line = summary_line(&harness_ok(&["run", "lqr-limited", "--out", d]));
    assert_eq!(metrics()["leaves_x1_bounds"], false);
    assert!(
        !line.contains("beyond") && !line.contains("outside"),
        "{line}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_takes_a_scenario_file_relative_to_itself() {
    let dir = tempdir("file");
    std::fs::write(
        dir.join("tiny.json"),
        r#"{"name":"tiny","dt":0.1,"A":[[1.0]],"B":[[0.1]],"Q":[[1]],"R":[[1]],"x_min":[-1],"x_max":[1],"u_min":[-1],"u_max":[1]}"#,
    )
    .unwrap();
    std::fs::write(
        dir.join("mine.toml"),
        "name = \"mine\"\nproblem = \"tiny.json\"\nduration_s = 1.0\n[plant]\nx0 = [0.5]\n[controller]\nhorizons = \"3,5\"\n[cloud]\nlatency = { kind = \"fixed\", ms = 20.0 }\n",
    )
    .unwrap();
    let out_dir = dir.join("out");
    harness_ok(&[
        "run",
        dir.join("mine.toml").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let csv = std::fs::read_to_string(out_dir.join("mine.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("t,r,x1,u,mode,horizon,beta"));
    assert_eq!(csv.lines().count(), 12);
}

#[test]
fn sweep_writes_its_files() {
    let dir = tempdir("sweep");
    harness_ok(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        "2",
        "--param",
        "controller.setpoint_limit=0.2,0.4",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let summary = std::fs::read_to_string(dir.join("sweep_summary.csv")).unwrap();
    assert_eq!(summary.lines().count(), 3, "{summary}");
    assert!(
        summary
            .lines()
            .nth(1)
            .unwrap()
            .starts_with("controller.setpoint_limit,0.2,2,")
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("sweep.csv"))
            .unwrap()
            .lines()
            .count(),
        5
    );
    assert!(dir.join("sweep.png").is_file() && dir.join("sweep.svg").is_file());
}

#[test]
fn a_sweep_over_seeds_plots_the_distribution_of_each_metric_and_prints_a_line_per_tenth() {
    let dir = tempdir("sweep-seeds");
    let out = harness_ok(&[
        "sweep",
        "lqr-limited",
        "--seeds",
        "40",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // stderr is a pipe here, not a terminal: a progress line per tenth of the runs (and
    // the first), then the summary line; not one per seed.
    let progress: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("harness: sweep "))
        .collect();
    assert_eq!(progress.len(), 11, "{stderr}");
    assert!(
        progress[10].starts_with("harness: sweep 40/40 (100%): seed "),
        "{stderr}"
    );
    assert_eq!(stderr.lines().count(), 12, "{stderr}");
    // One histogram per metric, with the mean and its 95% interval marked; no line
    // against the seed number.
    let svg = std::fs::read_to_string(dir.join("sweep.svg")).unwrap();
    for metric in harness::sweep::SWEEP_METRICS {
        assert!(
            svg.contains(&format!("{metric}: lqr-limited, 40 seeds, mean ")),
            "no histogram of {metric}"
        );
    }
    assert_eq!(svg.matches("95% interval of the mean").count(), 6);
    assert_eq!(svg.matches("seeds per bin").count(), 6);
    assert!(
        !svg.contains("against seed"),
        "a line against the seed number"
    );
    // The bars: filled rectangles in the bars' blue (31, 119, 180), at least one per
    // panel, besides the legends' 14 px swatches.
    let bars = svg
        .lines()
        .filter(|l| {
            l.starts_with("<rect") && l.contains("fill=\"#1F77B4\"") && !l.contains("width=\"14\"")
        })
        .count();
    assert!(bars >= 6, "{bars} bars");
}

#[test]
fn sweep_over_the_share_of_wrong_answers_keeps_the_ball_on_the_beam() {
    let dir = tempdir("sweep-wrong");
    harness_ok(&[
        "sweep",
        "assisted-shortest",
        "--seeds",
        "2",
        "--param",
        "cloud.wrong_answers.bound=0,0.5",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let runs = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    let mut lines = runs.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} in {header:?}"))
    };
    let (value, max_x1, pct) = (col("value"), col("max_abs_x1"), col("closed_loop_pct"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4, "{runs}");
    for row in &rows {
        let x1: f64 = row[max_x1].parse().unwrap();
        assert!(x1 <= 0.55 + 1e-9, "{runs}");
    }
    // Half the answers pushing to the bound: still mostly assisted (the other horizons'
    // honest answers are certified), a little less than with none.
    let share = |v: &str| -> f64 {
        let xs: Vec<f64> = rows
            .iter()
            .filter(|r| r[value] == v)
            .map(|r| r[pct].parse().unwrap())
            .collect();
        xs.iter().sum::<f64>() / xs.len() as f64
    };
    assert!(share("0.5") > 50.0 && share("0.5") <= share("0"), "{runs}");
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let dir = tempdir("bad");
    let d = dir.to_str().unwrap();
    assert_one_line_error(
        &harness(&["run", "no-such-scenario", "--out", d]),
        2,
        "unknown scenario \"no-such-scenario\"",
    );
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"bad\"\nproblem = \"ball-and-beam\"\nduration_s = 1.0\n[controller]\nhorizons = \"0-3\"\n").unwrap();
    assert_one_line_error(
        &harness(&["run", bad.to_str().unwrap(), "--out", d]),
        2,
        "controller.horizons",
    );
    let unknown_problem = dir.join("p.toml");
    std::fs::write(
        &unknown_problem,
        "name = \"p\"\nproblem = \"nope\"\nduration_s = 1.0\n",
    )
    .unwrap();
    assert_one_line_error(
        &harness(&["run", unknown_problem.to_str().unwrap(), "--out", d]),
        2,
        "nope",
    );
    assert_one_line_error(
        &harness(&["sweep", unknown_problem.to_str().unwrap(), "--out", d]),
        2,
        "nope",
    );
    assert_one_line_error(
        &harness(&[
            "sweep",
            "lqr-limited",
            "--param",
            "problem=ball-and-beam,nope",
            "--out",
            d,
        ]),
        2,
        "nope",
    );
    assert_one_line_error(
        &harness(&["sweep", "lqr-limited", "--param", "bogus", "--out", d]),
        2,
        "--param",
    );
    assert_one_line_error(
        &harness(&[
            "sweep",
            "assisted-badnet-b",
            "--param",
            "cloud.request_loss=2",
            "--out",
            d,
        ]),
        2,
        "request_loss",
    );
    assert_one_line_error(
        &harness(&["sweep", "lqr-limited", "--seeds", "0", "--out", d]),
        2,
        "--seeds",
    );
    assert_one_line_error(&harness(&["scenarios", "nope"]), 2, "unknown scenario");
    assert_one_line_error(&harness(&["paper"]), 2, "--out");
    assert_one_line_error(
        &harness(&["run", "lqr-full", "--out", d, "--function-url", "not a url"]),
        2,
        "not a url",
    );
}

#[test]
fn scenarios_lists_the_builtins() {
    let out = harness_ok(&["scenarios"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for name in harness::scenario::builtin_names() {
        assert!(text.contains(name), "{name}");
    }
    // One column: every description starts where the others do, after the longest
    // name and two spaces.
    let names = harness::scenario::builtin_names();
    let width = names.iter().map(|n| n.len()).max().unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), names.len(), "{text}");
    for (line, name) in lines.iter().zip(&names) {
        assert!(line.starts_with(name), "{line:?}");
        let (head, description) = line.split_at(width + 2);
        assert_eq!(head.trim_end(), *name, "{line:?}");
        assert!(
            !description.starts_with(' ') && !description.is_empty(),
            "{line:?}"
        );
    }
    let out = harness(&["scenarios", "assisted-netdown"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("start_s = 3.2"));
}
