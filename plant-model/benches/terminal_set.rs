//! Time to derive the full design (DARE, equilibria, tracking terminal set).

use criterion::{Criterion, criterion_group, criterion_main};
use plant_model::{Design, catalog};

fn bench(c: &mut Criterion) {
    for name in ["paper-example", "ball-and-beam", "ball-and-beam-nonlinear"] {
        let spec = catalog::get(name).unwrap();
        c.bench_function(&format!("design/{name}"), |b| {
            b.iter(|| Design::new(std::hint::black_box(spec.clone())).unwrap())
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
