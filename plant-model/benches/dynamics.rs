//! Evaluating nonlinear dynamics: `f` with both Jacobians at one point (target: at most
//! 1 us for the ball and beam), one sample of the integrator, and one sample with its
//! exact Jacobians (what a rollout and a linearization cost per stage), and one sample
//! with its Jacobians and the weighted Hessian of the SQP's exact-Hessian QP: by dual
//! numbers (the reference) and from the compiled tapes (`Dynamics::linearize_in`, what
//! the SQP uses).

use criterion::{Criterion, criterion_group, criterion_main};
use plant_model::catalog;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let spec = catalog::get("ball-and-beam-nonlinear").unwrap();
    let d = spec.dynamics.clone().unwrap();
    let (x, u) = ([0.3, -0.2, 0.1], [2.5]);
    c.bench_function("dynamics/ball-and-beam/f_and_jacobians", |b| {
        b.iter(|| d.rhs_jacobian(black_box(&x), black_box(&u)))
    });
    c.bench_function("dynamics/ball-and-beam/f", |b| {
        let vars = [x[0], x[1], x[2], u[0]];
        let mut out = [0.0; 3];
        b.iter(|| {
            d.rhs::<f64>(black_box(&vars), &mut out);
            out
        })
    });
    c.bench_function("dynamics/ball-and-beam/step_rk4x4", |b| {
        b.iter(|| d.step::<f64>(black_box(&x), black_box(&u)))
    });
    c.bench_function("dynamics/ball-and-beam/step_with_jacobians_rk4x4", |b| {
        b.iter(|| d.step_jacobian(black_box(&x), black_box(&u)))
    });
    let w = [1.5, -20.0, 3.0];
    c.bench_function("dynamics/ball-and-beam/step_with_hessian_rk4x4_dual", |b| {
        b.iter(|| d.step_hessian_dual(black_box(&x), black_box(&u), black_box(&w)))
    });
    let mut ws = d.workspace();
    c.bench_function("dynamics/ball-and-beam/step_in_rk4x4_tape", |b| {
        b.iter(|| d.step_in(&mut ws, black_box(&x), black_box(&u))[0])
    });
    c.bench_function("dynamics/ball-and-beam/linearize_in_rk4x4_tape", |b| {
        b.iter(|| {
            d.linearize_in(&mut ws, black_box(&x), black_box(&u), None)
                .ab[0]
        })
    });
    c.bench_function(
        "dynamics/ball-and-beam/linearize_in_with_hessian_rk4x4_tape",
        |b| {
            b.iter(|| {
                let lin =
                    d.linearize_in(&mut ws, black_box(&x), black_box(&u), Some(black_box(&w)));
                lin.weighted_hessian.map(|h| h[0])
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
