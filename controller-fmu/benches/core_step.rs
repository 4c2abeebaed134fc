//! The controller's own cost per sample (no network): local mode, and an assisted
//! sample that validates and selects among 17 per-horizon answers (ball and beam,
//! horizons 6-22). Target: far below the 20 µs budget of a local-mode `fmi2DoStep`.

use std::hint::black_box;
use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller};
use criterion::{Criterion, criterion_group, criterion_main};
use mpc_protocol::{HorizonResult, SolveResponse, Status};
use nalgebra::DVector;
use plant_model::{Design, catalog};

fn design(name: &str) -> Arc<Design> {
    Arc::new(Design::new(catalog::get(name).expect("catalog")).expect("design"))
}

fn local(c: &mut Criterion) {
    for name in ["paper-example", "ball-and-beam"] {
        let d = design(name);
        let y: Vec<f64> = vec![0.1; d.spec.outputs()];
        let mut controller = Controller::new(Arc::clone(&d), Config::new(name)).expect("config");
        c.bench_function(&format!("local step {name}"), |b| {
            b.iter(|| {
                let out = controller.begin_step(black_box(&y), 0.2).expect("finite");
                black_box(out);
                black_box(controller.finish_step(Vec::new()).u[0])
            });
        });
    }
}

/// A valid plan for `state` (the saturated LQR rollout).
fn rollout(d: &Design, state: &[f64], reference: &[f64], horizon: u32) -> HorizonResult {
    let eq = d.equilibrium_for_state(reference).expect("equilibrium");
    let mut x = DVector::from_column_slice(state);
    let mut inputs = Vec::new();
    let mut states = vec![state.to_vec()];
    for _ in 0..horizon {
        let u = d.saturate(&d.lqr_input(&x, &eq));
        x = &d.spec.a * &x + &d.spec.b * &u;
        inputs.push(u.iter().copied().collect());
        states.push(x.iter().copied().collect());
    }
    HorizonResult {
        horizon,
        status: Status::Optimal,
        cost: Some(1.0),
        inputs: Some(inputs),
        states: Some(states),
        iterations: 10,
        solve_time_us: 100,
        message: None,
    }
}

fn assisted(c: &mut Criterion) {
    let d = design("ball-and-beam");
    let config = Config {
        cloud: true,
        ..Config::new("ball-and-beam")
    };
    let controller = Controller::new(Arc::clone(&d), config).expect("config");
    let y = [0.1, 0.0];
    // Answers are built outside the timed loop for the request the step will make.
    c.bench_function("assisted step ball-and-beam, 17 answers", |b| {
        b.iter_batched(
            || {
                let mut probe = controller.clone();
                let outgoing = probe.begin_step(&y, 0.3).expect("finite");
                let arrived = outgoing
                    .iter()
                    .map(|o| Arrived {
                        node: o.node,
                        response: SolveResponse {
                            request_id: o.request.request_id.clone(),
                            seq: o.request.seq,
                            problem: "ball-and-beam".into(),
                            fingerprint: None,
                            results: vec![rollout(
                                &d,
                                &o.request.state,
                                o.request.reference.as_deref().unwrap_or(&[0.0; 3]),
                                o.request.horizons[0],
                            )],
                            total_time_us: 1,
                        },
                    })
                    .collect::<Vec<_>>();
                (controller.clone(), arrived)
            },
            |(mut fresh, arrived)| {
                let out = fresh.begin_step(&y, 0.3).expect("finite");
                black_box(out);
                black_box(fresh.finish_step(arrived).u[0]);
                // Returned, so that dropping it is not timed.
                fresh
            },
            criterion::BatchSize::SmallInput,
        );
    });
}

fn state(c: &mut Criterion) {
    let d = design("ball-and-beam");
    let mut controller =
        Controller::new(Arc::clone(&d), Config::new("ball-and-beam")).expect("config");
    controller.begin_step(&[0.1, 0.0], 0.3).expect("finite");
    controller.finish_step(Vec::new());
    let bytes = controller.save_state();
    c.bench_function("save_state + restore_state", |b| {
        b.iter(|| {
            let bytes = controller.save_state();
            controller
                .restore_state(black_box(&bytes))
                .expect("own state");
        });
    });
    black_box(bytes);
}

criterion_group!(benches, local, assisted, state);
criterion_main!(benches);
