//! The figures ARCHITECTURE states for the gradual shift's `τ` ("Gradual shift"), from
//! the simulation of the bench that prints them (`benches/gradual_shift.rs`: the
//! paper's section IV.E case, `paper-example-model-error` from (3.0, 0.15), cloud lost after the first
//! answer, N = 10). They are design figures of a deterministic simulation, not timings,
//! so each is asserted within half a unit of the last digit stated.

#[path = "../benches/gradual_shift.rs"]
#[allow(dead_code)] // its `main` prints the table; this test uses its simulation
mod bench;

use bench::{Case, distance, run};
use controller_fmu::core::GradualConfig;
use mpc_function::{Engine, EngineConfig};

/// `value` is `stated` to its last digit (`unit` that digit's place).
fn assert_stated(what: &str, value: f64, stated: f64, unit: f64) {
    assert!(
        (value - stated).abs() <= unit / 2.0,
        "{what}: {value} where ARCHITECTURE states {stated}; the default tau = 32 \
         was chosen on these figures: re-measure (cargo bench -p controller-fmu \
         --bench gradual_shift) and update the text, or the default"
    );
}

#[test]
fn the_gradual_shift_figures_architecture_states_hold() {
    let engine = Engine::with_catalog(EngineConfig::default()).expect("engine");
    let case = Case {
        problem: "paper-example-model-error",
        input_disturbance: 0.0,
    };
    let lqr = run(&engine, case, &[1], GradualConfig::default(), false, |_| {
        false
    });
    let closed = run(&engine, case, &[10], GradualConfig::default(), true, |_| {
        true
    });
    let lost = |gradual| run(&engine, case, &[10], gradual, true, |k| k == 0);
    let tau = |t| {
        lost(GradualConfig {
            time_constant_samples: t,
        })
    };

    assert_eq!(GradualConfig::default().time_constant_samples, 32.0);
    assert_stated("LQR alone, bound excess", lqr.violation, 0.18, 0.01);
    let open = lost(GradualConfig::OPEN_LOOP);
    assert!(
        open.violation <= 0.0,
        "open loop leaves the bounds by {}",
        open.violation
    );
    let drift = distance(&open.states, &closed.states);
    assert_stated("open loop, drift from the closed loop", drift, 0.33, 0.01);
    let default = tau(32.0);
    assert!(
        default.violation <= 0.0,
        "tau = 32 leaves the bounds by {}",
        default.violation
    );
    // 0.0801 (printed by the bench): "within 0.08" is the rounded figure, not a bound.
    let drift = distance(&default.states, &closed.states);
    assert_stated("tau = 32, drift from the closed loop", drift, 0.08, 0.01);
    assert_stated("tau = 4, bound excess", tau(4.0).violation, 0.087, 0.001);
    assert_stated("tau = 8, bound excess", tau(8.0).violation, 0.057, 0.001);
    // tau = 16 keeps the bounds too (margin 0.0017) and drifts less.
    let sixteen = tau(16.0);
    assert!(
        sixteen.violation <= 0.0,
        "tau = 16 leaves the bounds by {}",
        sixteen.violation
    );
    let drift = distance(&sixteen.states, &closed.states);
    assert_stated("tau = 16, drift from the closed loop", drift, 0.03, 0.01);
}
