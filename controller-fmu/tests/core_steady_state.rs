//! A nonlinear spec without a robust terminal set drives the process to the model's own
//! steady state (`plant_model::steady`): the four tanks with their square-root outflows
//! settle with the first level exactly at its set-point, in local and in assisted mode.
//! (With the linearization's equilibrium as the target, the exact plant settled off it.)

use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller, Mode, Outgoing};
use mpc_function::{Engine, EngineConfig};
use nalgebra::DVector;
use plant_model::{Design, Plant, PlantConfig, ProblemSpec};

fn four_tanks() -> Arc<Design> {
    let spec = ProblemSpec::from_path(std::path::Path::new(
        "../tests/python/specs/quad-tank-nonlinear.toml",
    ))
    .unwrap();
    let mut raw = spec.to_raw();
    raw.terminal = Some("none".into());
    Arc::new(Design::new(ProblemSpec::from_raw(&raw).unwrap()).unwrap())
}

fn answer(engine: &Engine, outgoing: Vec<Outgoing>) -> Vec<Arrived> {
    outgoing
        .into_iter()
        .map(|o| Arrived {
            node: o.node,
            // Without the deadline: a loaded machine must not skip horizons here.
            response: engine
                .solve(&mpc_protocol::SolveRequest {
                    deadline_ms: None,
                    ..o.request
                })
                .expect("a valid request"),
        })
        .collect()
}

/// The level h1 after `samples` samples toward the set-point `r`, the worst bound
/// violation on the way, and the share of samples in assisted mode.
fn settle(design: &Arc<Design>, cloud: bool, r: f64, samples: usize) -> (DVector<f64>, f64, f64) {
    let engine = Engine::empty(EngineConfig::default()).unwrap();
    let config = Config {
        cloud,
        horizons: vec![10],
        inline_spec: true,
        ..Config::new("quad-tank-nonlinear")
    };
    let mut controller = Controller::new(Arc::clone(design), config).unwrap();
    let mut plant = Plant::new(&design.spec, &PlantConfig::at(vec![0.0; 4])).unwrap();
    let (mut worst, mut assisted) = (0.0f64, 0usize);
    for _ in 0..samples {
        let y = plant.measure();
        let u_k = DVector::from_column_slice(&controller.output().u);
        let outgoing = controller.begin_step(y.as_slice(), r).unwrap();
        let output = controller.finish_step(answer(&engine, outgoing));
        assisted += usize::from(output.mode == Mode::Assisted);
        plant.step(&u_k).unwrap();
        let x = plant.state();
        for i in 0..4 {
            worst = worst
                .max(x[i] - design.spec.x_max[i])
                .max(design.spec.x_min[i] - x[i]);
        }
    }
    (
        plant.state().clone(),
        worst,
        assisted as f64 / samples as f64,
    )
}

#[test]
fn the_four_tanks_settle_exactly_at_the_set_point_in_both_modes() {
    let design = four_tanks();
    assert!(design.exact_targets());
    let r = 0.8;
    let target = design.setpoint_equilibrium(r).unwrap();
    let linear = design.equilibrium_for_first_state(r).unwrap();
    // The two targets differ by more than the tolerance asserted below.
    assert!(
        (&target.x - &linear.x).amax() > 1e-3,
        "{} {}",
        target.x,
        linear.x
    );
    for cloud in [false, true] {
        let (x, worst, assisted) = settle(&design, cloud, r, 1500);
        assert!(
            (x[0] - r).abs() < 1e-6,
            "cloud {cloud}: h1 = {} for r = {r}",
            x[0]
        );
        assert!(
            (&x - &target.x).amax() < 1e-6,
            "cloud {cloud}: {x} vs {}",
            target.x
        );
        assert!(worst <= 1e-9, "cloud {cloud}: a bound left by {worst}");
        if cloud {
            assert!(assisted > 0.9, "assisted {assisted}");
        }
    }
}
