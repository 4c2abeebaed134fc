//! The paper's section IV.E example on `paper-example`: from (3.0, 0.15), just inside
//! the region where the MPC is feasible, the LQR leaves the state constraints while the
//! assisted controller (every MPC answer in time) keeps them.

use std::sync::Arc;

use controller_fmu::core::{Arrived, Config, Controller, Mode, Outgoing};
use mpc_function::{Engine, EngineConfig};
use nalgebra::DVector;
use plant_model::{Plant, PlantConfig};

const X0: [f64; 2] = [3.0, 0.15];
const STEPS: usize = 80;

struct Run {
    states: Vec<DVector<f64>>,
    modes: Vec<Mode>,
    horizons: Vec<u32>,
}

/// Every outgoing request answered at once by the function in process.
fn answer(engine: &Engine, outgoing: Vec<Outgoing>) -> Vec<Arrived> {
    outgoing
        .into_iter()
        .map(|o| Arrived {
            node: o.node,
            response: engine.solve(&o.request).expect("a valid request"),
        })
        .collect()
}

fn run(engine: &Engine, cloud: bool) -> Run {
    let design = engine
        .design("paper-example")
        .expect("paper-example is in the catalog");
    let config = Config {
        cloud,
        horizons: (1..=12).collect(),
        ..Config::new("paper-example")
    };
    let mut controller = Controller::new(Arc::clone(&design), config).unwrap();
    let mut plant = Plant::new(&design.spec, &PlantConfig::at(X0.to_vec())).unwrap();
    let mut states = vec![plant.state().clone()];
    let mut modes = Vec::new();
    let mut horizons = Vec::new();
    for _ in 0..STEPS {
        let y = plant.measure();
        // u_k was decided one sample ago; it is applied while the cloud works on u_{k+1}.
        let u_k = DVector::from_column_slice(&controller.output().u);
        let outgoing = controller.begin_step(y.as_slice(), 0.0).unwrap();
        let output = controller.finish_step(answer(engine, outgoing));
        modes.push(output.mode);
        horizons.push(output.horizon);
        plant.step(&u_k).unwrap();
        states.push(plant.state().clone());
    }
    Run {
        states,
        modes,
        horizons,
    }
}

/// Largest violation of the state bounds along a run (0 when within them).
fn worst_violation(engine: &Engine, states: &[DVector<f64>]) -> f64 {
    let spec = &engine.design("paper-example").unwrap().spec;
    states
        .iter()
        .flat_map(|x| {
            (0..x.len()).map(move |i| (x[i] - spec.x_max[i]).max(spec.x_min[i] - x[i]).max(0.0))
        })
        .fold(0.0, f64::max)
}

#[test]
fn assisted_controller_keeps_the_constraints_where_the_lqr_violates_them() {
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();

    let lqr = run(&engine, false);
    let lqr_violation = worst_violation(&engine, &lqr.states);
    assert!(
        lqr_violation > 0.01,
        "the LQR from {X0:?} was expected to leave the constraints; worst violation {lqr_violation}"
    );
    assert!(lqr.modes.iter().all(|&m| m == Mode::Local));

    let assisted = run(&engine, true);
    let violation = worst_violation(&engine, &assisted.states);
    assert!(
        violation < 1e-6,
        "assisted controller violated the constraints by {violation}"
    );
    // Every sample after the first had an answer.
    let assisted_samples = assisted
        .modes
        .iter()
        .filter(|&&m| m == Mode::Assisted)
        .count();
    assert_eq!(assisted_samples, STEPS, "modes {:?}", assisted.modes);
    // The shortest feasible horizon shrinks as the state nears the terminal set.
    assert!(assisted.horizons[0] > 1, "horizons {:?}", assisted.horizons);
    assert!(
        assisted.horizons.windows(2).all(|w| w[1] <= w[0]),
        "horizons {:?}",
        assisted.horizons
    );
    assert_eq!(*assisted.horizons.last().unwrap(), 1);
    // And it regulates to the origin.
    let last = assisted.states.last().unwrap();
    assert!(last.norm() < 1e-2, "final state {last}");
}

/// A problem the function has not loaded (the FMU's `problem` given as a spec file):
/// with `inline_spec` the requests carry the spec itself, without its plant section,
/// and the answers are used as those for a named problem are.
#[test]
fn an_inline_spec_is_solved_by_a_function_that_has_not_loaded_it() {
    let engine = Engine::empty(EngineConfig::default()).unwrap();
    let mut spec = plant_model::catalog::get("paper-example-model-error").unwrap();
    spec.name = "my-plant".into();
    let design = Arc::new(plant_model::Design::new(spec).unwrap());
    let config = Config {
        cloud: true,
        horizons: vec![8, 9, 10],
        inline_spec: true,
        ..Config::new("my-plant")
    };
    let mut controller = Controller::new(Arc::clone(&design), config.clone()).unwrap();
    let outgoing = controller.begin_step(&X0, 0.0).unwrap();
    assert_eq!(outgoing.len(), 3);
    for o in &outgoing {
        assert_eq!(o.request.problem, None);
        let spec = o.request.spec.as_ref().expect("spec sent inline");
        assert_eq!(spec["name"], "my-plant");
        assert!(
            spec.get("plant").is_none_or(serde_json::Value::is_null),
            "{spec}"
        );
    }
    let output = controller.finish_step(answer(&engine, outgoing));
    // The request is for the prediction A x0 (u = 0 before the first answer), which is
    // feasible from N = 8.
    assert_eq!((output.mode, output.horizon), (Mode::Assisted, 8));
    assert!(output.u[0].abs() <= 1.75, "{:?}", output.u);

    // The function answers with the spec's name, so the two must agree.
    let err = Controller::new(
        design,
        Config {
            problem_name: "other".into(),
            ..config
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("problem_name"), "{err}");
}
