//! The controller on `ball-and-beam`, measured through C (ball position and beam angle
//! only): the observer converges and the local mode tracks set-point steps.

use std::sync::Arc;

use controller_fmu::core::{Config, Controller, Mode};
use nalgebra::DVector;
use plant_model::{Design, Plant, PlantConfig, catalog};

fn design() -> Arc<Design> {
    Arc::new(Design::new(catalog::get("ball-and-beam").unwrap()).unwrap())
}

/// Runs the local controller against the plant; returns (estimation errors
/// |x̂_{k+1} - x_{k+1}|, true states).
fn run(
    controller: &mut Controller,
    plant: &mut Plant,
    steps: usize,
    r: impl Fn(usize) -> f64,
) -> (Vec<f64>, Vec<DVector<f64>>) {
    let mut errors = Vec::new();
    let mut states = Vec::new();
    for k in 0..steps {
        let y = plant.measure();
        let u_k = DVector::from_column_slice(&controller.output().u);
        assert!(
            controller
                .begin_step(y.as_slice(), r(k))
                .unwrap()
                .is_empty()
        );
        let x_hat_next = DVector::from_column_slice(&controller.finish_step(Vec::new()).x_hat);
        plant.step(&u_k).unwrap();
        errors.push((x_hat_next - plant.state()).norm());
        states.push(plant.state().clone());
    }
    (errors, states)
}

#[test]
fn observer_recovers_the_unmeasured_velocity() {
    let d = design();
    assert!(d.spec.c.nrows() == 2 && d.spec.c.ncols() == 3);
    let mut controller = Controller::new(Arc::clone(&d), Config::new("ball-and-beam")).unwrap();
    assert!(controller.observer_error_radius() < 0.5);
    // The ball rolls at 0.3 m/s; the first estimate knows only position and angle.
    let mut plant = Plant::new(&d.spec, &PlantConfig::at(vec![0.1, 0.3, -0.02])).unwrap();
    let (errors, states) = run(&mut controller, &mut plant, 80, |_| 0.0);
    assert!(
        errors[0] > 0.1,
        "the first prediction cannot know the velocity: {}",
        errors[0]
    );
    assert!(errors[10] < 1e-3, "after 10 samples: {}", errors[10]);
    assert!(
        errors[40..].iter().all(|&e| e < 1e-9),
        "{:?}",
        &errors[40..]
    );
    // And the closed loop (on the estimate) regulates the ball.
    assert!(states.iter().all(|x| x[0].abs() <= 0.55));
    assert!(
        states.last().unwrap().norm() < 1e-2,
        "{}",
        states.last().unwrap()
    );
}

#[test]
fn observer_error_stays_small_under_sensor_noise() {
    let d = design();
    let mut controller = Controller::new(Arc::clone(&d), Config::new("ball-and-beam")).unwrap();
    let mut plant = Plant::new(
        &d.spec,
        &PlantConfig {
            noise_std: vec![1e-3, 1e-3],
            seed: 7,
            ..PlantConfig::at(vec![0.2, 0.0, 0.0])
        },
    )
    .unwrap();
    let (errors, states) = run(&mut controller, &mut plant, 200, |_| 0.0);
    // 1 mm of sensor noise: the estimate stays within centimetres (the velocity error
    // dominates), and the ball stays near the set-point.
    let worst = errors[20..].iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.1, "worst estimation error {worst}");
    assert!(states[100..].iter().all(|x| x[0].abs() < 0.02));
}

#[test]
fn local_mode_with_setpoint_limit_tracks_steps_within_the_beam() {
    let d = design();
    let config = Config {
        setpoint_limit: 0.4,
        ..Config::new("ball-and-beam")
    };
    let mut controller = Controller::new(Arc::clone(&d), config).unwrap();
    let mut plant = Plant::new(&d.spec, &PlantConfig::at(vec![0.0, 0.0, 0.0])).unwrap();
    // The paper's schedule at 20 Hz: +0.52 at 0.5 s, -0.52 at 4 s, +0.52 at 6.5 s.
    let r = |k: usize| match k {
        0..10 => 0.0,
        10..80 => 0.52,
        80..130 => -0.52,
        _ => 0.52,
    };
    let (_, states) = run(&mut controller, &mut plant, 200, r);
    let worst = states.iter().map(|x| x[0].abs()).fold(0.0, f64::max);
    assert!(worst <= 0.55, "ball reached {worst}");
    assert!(
        (states[79][0] - 0.52).abs() < 0.02,
        "at 4 s: {}",
        states[79][0]
    );
    assert!(
        (states[129][0] + 0.52).abs() < 0.05,
        "at 6.5 s: {}",
        states[129][0]
    );
    assert!(controller.stats().local == 200);
    assert_eq!(controller.output().mode, Mode::Local);
}
