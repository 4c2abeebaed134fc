//! `--realtime` only paces the loop: the run takes its simulated time on the wall
//! clock and gives the same trajectory as the simulated clock.

use std::time::Instant;

use harness::output::trajectory_csv;
use harness::scenario::Scenario;
use harness::sim::{self, Problems, RunOptions};

#[test]
fn realtime_paces_without_changing_the_result() {
    let scenario = Scenario::builtin("assisted-lambda-a")
        .unwrap()
        .with_override("duration_s", toml::Value::Float(0.6))
        .unwrap()
        .with_override("controller.horizons", toml::Value::String("6,7".into()))
        .unwrap();
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let problems = Problems::new(engine.clone());
    let options = |realtime| RunOptions {
        realtime,
        ..RunOptions::in_process(&engine, 5)
    };
    let simulated = sim::run(&scenario, &problems, &options(false)).unwrap();
    let start = Instant::now();
    let paced = sim::run(&scenario, &problems, &options(true)).unwrap();
    let wall = start.elapsed().as_secs_f64();
    assert!(wall >= 0.6, "a 0.6 s scenario took {wall} s of wall time");
    assert!(simulated.reproducible && !paced.reproducible);
    assert_eq!(trajectory_csv(&simulated), trajectory_csv(&paced));
}
