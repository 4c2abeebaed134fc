//! The nonlinear ball and beam: `harness run nonlinear-assisted-linear-mpc` throws the
//! ball off the beam on the nonlinear plant while the same loop on the linear plant keeps
//! it on, and the nonlinear section of `harness paper` leaves every byte of the paper's
//! own outputs as it is.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use common::harness_ok;

use controller_fmu::core::Mode;
use harness::progress::Progress;
use harness::results::Outcome;
use harness::scenario::Scenario;
use harness::sim::{Prepared, Problems, RunOptions};
use serde_json::Value;

const ASSISTED: &str = "nonlinear-assisted-linear-mpc";

fn temp_dir(what: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("harness-nonlinear-{what}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn outcome(scenario: &Scenario) -> Outcome {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let options = RunOptions::in_process(&engine, 1);
    let prepared = Prepared::new(scenario, &Problems::new(engine)).unwrap();
    Outcome::run(Arc::new(prepared), &options).unwrap()
}

#[test]
fn harness_run_throws_the_ball_off_the_beam_on_the_nonlinear_plant() {
    let dir = temp_dir("run");
    harness_ok(&["run", ASSISTED, "--out", dir.to_str().unwrap()]);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let m = &summary["metrics"];
    let bound = m["x1_bound"].as_f64().unwrap();
    let max = m["max_abs_x1"].as_f64().unwrap();
    assert_eq!(bound, 0.55);
    assert!(max > bound + 1e-3, "max |x1| = {max}");
    assert_eq!(m["leaves_x1_bounds"], true);
    // The MPC is in charge: most samples assisted, nothing discarded (its plans are
    // valid for the linear model they are certified on).
    assert!(m["closed_loop_pct"].as_f64().unwrap() > 90.0, "{m}");
    assert_eq!(m["results"]["discarded"], 0);
    let _ = std::fs::remove_dir_all(&dir);

    // The same scenario, in process: the ball leaves the beam while the MPC assists.
    let scenario = Scenario::builtin(ASSISTED).unwrap();
    assert_eq!(
        scenario.file.plant.problem.as_deref(),
        Some("ball-and-beam-nonlinear")
    );
    let nonlinear = outcome(&scenario);
    assert_eq!(nonlinear.metrics.max_abs_x1, max);
    let facts = harness::nonlinear::facts(&nonlinear);
    let first = facts.first_outside_x1.expect("the ball leaves the beam");
    assert_eq!(first.mode, Mode::Assisted, "{facts:?}");
    assert!(facts.samples_outside_x1_assisted > 0);
    let off = nonlinear
        .run
        .rows
        .iter()
        .filter(|r| r.x[0].abs() > bound + 1e-6)
        .count();
    assert_eq!(facts.samples_outside_x1, off);
    // The linear model mispredicts the plant (it leaves out the ball flung outward by
    // the turning beam): a ball velocity error of more than 0.1 m/s in one sample.
    assert!(facts.model_error[1] > 0.1, "{:?}", facts.model_error);
}

#[test]
fn the_same_loop_on_the_linear_plant_keeps_the_ball_on_the_beam() {
    let scenario = Scenario::builtin(ASSISTED).unwrap();
    let nominal = scenario
        .on_nominal_plant()
        .unwrap()
        .expect("the scenario names a plant of its own");
    assert_eq!(nominal.name(), format!("{ASSISTED}-nominal"));
    assert_eq!(nominal.file.plant.problem.as_deref(), Some("ball-and-beam"));
    // Nothing else differs.
    let mut same = nominal.file.clone();
    same.name = scenario.file.name.clone();
    same.description = scenario.file.description.clone();
    same.plant.problem = scenario.file.plant.problem.clone();
    assert_eq!(same, scenario.file);

    let linear = outcome(&nominal);
    assert!(
        linear.metrics.max_abs_x1 <= 0.55 + 1e-6,
        "max |x1| = {}",
        linear.metrics.max_abs_x1
    );
    assert!(!linear.metrics.leaves_x1_bounds);
    let facts = harness::nonlinear::facts(&linear);
    assert_eq!(facts.samples_outside_x1, 0);
    assert!(facts.model_error.iter().all(|e| *e < 1e-9), "{facts:?}");
    // A scenario without a plant of its own has no nominal twin.
    assert!(
        Scenario::builtin("nonlinear-lqr-limited")
            .unwrap()
            .on_nominal_plant()
            .unwrap()
            .is_none()
    );
}

/// Every file under `dir`, relative.
fn files(dir: &Path) -> BTreeSet<PathBuf> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.insert(path.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out
}

/// `harness paper`'s outputs with the nonlinear section and without it (the same
/// results, its runs dropped): every file of the paper is the same bytes, `report.html`
/// differs by the section alone and `summary.json` by its `nonlinear` entries.
#[test]
fn the_nonlinear_section_leaves_the_papers_outputs_unchanged() {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let options = RunOptions::in_process(&engine, 1);
    let progress = Progress::new(harness::paper::steps(), "paper", true);
    let with = harness::paper::compute(&Problems::new(engine), &options, &progress).unwrap();
    let names: Vec<&str> = with.nonlinear.iter().map(|o| o.run.name()).collect();
    assert_eq!(
        names,
        [
            "nonlinear-lqr-limited",
            ASSISTED,
            "nonlinear-assisted-linear-mpc-nominal",
            "nonlinear-assisted-shortest",
            "nonlinear-assisted-badnet-b",
            "nonlinear-assisted-wrong-cloud",
        ]
    );
    // The nonlinear MPC keeps the ball on the beam where the linear one throws it off,
    // tracks, and discards every wrong answer kind it is sent.
    let run = |name: &str| {
        with.nonlinear
            .iter()
            .find(|o| o.run.name() == name)
            .unwrap()
    };
    for name in [
        "nonlinear-assisted-shortest",
        "nonlinear-assisted-badnet-b",
        "nonlinear-assisted-wrong-cloud",
    ] {
        let o = run(name);
        assert!(
            !o.metrics.leaves_x1_bounds,
            "{name}: max |x1| {}",
            o.metrics.max_abs_x1
        );
        assert_eq!(harness::nonlinear::facts(o).samples_outside_x1, 0, "{name}");
        assert!(
            o.metrics.closed_loop_pct > 90.0,
            "{name}: {}",
            o.metrics.closed_loop_pct
        );
    }
    assert!(run(ASSISTED).metrics.leaves_x1_bounds);
    // On the same schedule, the nonlinear MPC tracks better than the linear one.
    let (nonlinear, linear) = (run("nonlinear-assisted-shortest"), run(ASSISTED));
    assert!(
        nonlinear.metrics.iae < linear.metrics.iae,
        "{} {}",
        nonlinear.metrics.iae,
        linear.metrics.iae
    );
    // Every kind of wrong answer is discarded, each for its own reason: the skewed
    // linear model by its fingerprint, lying states by the model, inputs at the bound by
    // the state bounds, the MPC without terminal constraint by the terminal set.
    let wrong = &run("nonlinear-assisted-wrong-cloud").metrics.results;
    for reason in ["fingerprint", "model", "state_bound", "terminal"] {
        let count = wrong.discarded_by_reason.get(reason).copied().unwrap_or(0);
        assert!(count > 0, "{reason}: {:?}", wrong.discarded_by_reason);
    }
    let mut without = with.clone();
    without.nonlinear.clear();
    let (a, b) = (temp_dir("with"), temp_dir("without"));
    harness::files::write_paper(&with, &a).unwrap();
    harness::files::write_paper(&without, &b).unwrap();

    let (fa, fb) = (files(&a), files(&b));
    assert!(fb.is_subset(&fa), "{fb:?} not all in {fa:?}");
    let added: Vec<String> = fa
        .difference(&fb)
        .map(|p| p.display().to_string())
        .collect();
    for name in &names {
        assert!(added.contains(&format!("{name}.csv")), "{added:?}");
        assert!(
            added.contains(&format!("invocations/{name}.csv")),
            "{added:?}"
        );
    }
    for file in [
        "nonlinear.csv",
        "nonlinear_ball_position.svg",
        "nonlinear_ball_position.png",
    ] {
        assert!(added.contains(&file.to_string()), "{added:?}");
    }
    for file in &fb {
        let (x, y) = (
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
        );
        match file.to_str().unwrap() {
            "report.html" => {
                let (x, y) = (String::from_utf8(x).unwrap(), String::from_utf8(y).unwrap());
                let start = x
                    .find("<h2>Beyond the paper: the nonlinear ball and beam</h2>")
                    .expect("the nonlinear section");
                let end = start + x[start..].find("<h2>Files</h2>").unwrap();
                assert_eq!(format!("{}{}", &x[..start], &x[end..]), y);
            }
            "summary.json" => {
                let mut x: Value = serde_json::from_slice(&x).unwrap();
                let mut y: Value = serde_json::from_slice(&y).unwrap();
                assert_eq!(x["nonlinear"].as_array().map(Vec::len), Some(names.len()));
                x.as_object_mut().unwrap().remove("nonlinear");
                y.as_object_mut().unwrap().remove("nonlinear");
                assert_eq!(x, y);
            }
            other => assert!(x == y, "{other} differs with the nonlinear section"),
        }
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn the_governed_lqr_keeps_the_ball_on_the_beam_over_100_noisy_seeds() {
    // nonlinear-lqr-limited with the README's sensor noise and input disturbance.
    let dir = temp_dir("sweep");
    std::fs::create_dir_all(&dir).unwrap();
    let scenarios = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut text = std::fs::read_to_string(scenarios.join("nonlinear-lqr-limited.toml")).unwrap();
    text = text.replace(
        "name = \"nonlinear-lqr-limited\"",
        "name = \"nonlinear-lqr-limited-noisy\"",
    );
    text.push_str("\n[plant]\nnoise_std = [0.001, 0.0005]\ninput_disturbance = [0.05]\ninput_noise_std = [0.01]\n");
    let file = dir.join("noisy.toml");
    std::fs::write(&file, text).unwrap();
    let out_dir = dir.join("out");
    harness_ok(&[
        "sweep",
        file.to_str().unwrap(),
        "--seeds",
        "100",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let csv = std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "max_abs_x1").unwrap();
    let maxima: Vec<f64> = lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert_eq!(maxima.len(), 100);
    let worst = maxima.iter().copied().fold(0.0, f64::max);
    assert!(worst <= 0.55, "a seed leaves the beam: max |x1| {worst}");
    // The noise does move the ball: the seeds differ.
    assert!(maxima.iter().any(|m| (m - maxima[0]).abs() > 1e-6));
}

#[test]
fn the_nonlinear_mpc_over_a_bad_network_keeps_every_seed_on_the_beam() {
    // nonlinear-assisted-badnet-b over 10 seeds (the README's figure is for 100: the
    // same check, 2 minutes on two cores).
    let dir = temp_dir("sweep-badnet");
    std::fs::create_dir_all(&dir).unwrap();
    let out_dir = dir.join("out");
    harness_ok(&[
        "sweep",
        "nonlinear-assisted-badnet-b",
        "--seeds",
        "10",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let csv = std::fs::read_to_string(out_dir.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (x1, outside, share) = (
        column("max_abs_x1"),
        column("time_outside_s"),
        column("closed_loop_pct"),
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .skip(2)
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 10);
    for row in &rows {
        assert!(row[x1 - 2] <= 0.55, "a seed leaves the beam: {row:?}");
        assert_eq!(row[outside - 2], 0.0, "a seed leaves a bound: {row:?}");
        assert!(row[share - 2] > 90.0, "{row:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
