//! Same seed, same bytes; another seed, other random draws.

use harness::output::{invocations_csv, trajectory_csv};
use harness::scenario::Scenario;
use harness::sim::{self, Problems, RunOptions};

struct Env {
    problems: Problems,
    options: RunOptions,
}

fn env() -> Env {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    Env {
        options: RunOptions::in_process(&engine, 1),
        problems: Problems::new(engine),
    }
}

/// A built-in scenario cut to `duration_s` (the debug build's solver is slow).
fn scenario(name: &str, duration_s: f64) -> Scenario {
    Scenario::builtin(name)
        .unwrap()
        .with_override("duration_s", toml::Value::Float(duration_s))
        .unwrap()
}

fn csvs(env: &Env, s: &Scenario, seed: u64) -> (String, String) {
    let options = env.options.with_seed(seed);
    let run = sim::run(s, &env.problems, &options).unwrap();
    assert!(run.reproducible);
    (trajectory_csv(&run), invocations_csv(&run))
}

#[test]
fn same_seed_gives_byte_identical_csvs() {
    let env = env();
    for (name, secs) in [
        ("assisted-badnet-b", 12.0),
        ("assisted-badnet-b-edge", 4.0),
        ("assisted-lambda-a", 1.5),
    ] {
        let s = scenario(name, secs);
        let a = csvs(&env, &s, 7);
        let b = csvs(&env, &s, 7);
        assert_eq!(
            a.0, b.0,
            "{name}: trajectory differs between two runs with seed 7"
        );
        assert_eq!(
            a.1, b.1,
            "{name}: invocations differ between two runs with seed 7"
        );
    }
}

#[test]
fn another_seed_changes_the_random_latency_scenarios() {
    let env = env();
    // Distribution B: most invocations are lost, which ones depends on the draws, and so
    // does the trajectory.
    let s = scenario("assisted-badnet-b", 12.0);
    let (traj1, inv1) = csvs(&env, &s, 1);
    let (traj2, inv2) = csvs(&env, &s, 2);
    assert_ne!(
        inv1, inv2,
        "badnet-b: the latency draws did not change with the seed"
    );
    assert_ne!(
        traj1, traj2,
        "badnet-b: the trajectory did not change with the seed"
    );
    // Distribution A: the drawn latencies change.
    let s = scenario("assisted-lambda-a", 1.0);
    assert_ne!(csvs(&env, &s, 1).1, csvs(&env, &s, 2).1);
    // Nothing random in a scenario without delay: the seed changes nothing.
    let s = scenario("assisted-shortest", 1.0);
    assert_eq!(csvs(&env, &s, 1), csvs(&env, &s, 2));
}

#[test]
fn adding_a_fault_does_not_shift_the_latency_stream() {
    // One stream per purpose: with request loss added, the surviving invocations see the
    // same latencies as before.
    let env = env();
    let s = scenario("assisted-badnet-b", 1.0);
    let lossy = s
        .with_override("cloud.request_loss", toml::Value::Float(0.3))
        .unwrap();
    let options = env.options.with_seed(3);
    let a = sim::run(&s, &env.problems, &options).unwrap();
    let b = sim::run(&lossy, &env.problems, &options).unwrap();
    // The first sample's requests are identical in both runs, so are their latencies.
    let first = |r: &harness::results::RunResult| -> Vec<f64> {
        r.invocations
            .iter()
            .filter(|i| i.seq == 1)
            .map(|i| i.latency_ms)
            .collect()
    };
    assert_eq!(first(&a), first(&b));
    assert!(
        b.invocations
            .iter()
            .any(|i| i.fate == sim::Fate::LostRequest)
    );
}
