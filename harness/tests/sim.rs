//! The simulator's timing rules on small scenarios: the acceptance window, fan-out,
//! connection-loss windows, packet loss, cold starts and the edge node.

use std::path::Path;
use std::sync::Arc;

use controller_fmu::core::{Mode, Node};
use harness::backend::{Backend, InProcess};
use harness::results::RunResult;
use harness::scenario::Scenario;
use harness::sim::{self, Fate, Problems, RunOptions};

fn run(text: &str) -> RunResult {
    let scenario = Scenario::from_toml(text, "test", Path::new(".")).unwrap();
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let options = RunOptions::in_process(&engine, 1);
    sim::run(&scenario, &Problems::new(engine), &options).unwrap()
}

fn scenario(controller: &str, nodes: &str) -> String {
    format!(
        "name = \"t\"\nproblem = \"ball-and-beam\"\nduration_s = 1.0\n[reference]\nsteps = [{{ t_s = 0.2, value = 0.3 }}]\n[controller]\n{controller}\n{nodes}\n"
    )
}

#[test]
fn a_response_at_exactly_the_period_counts_and_one_later_does_not() {
    let on_time = run(&scenario(
        "horizons = \"6\"",
        "[cloud]\nlatency = { kind = \"fixed\", ms = 50.0 }\nexec = { kind = \"fixed\", ms = 0.0 }",
    ));
    assert!(
        on_time
            .invocations
            .iter()
            .all(|i| i.fate == Fate::Delivered)
    );
    // Sample 0 is local, every later one assisted.
    assert!(on_time.rows[1..].iter().all(|r| r.mode == Mode::Assisted));
    let late = run(&scenario(
        "horizons = \"6\"",
        "[cloud]\nlatency = { kind = \"fixed\", ms = 49.0 }\nexec = { kind = \"fixed\", ms = 1.001 }",
    ));
    assert!(late.invocations.iter().all(|i| i.fate == Fate::Late));
    assert!(late.rows.iter().all(|r| r.mode == Mode::Local));
    // A window shorter than the period.
    let short = run(&scenario(
        "horizons = \"6\"",
        "[timing]\naccept_ms = 30.0\n[cloud]\nlatency = { kind = \"fixed\", ms = 31.0 }\nexec = { kind = \"fixed\", ms = 0.0 }",
    ));
    assert!(short.invocations.iter().all(|i| i.fate == Fate::Late));
}

#[test]
fn the_paper_execution_time_decides_which_horizons_arrive() {
    // 46 ms of network leave 4 ms: N = 6 arrives unless its solve took more than 13
    // iterations (6 x 13 / 20 ms), N = 22 not after more than 3 (22 x 4 / 20 ms).
    let r = run(&scenario(
        "horizons = \"6,22\"",
        "[cloud]\nlatency = { kind = \"fixed\", ms = 46.0 }\nexec = { kind = \"paper\" }",
    ));
    for inv in &r.invocations {
        let h = &inv.horizons[0];
        let exec = inv.exec_ms.unwrap();
        assert!((exec - f64::from(h.iterations) * f64::from(h.horizon) / 20.0).abs() < 1e-12);
        let want = if 46.0 + exec <= 50.0 {
            Fate::Delivered
        } else {
            Fate::Late
        };
        assert_eq!(inv.fate, want, "{inv:?}");
    }
    assert!(
        r.invocations
            .iter()
            .any(|i| i.horizons[0].horizon == 6 && i.fate == Fate::Delivered)
    );
    assert!(
        r.invocations
            .iter()
            .any(|i| i.horizons[0].horizon == 22 && i.fate == Fate::Late)
    );
}

#[test]
fn per_horizon_fanout_draws_per_invocation_and_batch_once() {
    let nodes = "[cloud]\nlatency = { kind = \"lognormal\", offset_ms = 5.0, mu = 1.0, sigma = 0.5 }\nexec = { kind = \"paper\" }";
    let per = run(&scenario(
        "horizons = \"6-9\"\nfanout = \"per-horizon\"",
        nodes,
    ));
    let batch = run(&scenario("horizons = \"6-9\"\nfanout = \"batch\"", nodes));
    // 20 samples send (the last one does not), 4 invocations each, or 1.
    assert_eq!(per.invocations.len(), 20 * 4);
    assert_eq!(batch.invocations.len(), 20);
    let first: Vec<f64> = per
        .invocations
        .iter()
        .filter(|i| i.seq == 1)
        .map(|i| i.latency_ms)
        .collect();
    assert!(
        first.windows(2).all(|w| w[0] != w[1]),
        "one draw per horizon: {first:?}"
    );
    for inv in &batch.invocations {
        assert_eq!(inv.horizons.len(), 4);
        // The parallel solve takes as long as its slowest horizon.
        let slowest = inv.horizons.iter().map(|h| h.exec_ms).fold(0.0, f64::max);
        assert_eq!(inv.exec_ms, Some(slowest));
    }
}

#[test]
fn outages_requests_and_responses_are_lost_and_counted() {
    let r = run(&scenario(
        "horizons = \"6\"",
        "[cloud]\nlatency = { kind = \"fixed\", ms = 10.0 }\nexec = { kind = \"fixed\", ms = 0.0 }\noutages = [{ start_s = 0.3, end_s = 0.6 }]",
    ));
    for inv in &r.invocations {
        let inside = inv.depart_s >= 0.3 - 1e-9 && inv.depart_s < 0.6 - 1e-9;
        assert_eq!(inv.fate == Fate::LostOutage, inside, "{inv:?}");
    }
    // Samples 7..12 get no answer: transition on the stored plan, then local.
    let modes: Vec<Mode> = r.rows.iter().map(|r| r.mode).collect();
    assert!(
        modes[7..13].iter().all(|m| *m != Mode::Assisted),
        "{modes:?}"
    );
    assert_eq!(modes[7], Mode::Transition);
    assert_eq!(modes[14], Mode::Assisted);

    let lossy = run(&scenario(
        "horizons = \"6\"",
        "[cloud]\nrequest_loss = 0.3\nresponse_loss = 0.3\ncold_start = { probability = 0.3, extra_ms = 100.0 }",
    ));
    let count = |f: Fate| lossy.invocations.iter().filter(|i| i.fate == f).count();
    assert!(count(Fate::LostRequest) > 0 && count(Fate::LostResponse) > 0);
    // A cold start of 100 ms makes an otherwise delivered answer late.
    for inv in lossy.invocations.iter().filter(|i| i.cold_start) {
        assert!(inv.latency_ms >= 100.0);
        assert_ne!(inv.fate, Fate::Delivered);
    }
}

#[test]
fn the_edge_gets_one_invocation_per_sample() {
    let r = run(&scenario(
        "horizons = \"6-10\"",
        "[cloud]\nlatency = { kind = \"fixed\", ms = 200.0 }\n[edge]\nlatency = { kind = \"fixed\", ms = 20.0 }",
    ));
    let edge: Vec<_> = r
        .invocations
        .iter()
        .filter(|i| i.node == Node::Edge)
        .collect();
    assert_eq!(edge.len(), 20);
    assert!(edge.iter().all(|i| i.horizons.len() == 1));
    // The cloud never answers in time, the edge does: the loop stays assisted.
    assert!(
        r.invocations
            .iter()
            .filter(|i| i.node == Node::Cloud)
            .all(|i| i.fate == Fate::Late)
    );
    assert!(r.rows[2..].iter().all(|row| row.mode == Mode::Assisted));
    assert!(r.controller_stats.edge_used > 15);
}

#[test]
fn a_window_longer_than_the_period_is_rejected() {
    let scenario = Scenario::from_toml(
        &scenario("horizons = \"6\"", "[timing]\naccept_ms = 60.0\n[cloud]\n"),
        "t",
        Path::new("."),
    )
    .unwrap();
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let function: Arc<dyn Backend> = Arc::new(InProcess::new(engine.clone()));
    let e = sim::run(
        &scenario,
        &Problems::new(engine),
        &RunOptions {
            seed: 1,
            realtime: false,
            cloud: Arc::clone(&function),
            edge: function,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("timing.accept_ms"), "{e}");
}
