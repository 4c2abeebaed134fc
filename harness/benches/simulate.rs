//! How long the harness takes: one scenario simulated in process, the same 12 s
//! scenarios with the spec's plant as a plant FMU (`[plant] fmu`, packaged here from
//! the release `libcontroller_fmu.so`: build it first with
//! `cargo build --release -p controller-fmu`, or name it in `CONTROLLER_FMU_LIB`), and
//! the samplers. `harness paper` and `harness sweep` report their own wall times too.

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use harness::latency::{LatencyModel, Lognormal};
use harness::scenario::Scenario;
use harness::sim::{self, Problems, RunOptions};
use rand::SeedableRng;

fn scenarios(c: &mut Criterion) {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine.clone());
    let options = RunOptions::in_process(&engine, 1);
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

/// The plant FMU of `problem`, packaged into `dir` from the release cdylib.
fn plant_fmu(problem: &str, dir: &Path) -> std::path::PathBuf {
    let lib = std::env::var_os("CONTROLLER_FMU_LIB").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/release/libcontroller_fmu.so"),
        std::path::PathBuf::from,
    );
    let binary = std::fs::read(&lib).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; build it with `cargo build --release -p controller-fmu` or set CONTROLLER_FMU_LIB",
            lib.display()
        )
    });
    let spec = plant_model::catalog::get(problem).unwrap();
    let fmu = controller_fmu::fmi::plant::PlantFmuSpec::new(&spec);
    let path = dir.join(format!("{problem}.fmu"));
    let file = std::fs::File::create(&path).unwrap();
    controller_fmu::fmi::package::write_plant_fmu(&binary, &fmu, "Plant", file).unwrap();
    path
}

/// A 12 s scenario with the built-in plant against the same with the plant FMU of its
/// spec (the target: at most 1.5 times the time).
fn plant_fmus(c: &mut Criterion) {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine.clone());
    let options = RunOptions::in_process(&engine, 1);
    let dir = std::env::temp_dir().join(format!("harness-bench-plant-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut group = c.benchmark_group("plant");
    group.sample_size(10);
    for name in [
        "lqr-limited",
        "assisted-badnet-b",
        "nonlinear-assisted-badnet-b",
    ] {
        let builtin = Scenario::builtin(name).unwrap();
        let fmu = plant_fmu(&builtin.file.problem, &dir);
        let with_fmu = builtin
            .with_override("plant.fmu", toml::Value::String(fmu.display().to_string()))
            .unwrap();
        for (plant, scenario) in [("built-in", &builtin), ("fmu", &with_fmu)] {
            // As `harness run` does: resolve the scenario (for the FMU: unpack it and
            // read its model description), then run it.
            group.bench_function(format!("{name}/{plant}"), |b| {
                b.iter(|| black_box(sim::run(scenario, &problems, &options).unwrap().rows.len()))
            });
            // As `harness sweep` does per seed: the run alone (for the FMU: instantiate
            // it from the unpacked folder, step it, free it).
            let prepared = Arc::new(sim::Prepared::new(scenario, &problems).unwrap());
            group.bench_function(format!("{name}/{plant}/run-only"), |b| {
                b.iter(|| black_box(prepared.run(&options).unwrap().rows.len()))
            });
        }
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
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

criterion_group!(benches, scenarios, plant_fmus, samplers);
criterion_main!(benches);
