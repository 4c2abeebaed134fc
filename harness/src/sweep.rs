//! `harness sweep`: one scenario over many seeds and values of one parameter, in
//! parallel on all cores, with the mean and 95% confidence interval of each metric.
//!
//! A parameter is any field of the scenario file, named by its dotted path, with a list
//! of values: `--param cloud.latency.offset_ms=0,10,14,20`, `--param
//! cloud.request_loss=0:0.5:0.1` (start:end:step, end included), or `--param
//! controller.horizons="6-22;6-10;6"` (values are split on `;` when there is one,
//! else on `,`; each is read as a TOML value, falling back to a string).
//!
//! Files: `sweep.csv` (one row per run), `sweep_summary.csv` (mean and 95% CI per
//! value), `sweep.svg`/`sweep.png`: with `--param`, the closed-loop share and max |x1|
//! (mean and 95% interval) against the value; over seeds alone, the distribution of
//! each metric over the seeds (a histogram with the mean and its 95% interval marked).
//!
//! Each variant is resolved once ([`Prepared`]) and run for every seed. A variant
//! that cannot be resolved (a typo in `--param`, a plant FMU without the variables
//! named) fails the sweep before any run. A run that stops part-way (a plant FMU that
//! refuses a step or gives a non-finite output) is a failed point: reported on stderr
//! and in `sweep_failed.csv`, while the others go on; the summary is over the points
//! that ran. When no run finishes, the sweep fails.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use rayon::prelude::*;

use crate::metrics::Metrics;
use crate::plots::{self, Distribution, SeedSweepPlot, SweepPlot};
use crate::progress::Progress;
use crate::results::Outcome;
use crate::scenario::Scenario;
use crate::sim::{Prepared, Problems, RunOptions};
use crate::stats::{MeanCi, mean_ci};
use crate::text::num;

/// The most seeds a sweep runs (`--seeds`).
pub const MAX_SEEDS: u64 = 10_000;

/// The most values of one `--param` (a list or a range).
pub const MAX_PARAM_VALUES: usize = 1_000;

/// The most runs of one sweep: seeds times values.
pub const MAX_RUNS: u64 = 100_000;

/// Why a sweep specification is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SweepError {
    /// `--param` is not `PATH=VALUES`.
    #[error("--param {0:?}: expected PATH=V1,V2,... (e.g. cloud.latency.offset_ms=10,14,20)")]
    Syntax(String),
    /// A range `a:b:step` is malformed.
    #[error(
        "--param range {0:?}: expected start:end:step with step > 0 and at most {MAX_PARAM_VALUES} values"
    )]
    Range(String),
    /// A list of more than [`MAX_PARAM_VALUES`] values.
    #[error("--param {path}: {count} values, at most {MAX_PARAM_VALUES}")]
    TooManyValues {
        /// The parameter's path.
        path: String,
        /// How many values it was given.
        count: usize,
    },
    /// More than [`MAX_RUNS`] runs.
    #[error("--seeds {seeds} times {values} --param values is more than {MAX_RUNS} runs")]
    TooManyRuns {
        /// Seeds.
        seeds: u64,
        /// Values of the parameter.
        values: usize,
    },
    /// No seeds.
    #[error("--seeds must be at least 1")]
    NoSeeds,
}

/// A parsed `--param`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Dotted path into the scenario.
    pub path: String,
    /// Values, as TOML.
    pub values: Vec<toml::Value>,
}

fn parse_value(s: &str) -> toml::Value {
    let s = s.trim();
    toml::from_str::<toml::Table>(&format!("v = {s}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(s.trim_matches('"').to_string()))
}

/// Parses `PATH=VALUES`.
pub fn parse_param(text: &str) -> Result<Param, SweepError> {
    let (path, values) = text
        .split_once('=')
        .ok_or_else(|| SweepError::Syntax(text.to_string()))?;
    let path = path.trim();
    let values = values.trim().trim_matches('"');
    if path.is_empty() || values.is_empty() {
        return Err(SweepError::Syntax(text.to_string()));
    }
    let parts: Vec<&str> = if values.contains(';') {
        values.split(';').collect()
    } else if values.matches(':').count() == 2 && !values.contains(',') {
        let nums: Vec<f64> = values
            .split(':')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| SweepError::Range(values.to_string()))?;
        let (a, b, step) = (nums[0], nums[1], nums[2]);
        if !(a.is_finite() && b.is_finite() && step.is_finite() && step > 0.0 && b >= a) {
            return Err(SweepError::Range(values.to_string()));
        }
        // `n` steps, `n + 1` values (the float-to-integer cast saturates).
        let n = ((b - a) / step + 1e-9).floor() as usize;
        if n >= MAX_PARAM_VALUES {
            return Err(SweepError::Range(values.to_string()));
        }
        let values = (0..=n)
            .map(|i| toml::Value::Float(((a + step * i as f64) * 1e12).round() / 1e12))
            .collect();
        return Ok(Param {
            path: path.to_string(),
            values,
        });
    } else {
        values.split(',').collect()
    };
    let values: Vec<toml::Value> = parts
        .iter()
        .filter(|p| !p.trim().is_empty())
        .map(|p| parse_value(p))
        .collect();
    if values.is_empty() {
        return Err(SweepError::Syntax(text.to_string()));
    }
    if values.len() > MAX_PARAM_VALUES {
        return Err(SweepError::TooManyValues {
            path: path.to_string(),
            count: values.len(),
        });
    }
    Ok(Param {
        path: path.to_string(),
        values,
    })
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// Index of the parameter value.
    pub value_index: usize,
    /// The value as text.
    pub value: String,
    /// Seed.
    pub seed: u64,
    /// Metrics.
    pub metrics: Metrics,
}

/// A point of a sweep that failed, with the one-line reason.
#[derive(Debug, Clone, PartialEq)]
pub struct FailedPoint {
    /// The parameter value as text.
    pub value: String,
    /// Seed.
    pub seed: u64,
    /// Why (the run's error, one line).
    pub message: String,
}

/// Metrics summarized per value.
pub const SWEEP_METRICS: [&str; 6] = [
    "closed_loop_pct",
    "max_abs_x1",
    "time_outside_s",
    "iae",
    "late",
    "lost",
];

fn metric(m: &Metrics, name: &str) -> f64 {
    match name {
        "closed_loop_pct" => m.closed_loop_pct,
        "max_abs_x1" => m.max_abs_x1,
        "time_outside_s" => m.time_outside_s,
        "iae" => m.iae,
        "late" => m.invocations.late as f64,
        "lost" => {
            (m.invocations.lost_request + m.invocations.lost_response + m.invocations.lost_outage)
                as f64
        }
        _ => f64::NAN,
    }
}

/// The result of a sweep.
#[derive(Debug, Clone)]
pub struct SweepResult {
    /// The scenario's name.
    pub scenario: String,
    /// Parameter path (`seed` without `--param`).
    pub parameter: String,
    /// Parameter values as text.
    pub values: Vec<String>,
    /// Every run that finished, in (value, seed) order.
    pub rows: Vec<SweepRow>,
    /// Every point that could not be run or stopped part-way (a plant FMU that refused
    /// a call, say), in (value, seed) order; the others ran all the same.
    pub failed: Vec<FailedPoint>,
    /// Wall time, s.
    pub elapsed_s: f64,
}

/// The runs of a sweep over `seeds` seeds and `values` values, or why there are too many
/// ([`MAX_RUNS`]) or none.
///
/// # Errors
///
/// [`SweepError::NoSeeds`], [`SweepError::TooManyRuns`].
pub fn runs(seeds: u64, values: usize) -> Result<u64, SweepError> {
    if seeds == 0 {
        return Err(SweepError::NoSeeds);
    }
    u64::try_from(values)
        .ok()
        .and_then(|v| v.checked_mul(seeds))
        .filter(|&r| r <= MAX_RUNS)
        .ok_or(SweepError::TooManyRuns { seeds, values })
}

/// Runs the sweep.
pub fn run(
    scenario: &Scenario,
    param: Option<&Param>,
    seeds: &[u64],
    problems: &Problems,
    base: &RunOptions,
    progress: &Progress,
) -> anyhow::Result<SweepResult> {
    if seeds.is_empty() {
        return Err(SweepError::NoSeeds.into());
    }
    let start = std::time::Instant::now();
    let variants: Vec<(String, Scenario)> = match param {
        None => vec![("-".to_string(), scenario.clone())],
        Some(p) => p
            .values
            .iter()
            .map(|v| {
                scenario
                    .with_override(&p.path, v.clone())
                    .map(|s| (value_text(v), s))
                    .with_context(|| format!("--param {}={}", p.path, value_text(v)))
            })
            .collect::<anyhow::Result<_>>()?,
    };
    // Every variant resolved before any run: one that cannot be (a typo in --param, a
    // plant FMU without the variables named) fails at once, before the long run.
    let prepared: Vec<Arc<Prepared>> = variants
        .iter()
        .map(|(_, v)| Prepared::new(v, problems).map(Arc::new))
        .collect::<Result<_, _>>()?;
    let jobs: Vec<(usize, u64)> = (0..variants.len())
        .flat_map(|i| seeds.iter().map(move |&s| (i, s)))
        .collect();
    let results: Vec<Result<SweepRow, Box<(FailedPoint, crate::sim::SimError)>>> = jobs
        .par_iter()
        .map(|&(i, seed)| {
            let failed = |message: String| FailedPoint {
                value: variants[i].0.clone(),
                seed,
                message,
            };
            let options = base.with_seed(seed);
            let outcome = Outcome::run(Arc::clone(&prepared[i]), &options)
                .map_err(|e| Box::new((failed(e.to_string().replace('\n', " ")), e)))?;
            progress.step(&match param {
                Some(p) => format!("{}={} seed {seed}", p.path, variants[i].0),
                None => format!("seed {seed}"),
            });
            Ok(SweepRow {
                value_index: i,
                value: variants[i].0.clone(),
                seed,
                metrics: outcome.metrics,
            })
        })
        .collect();
    let (mut rows, mut failed, mut first_error) = (Vec::new(), Vec::new(), None);
    for r in results {
        match r {
            Ok(row) => rows.push(row),
            Err(failure) => {
                let (point, error) = *failure;
                failed.push(point);
                first_error.get_or_insert(error);
            }
        }
    }
    if rows.is_empty() {
        // No run finished: the first one's error, as `harness run` would give it (bad
        // input when the plant or the scenario is at fault).
        if let Some(e) = first_error {
            return Err(anyhow::Error::from(e).context("every run of the sweep failed"));
        }
    }
    Ok(SweepResult {
        scenario: scenario.name().to_string(),
        parameter: param.map_or("seed".to_string(), |p| p.path.clone()),
        values: variants.into_iter().map(|(v, _)| v).collect(),
        rows,
        failed,
        elapsed_s: start.elapsed().as_secs_f64(),
    })
}

impl SweepResult {
    /// Mean and 95% CI of `metric` per value.
    pub fn summary(&self, metric_name: &str) -> Vec<MeanCi> {
        (0..self.values.len())
            .map(|i| {
                let xs: Vec<f64> = self
                    .rows
                    .iter()
                    .filter(|r| r.value_index == i)
                    .map(|r| metric(&r.metrics, metric_name))
                    .collect();
                mean_ci(&xs)
            })
            .collect()
    }

    /// `sweep.csv`.
    pub fn rows_csv(&self) -> String {
        let mut out = format!("parameter,value,seed,{}\n", SWEEP_METRICS.join(","));
        for r in &self.rows {
            let _ = write!(out, "{},{},{}", self.parameter, csv_cell(&r.value), r.seed);
            for m in SWEEP_METRICS {
                let _ = write!(out, ",{}", num(metric(&r.metrics, m), 6));
            }
            out.push('\n');
        }
        out
    }

    /// `sweep_failed.csv`: `parameter,value,seed,error`, one row per failed point.
    pub fn failed_csv(&self) -> String {
        let mut out = String::from("parameter,value,seed,error\n");
        for f in &self.failed {
            let _ = writeln!(
                out,
                "{},{},{},{}",
                self.parameter,
                csv_cell(&f.value),
                f.seed,
                csv_cell(&f.message)
            );
        }
        out
    }

    /// `sweep_summary.csv`.
    pub fn summary_csv(&self) -> String {
        let mut out = String::from("parameter,value,n");
        for m in SWEEP_METRICS {
            let _ = write!(out, ",{m}_mean,{m}_ci95");
        }
        out.push('\n');
        let summaries: Vec<Vec<MeanCi>> = SWEEP_METRICS.iter().map(|m| self.summary(m)).collect();
        for (i, v) in self.values.iter().enumerate() {
            let _ = write!(
                out,
                "{},{},{}",
                self.parameter,
                csv_cell(v),
                summaries[0][i].n
            );
            for s in &summaries {
                let _ = write!(out, ",{},{}", num(s[i].mean, 6), num(s[i].ci95, 6));
            }
            out.push('\n');
        }
        out
    }

    /// Writes the CSVs and the plot.
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        crate::output::write(out, "sweep.csv", &self.rows_csv())?;
        crate::output::write(out, "sweep_summary.csv", &self.summary_csv())?;
        if !self.failed.is_empty() {
            crate::output::write(out, "sweep_failed.csv", &self.failed_csv())?;
        }
        if self.parameter == "seed" {
            let plot = SeedSweepPlot {
                scenario: self.scenario.clone(),
                panels: SWEEP_METRICS
                    .iter()
                    .map(|m| Distribution {
                        metric: (*m).to_string(),
                        values: self.rows.iter().map(|r| metric(&r.metrics, m)).collect(),
                    })
                    .collect(),
            };
            plots::render(&plot, out, "sweep")?;
            return Ok(());
        }
        let numeric: Option<Vec<f64>> = self.values.iter().map(|v| v.parse::<f64>().ok()).collect();
        let (xs, labels): (Vec<f64>, Vec<String>) = match numeric {
            Some(xs) => (xs, Vec::new()),
            None => (
                (0..self.values.len()).map(|i| i as f64).collect(),
                self.values.clone(),
            ),
        };
        let panel = |m: &str, label: &str| -> (String, plots::SweepSeries) {
            let pts = self
                .summary(m)
                .iter()
                .zip(&xs)
                .map(|(s, &x)| (x, s.mean, s.ci95))
                .collect();
            (label.to_string(), pts)
        };
        let plot = SweepPlot {
            parameter: self.parameter.clone(),
            labels,
            panels: vec![
                panel("closed_loop_pct", "closed loop % (mean, 95% CI)"),
                panel("max_abs_x1", "max |x1| (m, mean, 95% CI)"),
            ],
        };
        plots::render(&plot, out, "sweep")?;
        Ok(())
    }
}

fn csv_cell(s: &str) -> String {
    if s.contains(',') || s.contains('"') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_parse_lists_ranges_and_strings() {
        let p = parse_param("cloud.latency.offset_ms=10,14,20").unwrap();
        assert_eq!(p.path, "cloud.latency.offset_ms");
        assert_eq!(
            p.values,
            vec![
                toml::Value::Integer(10),
                toml::Value::Integer(14),
                toml::Value::Integer(20)
            ]
        );
        let p = parse_param("cloud.request_loss=0:0.3:0.1").unwrap();
        assert_eq!(p.values.len(), 4);
        assert_eq!(p.values[3], toml::Value::Float(0.3));
        let p = parse_param("controller.horizons=6-22;6-10;6").unwrap();
        assert_eq!(p.values[1], toml::Value::String("6-10".into()));
        let p = parse_param("controller.selection=shortest,longest").unwrap();
        assert_eq!(p.values[1], toml::Value::String("longest".into()));
        assert!(parse_param("nothing").is_err());
        assert!(parse_param("a=").is_err());
        assert!(parse_param("a=1:0:1").is_err());
        assert!(parse_param("a=0:1:0").is_err());
    }

    #[test]
    fn params_and_runs_are_capped() {
        assert_eq!(
            parse_param("a=0:999:1").unwrap().values.len(),
            MAX_PARAM_VALUES
        );
        assert_eq!(
            parse_param("a=0:1000:1"),
            Err(SweepError::Range("0:1000:1".into()))
        );
        assert!(parse_param("a=0:1e300:1e-300").is_err());
        let list = |n: usize| {
            let v: Vec<String> = (0..n).map(|i| i.to_string()).collect();
            format!("a={}", v.join(","))
        };
        assert_eq!(
            parse_param(&list(MAX_PARAM_VALUES)).unwrap().values.len(),
            MAX_PARAM_VALUES
        );
        let err = parse_param(&list(MAX_PARAM_VALUES + 1)).unwrap_err();
        assert_eq!(err.to_string(), "--param a: 1001 values, at most 1000");
        assert_eq!(runs(MAX_SEEDS, 10), Ok(MAX_RUNS));
        assert_eq!(
            runs(MAX_SEEDS, 11),
            Err(SweepError::TooManyRuns {
                seeds: MAX_SEEDS,
                values: 11
            })
        );
        assert_eq!(runs(u64::MAX, usize::MAX).map_err(|e| e.to_string()), Err("--seeds 18446744073709551615 times 18446744073709551615 --param values is more than 100000 runs".into()));
        assert_eq!(runs(0, 1), Err(SweepError::NoSeeds));
    }
}
