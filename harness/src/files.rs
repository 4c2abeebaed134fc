//! The one writer of the output directories of `harness paper` and `harness run`.
//!
//! | file                               | `paper` | `run` | content                                   |
//! |------------------------------------|---------|-------|-------------------------------------------|
//! | `<scenario>.csv`                   | yes     | yes   | trajectory: `t,r,x1..,u,mode,horizon,beta` |
//! | `invocations/<scenario>.csv`       | yes     | yes   | every invocation: latency, execution, fate |
//! | `table1.csv`                       | yes     | yes   | Table I: closed-loop % and horizon groups  |
//! | `summary.json`                     | yes     | yes   | every metric, run parameters               |
//! | `<scenario>.svg/.png`              |         | yes   | x1 against time                            |
//! | `fig5.svg/.png`                    | yes     |       | Fig. 5 I-V: ball position with its bounds  |
//! | `fig6_exec_times.svg/.png`         | yes     |       | Fig. 6: execution time per horizon         |
//! | `fig7_latency.svg/.png`            | yes     |       | Fig. 7: latency histograms A and B         |
//! | `example_horizons.svg/.png`        | yes     |       | IV.E: LQR and MPC N = 5, 8, 10, 13 from beta |
//! | `example_connection_loss.svg/.png` | yes     |       | IV.E: open loop, gradual shift, connected  |
//! | `nonlinear.csv`                    | yes     |       | the nonlinear section's table              |
//! | `nonlinear_ball_position.svg/.png` | yes     |       | the nonlinear section: ball position       |
//! | `report.html`                      | yes     |       | all of the above with the run parameters   |
//!
//! `summary.json` holds no wall-clock time, so it is as reproducible as the CSVs.

use std::path::{Path, PathBuf};

use crate::plant_fmu::PlantSource;
use anyhow::Context;
use serde_json::{Value, json};

use crate::plots::{self, Figure};
use crate::results::{Outcome, PAPER_TABLE1, PaperResult};

/// An output directory being written, with every file written so far.
#[derive(Debug)]
pub struct OutDir {
    dir: PathBuf,
    written: Vec<PathBuf>,
}

impl OutDir {
    /// Creates `dir` and its `invocations/`.
    pub fn create(dir: &Path) -> anyhow::Result<OutDir> {
        let inv = dir.join("invocations");
        std::fs::create_dir_all(&inv).with_context(|| format!("creating {}", inv.display()))?;
        Ok(OutDir {
            dir: dir.to_path_buf(),
            written: Vec::new(),
        })
    }

    /// Writes `text` to `name` (a path relative to the directory).
    pub fn text(&mut self, name: &str, text: &str) -> anyhow::Result<()> {
        crate::output::write(&self.dir, name, text)?;
        self.written.push(self.dir.join(name));
        Ok(())
    }

    /// Writes a JSON document (pretty, with a final newline).
    pub fn json(&mut self, name: &str, doc: &Value) -> anyhow::Result<()> {
        let mut text =
            serde_json::to_string_pretty(doc).with_context(|| format!("encoding {name}"))?;
        text.push('\n');
        self.text(name, &text)
    }

    /// Draws `figure` into `stem.svg` and `stem.png`.
    pub fn figure<F: Figure>(&mut self, figure: &F, stem: &str) -> anyhow::Result<()> {
        plots::render(figure, &self.dir, stem)?;
        self.written.push(self.dir.join(format!("{stem}.svg")));
        self.written.push(self.dir.join(format!("{stem}.png")));
        Ok(())
    }

    /// The trajectory and the invocations of each outcome, then `table1.csv` of them.
    pub fn outcomes<'a>(
        &mut self,
        outcomes: impl IntoIterator<Item = &'a Outcome>,
        table1: &[&Outcome],
    ) -> anyhow::Result<()> {
        for o in outcomes {
            let name = o.run.name();
            self.text(
                &format!("{name}.csv"),
                &crate::output::trajectory_csv(&o.run),
            )?;
            self.text(
                &format!("invocations/{name}.csv"),
                &crate::output::invocations_csv(&o.run),
            )?;
        }
        let metrics: Vec<_> = table1.iter().map(|o| &o.metrics).collect();
        self.text("table1.csv", &crate::output::table1_csv(&metrics))
    }

    /// Every file written, in order.
    pub fn written(self) -> Vec<PathBuf> {
        self.written
    }
}

/// One scenario in `summary.json`.
pub fn outcome_json(o: &Outcome) -> Value {
    json!({
        "name": o.run.name(),
        "description": o.run.prepared.scenario.file.description,
        "problem": o.run.prepared.problem,
        "transport": o.run.transport,
        "reproducible": o.run.reproducible,
        "accept_ms": o.run.prepared.accept_ms,
        "plant_source": plant_source_json(&o.run.prepared.plant_source()),
        "metrics": o.metrics,
        "controller_stats": {
            "steps": o.run.controller_stats.steps,
            "requests": o.run.controller_stats.requests,
            "responses": o.run.controller_stats.responses,
            "local": o.run.controller_stats.local,
            "assisted": o.run.controller_stats.assisted,
            "transition": o.run.controller_stats.transition,
        },
    })
}

/// Where a run's true plant comes from: `kind` (`model` or `fmu`), a one-line
/// `description`, and for an FMU its file, model name, GUID, generation tool and
/// whether its states were recorded (else its outputs stand in for them).
pub fn plant_source_json(source: &PlantSource) -> Value {
    match source {
        PlantSource::Model { spec, nonlinear } => json!({
            "kind": "model",
            "spec": spec,
            "nonlinear": nonlinear,
            "description": source.describe(),
        }),
        PlantSource::Fmu(info) => json!({
            "kind": "fmu",
            "file": info.file,
            "model_name": info.model_name,
            "guid": info.guid,
            "generation_tool": info.generation_tool,
            "states_recorded": info.states,
            "description": source.describe(),
        }),
    }
}

/// One run of the nonlinear section in `summary.json`: its [`outcome_json`] entry with
/// the true plant's problem (`plant`) and the section's facts (`nonlinear`, see
/// [`crate::nonlinear::Facts`]).
pub fn nonlinear_json(o: &Outcome) -> Value {
    let mut doc = outcome_json(o);
    if let Value::Object(map) = &mut doc {
        map.insert("plant".into(), o.run.prepared.plant.name.clone().into());
        map.insert(
            "nonlinear".into(),
            serde_json::to_value(crate::nonlinear::facts(o)).unwrap_or(Value::Null),
        );
    }
    doc
}

/// `summary.json` of `harness paper`: run parameters and every metric.
pub fn paper_summary(result: &PaperResult) -> Value {
    let paper: Vec<_> = PAPER_TABLE1
        .iter()
        .map(|(name, label, pct, groups)| {
            json!({"scenario": name, "paper_label": label, "closed_loop_pct": pct, "groups": groups})
        })
        .collect();
    json!({
        "harness_version": env!("CARGO_PKG_VERSION"),
        "seed": result.seed,
        "realtime": result.realtime,
        "cloud": result.cloud,
        "edge": result.edge,
        "scenarios": result.scenarios.iter().map(outcome_json).collect::<Vec<_>>(),
        "examples": result.examples.iter().map(outcome_json).collect::<Vec<_>>(),
        "example_horizons": result.horizons.paths.iter().map(|p| json!({
            "label": p.label,
            "steps": p.points.len() - 1,
            "ended_infeasible": p.ended_infeasible,
            "max_abs_x2": p.points.iter().map(|q| q[1].abs()).fold(0.0, f64::max),
        })).collect::<Vec<_>>(),
        "nonlinear": result.nonlinear.iter().map(nonlinear_json).collect::<Vec<_>>(),
        "paper_table1": paper,
    })
}

/// `summary.json` of `harness run`: the scenario's entry of [`outcome_json`], with the
/// harness version, the seed and the scenario's name under `scenario`.
pub fn run_summary(o: &Outcome) -> Value {
    let mut doc = outcome_json(o);
    if let Value::Object(map) = &mut doc {
        map.insert("harness_version".into(), env!("CARGO_PKG_VERSION").into());
        map.insert("seed".into(), o.run.seed.into());
        map.insert("scenario".into(), o.run.name().into());
    }
    doc
}

/// Writes every file of `harness paper` into `out`; returns them in order.
pub fn write_paper(result: &PaperResult, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut dir = OutDir::create(out)?;
    let table: Vec<&Outcome> = result.scenarios.iter().collect();
    dir.outcomes(result.all().chain(&result.nonlinear), &table)?;
    dir.json("summary.json", &paper_summary(result))?;
    dir.figure(&crate::figures::fig5(result), "fig5")?;
    dir.figure(&crate::figures::fig6(result), "fig6_exec_times")?;
    dir.figure(&crate::figures::fig7(result)?, "fig7_latency")?;
    dir.figure(
        &crate::figures::example_horizons(&result.horizons),
        "example_horizons",
    )?;
    dir.figure(
        &crate::figures::example_connection_loss(result),
        "example_connection_loss",
    )?;
    if !result.nonlinear.is_empty() {
        dir.text(
            "nonlinear.csv",
            &crate::output::nonlinear_csv(&result.nonlinear),
        )?;
        dir.figure(
            &crate::figures::nonlinear(result),
            "nonlinear_ball_position",
        )?;
    }
    dir.text("report.html", &crate::report::paper_html(result))?;
    Ok(dir.written())
}

/// Writes the files of `harness run` into `out`; returns them in order.
pub fn write_run(outcome: &Outcome, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut dir = OutDir::create(out)?;
    dir.outcomes([outcome], &[outcome])?;
    dir.json("summary.json", &run_summary(outcome))?;
    dir.figure(&crate::figures::run_figure(outcome), outcome.run.name())?;
    Ok(dir.written())
}
