//! What the nonlinear section of `harness paper` says about a run, computed from its
//! rows: the samples off the beam (the first state outside its bounds), when the ball
//! first left it and in which mode, how far the controller's own model is from the true
//! plant along the run (its one-sample prediction error), and how close to their bounds
//! the states and inputs came while assisted.

use controller_fmu::core::Mode;
use nalgebra::DVector;
use serde::Serialize;

use crate::results::Outcome;
use plant_model::tolerance::{BOUND_TOL, within};

/// The first sample with the first state outside its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FirstOutside {
    /// Its time, s.
    pub t_s: f64,
    /// The controller's mode there.
    #[serde(serialize_with = "mode_name")]
    pub mode: Mode,
    /// The horizon in use there (0: none).
    pub horizon: u32,
}

/// The largest one-sample prediction error of the controller's model, relative to its
/// state's bound range: where the model is furthest from the plant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorstPrediction {
    /// The sample the prediction starts from, s.
    pub t_s: f64,
    /// The state (0-based) with that error.
    pub state: usize,
    /// The true state there.
    pub x: Vec<f64>,
    /// The input applied there (saturated to its bounds).
    pub u: Vec<f64>,
}

/// The facts of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Facts {
    /// Samples with `x1` outside its bounds (by more than [`BOUND_TOL`]).
    pub samples_outside_x1: usize,
    /// Of them, samples in assisted mode.
    pub samples_outside_x1_assisted: usize,
    /// The first of them.
    pub first_outside_x1: Option<FirstOutside>,
    /// Per state, the largest `|x_{k+1} - F(x_k, u_k)|` along the run, with `F` one
    /// sample of the controller's model (`ProblemSpec::model_step`) and `u_k` the input
    /// applied (saturated).
    pub model_error: Vec<f64>,
    /// Where the largest of them, relative to its state's bound range, was.
    pub worst_prediction: Option<WorstPrediction>,
    /// Per state, the largest `|x_i|` in assisted samples (0 when none).
    pub assisted_peak_x: Vec<f64>,
    /// Per input, the largest `|u_j|` in assisted samples (0 when none).
    pub assisted_peak_u: Vec<f64>,
}

fn mode_name<S: serde::Serializer>(mode: &Mode, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(mode_text(*mode))
}

/// `local`, `assisted` or `transition`.
pub fn mode_text(mode: Mode) -> &'static str {
    match mode {
        Mode::Local => "local",
        Mode::Assisted => "assisted",
        Mode::Transition => "transition",
    }
}

/// The facts of `o`.
pub fn facts(o: &Outcome) -> Facts {
    let run = &o.run;
    let spec = o.run.prepared.spec();
    let (lo, hi) = run.x1_bounds();
    let outside: Vec<_> = run
        .rows
        .iter()
        .filter(|r| !within(r.x[0], lo, hi, BOUND_TOL))
        .collect();
    let n = spec.states();
    let mut model_error = vec![0.0_f64; n];
    let mut worst: Option<(f64, WorstPrediction)> = None;
    for pair in run.rows.windows(2) {
        let (now, next) = (&pair[0], &pair[1]);
        let u: Vec<f64> = now
            .u
            .iter()
            .enumerate()
            .map(|(j, v)| v.clamp(spec.u_min[j], spec.u_max[j]))
            .collect();
        let predicted = spec.model_step(
            &DVector::from_column_slice(&now.x),
            &DVector::from_column_slice(&u),
        );
        for i in 0..n {
            let e = (next.x[i] - predicted[i]).abs();
            model_error[i] = model_error[i].max(e);
            let range = spec.x_max[i] - spec.x_min[i];
            let relative = if range.is_finite() && range > 0.0 {
                e / range
            } else {
                e
            };
            if worst.as_ref().is_none_or(|(w, _)| relative > *w) {
                worst = Some((
                    relative,
                    WorstPrediction {
                        t_s: now.t_s,
                        state: i,
                        x: now.x.clone(),
                        u: u.clone(),
                    },
                ));
            }
        }
    }
    let assisted: Vec<_> = run
        .rows
        .iter()
        .filter(|r| r.mode == Mode::Assisted)
        .collect();
    let peak = |values: &dyn Fn(&crate::sim::Row) -> &[f64], len: usize| -> Vec<f64> {
        (0..len)
            .map(|i| {
                assisted
                    .iter()
                    .map(|r| values(r)[i].abs())
                    .fold(0.0, f64::max)
            })
            .collect()
    };
    Facts {
        assisted_peak_x: peak(&|r| &r.x, n),
        assisted_peak_u: peak(&|r| &r.u, spec.inputs()),
        samples_outside_x1: outside.len(),
        samples_outside_x1_assisted: outside.iter().filter(|r| r.mode == Mode::Assisted).count(),
        first_outside_x1: outside.first().map(|r| FirstOutside {
            t_s: r.t_s,
            mode: r.mode,
            horizon: r.horizon,
        }),
        model_error,
        worst_prediction: worst.map(|(_, w)| w),
    }
}
