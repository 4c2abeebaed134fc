//! Measurement, not a benchmark of speed: after a connection loss under model error,
//! does the gradual shift (eq. gradual) beat walking the last plan in pure open loop?
//!
//! The paper's section IV.E case: `paper-example-model-error` (true plant A[0][0] = 0.95,
//! controller and MPC on the nominal model) from (3.0, 0.15), and for comparison the
//! nominal `paper-example` with a constant input disturbance of ±0.1 instead of the
//! model error. The MPC answers the first sample; then the cloud is gone for good.
//!
//! Compared over `SAMPLES` samples: the cost `Σ x'Qx + u'Ru` of the true trajectory,
//! the "bound excess" (the largest `x_i - x_max_i` or `x_min_i - x_i` along the run:
//! positive is a violation, negative the margin left), and the largest distance from
//! the run with continuous connectivity (which uses the default gradual shift whenever
//! the MPC has no feasible answer, as with the -0.1 disturbance).
//!
//! Run with `cargo bench -p controller-fmu --bench gradual_shift`.

use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller, GradualConfig};
use mpc_function::{Engine, EngineConfig};
use nalgebra::DVector;
use plant_model::{Plant, PlantConfig};

const X0: [f64; 2] = [3.0, 0.15];
const SAMPLES: usize = 100;

pub(crate) struct Outcome {
    pub(crate) states: Vec<DVector<f64>>,
    pub(crate) cost: f64,
    pub(crate) violation: f64,
}

/// Which problem, and how its true plant departs from the model.
#[derive(Clone, Copy)]
pub(crate) struct Case {
    pub(crate) problem: &'static str,
    pub(crate) input_disturbance: f64,
}

/// `answered(k)`: whether the answers of sample k arrive.
pub(crate) fn run(
    engine: &Engine,
    case: Case,
    horizons: &[u32],
    gradual: GradualConfig,
    cloud: bool,
    answered: impl Fn(usize) -> bool,
) -> Outcome {
    let design = engine.design(case.problem).expect("catalog problem");
    let spec = &design.spec;
    let config = Config {
        cloud,
        horizons: horizons.to_vec(),
        gradual,
        ..Config::new(case.problem)
    };
    let mut controller = Controller::new(Arc::clone(&design), config).expect("config");
    let plant_config = PlantConfig {
        input_disturbance: vec![case.input_disturbance],
        ..PlantConfig::at(X0.to_vec())
    };
    let mut plant = Plant::new(spec, &plant_config).expect("plant");
    let mut states = vec![plant.state().clone()];
    let (mut cost, mut violation) = (0.0, f64::NEG_INFINITY);
    for k in 0..SAMPLES {
        let y = plant.measure();
        let u_k = DVector::from_column_slice(&controller.output().u);
        let outgoing = controller.begin_step(y.as_slice(), 0.0).expect("finite");
        let arrived = if answered(k) {
            outgoing
                .into_iter()
                .map(|o| Arrived {
                    node: o.node,
                    response: engine.solve(&o.request).expect("valid request"),
                })
                .collect()
        } else {
            Vec::new()
        };
        controller.finish_step(arrived);
        let x = plant.state().clone();
        cost += (x.transpose() * &spec.q * &x)[0] + (u_k.transpose() * &spec.r * &u_k)[0];
        plant.step(&u_k).expect("dims");
        let x = plant.state();
        for i in 0..x.len() {
            violation = violation
                .max(x[i] - spec.x_max[i])
                .max(spec.x_min[i] - x[i]);
        }
        states.push(x.clone());
    }
    Outcome {
        states,
        cost,
        violation,
    }
}

pub(crate) fn distance(a: &[DVector<f64>], b: &[DVector<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm())
        .fold(0.0, f64::max)
}

fn main() {
    // `cargo test --benches` runs this too: then only the paper's case with N = 10.
    let full = std::env::args().any(|a| a == "--bench");
    let engine = Engine::with_catalog(EngineConfig::default()).expect("engine");
    let model_error = Case {
        problem: "paper-example-model-error",
        input_disturbance: 0.0,
    };
    let mut cases: Vec<(&str, Case, Vec<u32>)> =
        vec![("model error, N = 10 (paper)", model_error, vec![10])];
    let mut taus = vec![GradualConfig::DEFAULT_TIME_CONSTANT_SAMPLES];
    if full {
        cases.push((
            "model error, shortest of 1-22",
            model_error,
            (1..=22).collect(),
        ));
        for (label, d) in [
            ("disturbance +0.1, N = 10", 0.1),
            ("disturbance -0.1, N = 10", -0.1),
        ] {
            let case = Case {
                problem: "paper-example",
                input_disturbance: d,
            };
            cases.push((label, case, vec![10]));
        }
        taus = vec![0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0];
    }
    println!("from {X0:?}, cloud lost after the first answer, {SAMPLES} samples");
    for (label, case, horizons) in cases {
        let lqr = run(&engine, case, &[1], GradualConfig::default(), false, |_| {
            false
        });
        let closed = run(
            &engine,
            case,
            &horizons,
            GradualConfig::default(),
            true,
            |_| true,
        );
        println!("\n{label}");
        println!(
            "  {:<24} {:>10} {:>12} {:>14}",
            "", "cost", "bound excess", "max |x - x_cl|"
        );
        let mut rows = vec![
            ("LQR only".to_owned(), None),
            (
                "continuous connectivity".to_owned(),
                Some(GradualConfig::default()),
            ),
            ("lost: open loop".to_owned(), Some(GradualConfig::OPEN_LOOP)),
        ];
        rows.extend(taus.iter().map(|&tau| {
            (
                format!("lost: gradual, tau = {tau}"),
                Some(GradualConfig {
                    time_constant_samples: tau,
                }),
            )
        }));
        for (name, gradual) in rows {
            let outcome = match (name.as_str(), gradual) {
                (_, None) => &lqr,
                ("continuous connectivity", _) => &closed,
                (_, Some(gradual)) => &run(&engine, case, &horizons, gradual, true, |k| k == 0),
            };
            println!(
                "  {:<24} {:>10.2} {:>12.4} {:>14.4}",
                name,
                outcome.cost,
                outcome.violation,
                distance(&outcome.states, &closed.states)
            );
        }
    }
}
