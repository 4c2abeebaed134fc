//! How long the harness takes: one scenario simulated in process, and the samplers.
//! `harness paper` and `harness sweep` report their own wall times too.

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use harness::backend::{Backend, InProcess};
use harness::latency::{LatencyModel, Lognormal};
use harness::scenario::Scenario;
use harness::sim::{self, Problems, RunOptions};
use rand::SeedableRng;

fn scenarios(c: &mut Criterion) {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine.clone());
    let function: Arc<dyn Backend> = Arc::new(InProcess::new(engine));
    let options = RunOptions {
        seed: 1,
        realtime: false,
        cloud: Arc::clone(&function),
        edge: function,
    };
    let mut group = c.benchmark_group("scenario");
    group.sample_size(10);
    for name in ["assisted-badnet-b", "assisted-shortest", "lqr-limited"] {
        let scenario = Scenario::builtin(name).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| black_box(sim::run(&scenario, &problems, &options).unwrap().rows.len()))
        });
    }
    group.finish();
}

fn samplers(c: &mut Criterion) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut b = LatencyModel::Lognormal(Lognormal::PAPER_B)
        .sampler(Path::new("."))
        .unwrap();
    c.bench_function("latency/lognormal-b", |bench| {
        bench.iter(|| black_box(b.sample(&mut rng)))
    });
    let mut m = LatencyModel::lambda_bimodal()
        .sampler(Path::new("."))
        .unwrap();
    c.bench_function("latency/bimodal", |bench| {
        bench.iter(|| black_box(m.sample(&mut rng)))
    });
}

criterion_group!(benches, scenarios, samplers);
criterion_main!(benches);
