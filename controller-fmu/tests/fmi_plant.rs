//! The plant FMU's instance through its safe API and through the [`Component`] the ABI
//! drives: the same numbers as the built-in plant, bit for bit; every bad call refused
//! with a message and no change; the choice of plant or controller by the resources.

use std::cell::RefCell;
use std::rc::Rc;

use controller_fmu::fmi::component::{self, Component};
use controller_fmu::fmi::plant::{PlantFmuSpec, PlantInstance};
use controller_fmu::fmi::resource::file_uri;
use controller_fmu::fmi::{FmuSpec, FmuType, InstantiateError, Logger, Phase, Status};
use nalgebra::DVector;
use plant_model::{Plant, PlantConfig, catalog};

type Log = Rc<RefCell<Vec<String>>>;

fn logger() -> (Logger, Log) {
    let log: Log = Rc::default();
    let sink = Rc::clone(&log);
    let logger = Logger::new(
        Some(Box::new(move |_, _, m: &str| {
            sink.borrow_mut().push(m.to_owned())
        })),
        false,
    );
    (logger, log)
}

fn plant(problem: &str) -> (PlantInstance, PlantFmuSpec, Log) {
    let fmu = PlantFmuSpec::catalog(problem).unwrap();
    let (logger, log) = logger();
    let inst = PlantInstance::new(
        "plant",
        FmuType::CoSimulation,
        fmu.guid(),
        fmu.clone(),
        logger,
    )
    .unwrap();
    (inst, fmu, log)
}

fn initialized(problem: &str, x0: &[f64]) -> (PlantInstance, PlantFmuSpec, Log) {
    let (mut inst, fmu, log) = plant(problem);
    assert_eq!(inst.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(inst.enter_initialization_mode(), Status::Ok);
    let vrs: Vec<u32> = (1..=x0.len())
        .map(|i| fmu.vr(&format!("x0[{i}]")).unwrap())
        .collect();
    assert_eq!(inst.set_real(&vrs, x0), Status::Ok);
    assert_eq!(inst.exit_initialization_mode(), Status::Ok);
    (inst, fmu, log)
}

fn read(inst: &PlantInstance, fmu: &PlantFmuSpec, prefix: &str, n: usize) -> Vec<f64> {
    let vrs: Vec<u32> = (1..=n)
        .map(|i| fmu.vr(&format!("{prefix}[{i}]")).unwrap())
        .collect();
    let mut out = vec![f64::NAN; n];
    assert_eq!(inst.get_real(&vrs, &mut out), Status::Ok);
    out
}

#[test]
fn it_is_the_built_in_plant_bit_for_bit() {
    for problem in [
        "ball-and-beam",
        "ball-and-beam-nonlinear",
        "paper-example-model-error",
    ] {
        let spec = catalog::get(problem).unwrap();
        let (n, m, p) = (spec.states(), spec.inputs(), spec.outputs());
        let x0: Vec<f64> = (0..n).map(|i| 0.05 * (i as f64 + 1.0)).collect();
        let (mut inst, fmu, _) = initialized(problem, &x0);
        let mut reference = Plant::new(&spec, &PlantConfig::at(x0.clone())).unwrap();
        let u_vrs: Vec<u32> = (1..=m)
            .map(|j| fmu.vr(&format!("u[{j}]")).unwrap())
            .collect();
        for k in 0..60 {
            // Within the bounds, so that the built-in plant's saturation does nothing.
            let u: Vec<f64> = (0..m)
                .map(|j| spec.u_max[j].min(1.5) * ((k as f64) * 0.37 + j as f64).sin())
                .collect();
            assert_eq!(inst.set_real(&u_vrs, &u), Status::Ok);
            let t = k as f64 * spec.dt_s;
            assert_eq!(
                inst.do_step(t, spec.dt_s, true),
                Status::Ok,
                "{problem} {k}"
            );
            reference.step(&DVector::from_column_slice(&u)).unwrap();
            let want_x: Vec<f64> = reference.state().iter().copied().collect();
            let want_y: Vec<f64> = reference.measure().iter().copied().collect();
            assert_eq!(read(&inst, &fmu, "x", n), want_x, "{problem} sample {k}");
            assert_eq!(read(&inst, &fmu, "y", p), want_y, "{problem} sample {k}");
        }
    }
}

#[test]
fn the_input_is_applied_as_given_not_saturated() {
    let spec = catalog::get("ball-and-beam").unwrap();
    let (mut inst, fmu, _) = initialized("ball-and-beam", &[0.0; 3]);
    let u = fmu.vr("u[1]").unwrap();
    assert_eq!(inst.set_real(&[u], &[25.0]), Status::Ok); // the bound is 10 V
    assert_eq!(inst.do_step(0.0, 0.05, true), Status::Ok);
    let mut reference = Plant::new(&spec, &PlantConfig::at(vec![0.0; 3])).unwrap();
    reference.advance(&DVector::from_element(1, 25.0));
    assert_eq!(
        read(&inst, &fmu, "x", 3),
        reference.state().iter().copied().collect::<Vec<_>>()
    );
}

fn last(log: &Log) -> String {
    log.borrow().last().cloned().unwrap_or_default()
}

#[test]
fn bad_calls_are_refused_with_a_message_and_change_nothing() {
    let (mut inst, fmu, log) = initialized("ball-and-beam", &[0.1, 0.0, 0.0]);
    let (u, x1, x0) = (
        fmu.vr("u[1]").unwrap(),
        fmu.vr("x[1]").unwrap(),
        fmu.vr("x0[1]").unwrap(),
    );
    assert_eq!(inst.set_real(&[u], &[f64::NAN]), Status::Error);
    assert!(
        last(&log).contains("u[1] = NaN is not finite"),
        "{}",
        last(&log)
    );
    assert_eq!(inst.set_real(&[x1], &[1.0]), Status::Error);
    assert!(last(&log).contains("x[1] is an output; it cannot be set"));
    assert_eq!(inst.set_real(&[x0], &[0.2]), Status::Error);
    assert!(last(&log).contains("x0[1] is a fixed parameter"));
    assert_eq!(inst.set_real(&[u, 999], &[1.0, 1.0]), Status::Error);
    assert!(last(&log).contains("unknown value reference 999"));
    assert_eq!(read(&inst, &fmu, "u", 1), vec![0.0]); // not half-applied
    assert_eq!(inst.do_step(0.0, 0.1, true), Status::Error);
    assert!(last(&log).contains("communicationStepSize = 0.1 s must equal"));
    assert_eq!(inst.do_step(0.05, 0.05, true), Status::Error);
    assert!(last(&log).contains("is not the end of the last step"));
    let mut i = [0];
    assert_eq!(inst.get_integer(&[x1], &mut i), Status::Error);
    assert!(last(&log).contains("a Real variable, not Integer"));
    assert_eq!(inst.get_fmu_state(None), Err(Status::Error));
    assert!(last(&log).contains("canGetAndSetFMUstate is false"));
    // Nothing moved: the state is still x0.
    assert_eq!(read(&inst, &fmu, "x", 3), vec![0.1, 0.0, 0.0]);
    assert_eq!(inst.phase(), Phase::StepComplete);
    assert_eq!(inst.do_step(0.0, 0.05, true), Status::Ok);
}

#[test]
fn the_call_sequence_is_checked() {
    let (mut inst, _, log) = plant("ball-and-beam");
    assert_eq!(inst.do_step(0.0, 0.05, true), Status::Error);
    assert!(
        last(&log).contains("illegal call sequence"),
        "{}",
        last(&log)
    );
    assert_eq!(inst.terminate(), Status::Error);
    let (mut done, _, _) = initialized("ball-and-beam", &[0.0; 3]);
    assert_eq!(done.terminate(), Status::Ok);
    assert_eq!(done.do_step(0.0, 0.05, true), Status::Error);
    assert_eq!(done.reset(), Status::Ok);
    assert_eq!(done.phase(), Phase::Instantiated);
}

#[test]
fn a_state_that_leaves_the_numbers_is_the_error_state_never_a_nan_out() {
    // The nonlinear ball and beam under an absurd input: the state overflows.
    let (mut inst, fmu, log) = initialized("ball-and-beam-nonlinear", &[1e150, 0.0, 0.0]);
    let u = fmu.vr("u[1]").unwrap();
    assert_eq!(inst.set_real(&[u], &[1e150]), Status::Ok);
    let mut status = Status::Ok;
    for k in 0..10 {
        status = inst.do_step(k as f64 * 0.05, 0.05, true);
        if status != Status::Ok {
            break;
        }
    }
    assert_eq!(status, Status::Error);
    assert!(last(&log).contains("after the step"), "{}", last(&log));
    assert_eq!(inst.phase(), Phase::Error);
    assert!(read(&inst, &fmu, "x", 3).iter().all(|v| v.is_finite()));
}

#[test]
fn instantiate_refuses_another_guid_and_model_exchange() {
    let fmu = PlantFmuSpec::catalog("ball-and-beam").unwrap();
    let controller = FmuSpec::catalog("ball-and-beam").unwrap();
    assert_ne!(fmu.guid(), controller.guid());
    let (sink, _) = logger();
    let e = PlantInstance::new(
        "p",
        FmuType::CoSimulation,
        controller.guid(),
        fmu.clone(),
        sink,
    )
    .unwrap_err();
    assert!(matches!(e, InstantiateError::Guid { .. }));
    let (sink, _) = logger();
    let guid = fmu.guid().to_owned();
    let e = PlantInstance::new("p", FmuType::ModelExchange, &guid, fmu, sink).unwrap_err();
    assert_eq!(e, InstantiateError::ModelExchange);
}

#[test]
fn the_resources_decide_between_plant_and_controller() {
    let dir = std::env::temp_dir().join(format!("fmi-plant-{}", std::process::id()));
    let plant_dir = dir.join("plant");
    let controller_dir = dir.join("controller");
    let plant = PlantFmuSpec::catalog("ball-and-beam").unwrap();
    let controller = FmuSpec::catalog("ball-and-beam").unwrap();
    let plant_uri = plant.write_resources(&plant_dir).unwrap();
    let controller_uri = controller.write_resources(&controller_dir).unwrap();
    assert_eq!(
        plant_uri,
        file_uri(&std::path::absolute(&plant_dir).unwrap())
    );
    let make = |guid: &str, uri: &str| {
        let (sink, log) = logger();
        (
            component::instantiate("c", FmuType::CoSimulation, guid, Some(uri), sink),
            log,
        )
    };
    // A plant: u[1] is its input (value reference 0) and it steps without a controller's
    // parameters.
    let (made, _) = make(plant.guid(), &plant_uri);
    let mut c: Box<dyn Component> = made.unwrap();
    assert_eq!(c.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(c.enter_initialization_mode(), Status::Ok);
    assert_eq!(c.exit_initialization_mode(), Status::Ok);
    assert_eq!(c.set_real(&[0], &[1.0]), Status::Ok);
    assert_eq!(c.do_step(0.0, 0.05, true), Status::Ok);
    let mut x3 = [0.0];
    assert_eq!(
        c.get_real(&[plant.vr("x[3]").unwrap()], &mut x3),
        Status::Ok
    );
    assert!((x3[0] - 0.022).abs() < 1e-12, "{x3:?}"); // beam angle rate 0.44 V
    // The controller's GUID with the plant's resources: refused, and the other way round.
    let (made, log) = make(controller.guid(), &plant_uri);
    assert!(made.is_none());
    assert!(log.borrow().iter().any(|m| m.contains("does not match")));
    let (made, _) = make(plant.guid(), &controller_uri);
    assert!(made.is_none());
    let (made, _) = make(controller.guid(), &controller_uri);
    assert!(made.is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_description_counts_in_the_singular_for_one() {
    // ball-and-beam: 3 states, 1 input, 2 measured outputs.
    let fmu = PlantFmuSpec::catalog("ball-and-beam").unwrap();
    assert_eq!(
        controller_fmu::fmi::plant::plant_dims(&catalog::get("ball-and-beam").unwrap()),
        "3 states, 1 input, 2 measured outputs"
    );
    let xml = fmu.model_description("Plant");
    assert!(
        xml.contains("(linear; 3 states, 1 input, 2 measured outputs)"),
        "{xml}"
    );
    assert!(!xml.contains("1 inputs"), "{xml}");
}
