//! Solve time against the horizon N (6..22) on `ball-and-beam` with reference 0.52, from
//! [0.1, 0, 0] and from states near the constraints; and the whole 17-horizon request
//! through `Engine::solve`, with every horizon solved and configured as the binary
//! (longer horizons derived from a shorter one whose terminal constraint is inactive).
//!
//! `cargo bench -p mpc-function --bench solve`

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use mpc_function::clarabel::HorizonSolver;
use mpc_function::qp::QpShape;
use mpc_function::{Engine, EngineConfig, SolverSettings};
use mpc_protocol::SolveRequest;
use plant_model::{Design, catalog};

const STATES: [(&str, [f64; 3]); 3] = [
    ("nominal", [0.1, 0.0, 0.0]),
    ("near-position-bound", [-0.5, 0.8, 0.3]),
    ("near-angle-bound", [-0.3, 0.0, -0.75]),
];

fn horizon_solve(c: &mut Criterion) {
    let design = Design::new(catalog::get("ball-and-beam").unwrap()).unwrap();
    let eq = design.equilibrium_for_state(&[0.52, 0.0, 0.0]).unwrap();
    let shape = QpShape::for_reference(&design, &eq);
    let target = shape.target(&eq);
    let settings = SolverSettings::default();
    for (label, x0) in STATES {
        let mut group = c.benchmark_group(format!("ball-and-beam r=0.52 {label}"));
        for horizon in 6..=22 {
            let mut solver = HorizonSolver::new(&shape, horizon, &settings).unwrap();
            group.bench_with_input(BenchmarkId::from_parameter(horizon), &x0, |b, x0| {
                b.iter(|| black_box(solver.solve(&shape, black_box(x0), &target)));
            });
        }
        group.finish();
    }
}

fn whole_request(c: &mut Criterion) {
    let request = SolveRequest {
        problem: Some("ball-and-beam".into()),
        state: vec![0.1, 0.0, 0.0],
        reference: Some(vec![0.52, 0.0, 0.0]),
        horizons: (6..=22).collect(),
        ..SolveRequest::default()
    };
    for (label, derive_from_shorter) in [("every horizon solved", false), ("as the binary", true)] {
        let engine = Engine::with_catalog(EngineConfig {
            derive_from_shorter,
            ..EngineConfig::default()
        })
        .unwrap();
        c.bench_function(
            &format!("ball-and-beam request horizons 6..22 ({label})"),
            |b| b.iter(|| black_box(engine.solve(black_box(&request)).unwrap())),
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = horizon_solve, whole_request
}
criterion_main!(benches);
