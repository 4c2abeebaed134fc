//! One QP at N = 22 on `ball-and-beam`, Riccati against Clarabel in the same run: states
//! near the constraints, a different reference on every solve (both solvers use every row
//! of the terminal set, so a reference is only data).
//!
//! `cargo bench -p mpc-function --bench solvers`

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use mpc_function::SolverSettings;
use mpc_function::clarabel::HorizonSolver;
use mpc_function::qp::{QpShape, Target};
use mpc_function::riccati::{RiccatiSettings, RiccatiSolver};
use plant_model::{Design, catalog};

/// States near the constraints, each toward its own reference.
const CASES: [([f64; 3], f64); 6] = [
    ([-0.52, 0.0, 0.0], 0.52),
    ([-0.3, 0.2, 0.05], 0.50),
    ([0.4, 0.1, 0.02], 0.45),
    ([-0.52, 0.0, 0.0], 0.48),
    ([-0.3, 0.2, 0.05], 0.52),
    ([0.4, 0.1, 0.02], -0.4),
];

fn one_qp(c: &mut Criterion) {
    let design = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
    let shape = QpShape::new(&design);
    let cases: Vec<([f64; 3], Target)> = CASES
        .iter()
        .map(|(x0, r)| {
            let eq = design.equilibrium_for_first_state(*r).unwrap();
            (*x0, shape.target(&eq))
        })
        .collect();
    let horizon = 22;
    let mut group =
        c.benchmark_group("ball-and-beam one QP N=22, near the constraints, reference changing");
    let mut riccati = RiccatiSolver::new(&shape, horizon, &RiccatiSettings::default()).unwrap();
    let mut i = 0;
    group.bench_function("riccati", |b| {
        b.iter(|| {
            let (x0, target) = &cases[i % cases.len()];
            i += 1;
            black_box(riccati.solve(&shape, black_box(x0), target))
        });
    });
    let mut clarabel = HorizonSolver::new(&shape, horizon, &SolverSettings::default()).unwrap();
    let mut i = 0;
    group.bench_function("clarabel", |b| {
        b.iter(|| {
            let (x0, target) = &cases[i % cases.len()];
            i += 1;
            black_box(clarabel.solve(&shape, black_box(x0), target))
        });
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = one_qp
}
criterion_main!(benches);
