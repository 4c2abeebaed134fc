//! The controller's own cost per sample (no network): local mode, and `finish_step` of
//! an assisted sample that certifies and selects among 17 per-horizon answers of the
//! real MPC (ball and beam, horizons 6-22). Target for the latter: at most 20 µs.

use std::hint::black_box;
use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller};
use criterion::{Criterion, criterion_group, criterion_main};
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

fn assisted(c: &mut Criterion) {
    let d = design("ball-and-beam");
    let config = Config {
        cloud: true,
        ..Config::new("ball-and-beam")
    };
    let controller = Controller::new(Arc::clone(&d), config).expect("config");
    let engine =
        mpc_function::Engine::with_catalog(mpc_function::EngineConfig::default()).expect("engine");
    let y = [0.1, 0.0];
    // The real MPC's answers to the 17 requests of one sample (N = 6..22), made outside
    // the timed loop; every one is certified, so the whole check runs 17 times.
    let mut probe = controller.clone();
    let outgoing = probe.begin_step(&y, 0.3).expect("finite");
    let arrived: Vec<Arrived> = outgoing
        .iter()
        .map(|o| Arrived {
            node: o.node,
            response: engine.solve(&o.request).expect("solves"),
        })
        .collect();
    assert_eq!(arrived.len(), 17);
    probe.finish_step(arrived.clone());
    assert_eq!(
        (probe.stats().valid, probe.stats().discarded.total()),
        (17, 0),
        "every answer is certified"
    );
    bench_finish_step(
        c,
        "finish_step ball-and-beam, 17 certified results",
        &controller,
        &y,
        &arrived,
    );
    // The same with 17 plans that fail the last rule (the terminal set): the
    // certification's worst case, with a message built per result.
    let mut outside = arrived.clone();
    for a in &mut outside {
        let result = &mut a.response.results[0];
        let h = result.horizon as usize;
        let state = result.states.as_ref().expect("plan")[0].to_vec();
        let mut inputs = result.inputs.clone().expect("plan");
        inputs[h - 1][0] = d.spec.u_max[0];
        let honest = test_support::rollout(&d, &state, inputs.row_major());
        result.inputs = honest.inputs;
        result.states = honest.states;
    }
    let mut probe = controller.clone();
    probe.begin_step(&y, 0.3).expect("finite");
    probe.finish_step(outside.clone());
    black_box(probe.stats().discarded);
    bench_finish_step(
        c,
        "finish_step ball-and-beam, 17 results off their optimum",
        &controller,
        &y,
        &outside,
    );
}

/// Times `finish_step(arrived)` on a fresh copy of `controller` that has begun the step
/// from `y` towards the set-point 0.3.
fn bench_finish_step(
    c: &mut Criterion,
    name: &str,
    controller: &Controller,
    y: &[f64],
    arrived: &[Arrived],
) {
    c.bench_function(name, |b| {
        b.iter_batched(
            || {
                let mut fresh = controller.clone();
                black_box(fresh.begin_step(y, 0.3).expect("finite"));
                (fresh, arrived.to_vec())
            },
            |(mut fresh, arrived)| {
                black_box(fresh.finish_step(arrived).u[0]);
                // Returned, so that dropping it is not timed.
                fresh
            },
            // Set up right before each call, so the answers are in cache as they are
            // when the transport has just parsed them.
            criterion::BatchSize::PerIteration,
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
