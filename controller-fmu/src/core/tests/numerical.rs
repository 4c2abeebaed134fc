//! Numbers that are not finite although every input is: an estimate that overflows, a
//! model that is not finite at a finite state, an LQR input that overflows, a transition
//! whose next state is not finite. Never a silent input, never a non-finite one.

use super::*;

/// Everything a refused `begin_step` must leave as it was.
fn snapshot(c: &Controller) -> (Output, u64, Option<DVector<f64>>, Option<Plan>, Stats) {
    (
        c.output().clone(),
        c.next_seq,
        c.x_prior.clone(),
        c.plan.clone(),
        *c.stats(),
    )
}

/// `begin_step(y, 0)` must fail with a [`StepError::Numerical`] whose message starts
/// with `start`, and change nothing but the error counter; a `finish_step` after it
/// changes nothing either.
fn refused(c: &mut Controller, y: &[f64], start: &str) -> String {
    let (output, seq, prior, plan, stats) = snapshot(c);
    let err = c.begin_step(y, 0.0).unwrap_err();
    let message = err.to_string();
    assert!(err.is_failure(), "{err:?}");
    assert!(matches!(err, StepError::Numerical(_)), "{err:?}");
    assert!(
        message.starts_with(start),
        "{message}\nshould start with\n{start}"
    );
    assert_eq!(c.stats().step_errors, stats.step_errors + 1);
    assert_eq!(c.finish_step(Vec::new()), &output);
    let mut stats_after = stats;
    stats_after.step_errors += 1;
    assert_eq!(
        (c.next_seq, &c.x_prior, &c.plan, *c.stats()),
        (seq, &prior, &plan, stats_after)
    );
    assert!(c.pending.is_none() && c.failure().is_none());
    message
}

fn ball(name: &str) -> Controller {
    Controller::new(design(name), Config::new(name)).unwrap()
}

#[test]
fn a_measurement_of_1e308_is_an_error_never_the_silent_zero_it_was() {
    // The ball and beam (Kalman observer): the estimate of y = 1e308 is finite, but
    // K x̂ is not (it was NaN, and the output silently stayed u = 0 with mode 0).
    let mut c = ball("ball-and-beam");
    let message = refused(
        &mut c,
        &[1e308, 1e308],
        "the LQR input u_r - K (x_hat - x_r) is not finite at the predicted state x_hat = \
         [9.912440625e307, -3.502375000000002e307, 1.0000000000000002e308] (set-point 0.0): \
         u = [NaN]",
    );
    assert_eq!(message.matches("NaN").count(), 1, "{message}");
    // The same after some ordinary samples: the output stays the last one decided.
    for _ in 0..3 {
        c.begin_step(&[0.2, 0.01], 0.0).unwrap();
        c.finish_step(Vec::new());
    }
    assert_ne!(c.output().u, vec![0.0]);
    // With a prior the correction overflows first.
    refused(
        &mut c,
        &[1e308, 1e308],
        "the state estimate is not finite after the measurement y = [1e308, 1e308]: x_hat = [",
    );
    // Every state measured (identity observer): the prediction A x̂ overflows.
    let mut paper = paper(|_| {});
    refused(
        &mut paper,
        &[1e308, 1e308],
        "the model is not finite at x = [1e308, 1e308], u = [0.0] (the prediction): \
         A x + B u overflows to [inf, 8.987999999999999e307]",
    );
    // The nonlinear ball and beam.
    refused(
        &mut ball("ball-and-beam-nonlinear"),
        &[1e308, 1e308],
        "the LQR input u_r - K (x_hat - x_r) is not finite at the predicted state x_hat = [1e308, ",
    );
}

#[test]
fn a_measurement_of_f64_max_overflows_the_estimate_itself() {
    // C⁺ has an entry of 1 + 2^-52: C⁺ y overflows.
    for name in ["ball-and-beam", "ball-and-beam-nonlinear"] {
        refused(
            &mut ball(name),
            &[f64::MAX, f64::MAX],
            "the state estimate is not finite after the measurement \
             y = [1.7976931348623157e308, 1.7976931348623157e308]: \
             x_hat = [1.7976931348623157e308, -3.991680619069439e292, inf]",
        );
    }
    refused(
        &mut paper(|_| {}),
        &[f64::MAX, f64::MAX],
        "the model is not finite at x = [1.7976931348623157e308, 1.7976931348623157e308], \
         u = [0.0] (the prediction): A x + B u overflows to [inf, ",
    );
}

#[test]
fn an_estimate_that_overflows_after_some_samples_is_an_error_at_that_sample() {
    // A measurement that doubles every sample: accepted while every number is finite
    // (the inputs saturated), refused at the first sample where one is not.
    let mut c = ball("ball-and-beam");
    let d = design("ball-and-beam");
    let mut failed_at = None;
    for k in 0..100 {
        let y = [1e300 * 2f64.powi(k), 0.0];
        match c.begin_step(&y, 0.0) {
            Ok(_) => {
                let out = c.finish_step(Vec::new());
                assert!(d.input_admissible(&vec(&out.u), 0.0), "{out:?}");
                assert!(out.x_hat.iter().all(|v| v.is_finite()), "{out:?}");
            }
            Err(e) => {
                assert!(e.is_failure(), "{e}");
                assert!(
                    e.to_string().starts_with(
                        "the LQR input u_r - K (x_hat - x_r) is not finite at the predicted state"
                    ),
                    "{e}"
                );
                failed_at = Some(k);
                break;
            }
        }
    }
    // 2^21 · 1e300 ≈ 2.1e306; |K x̂| passes f64::MAX first (K_1 = -31).
    assert_eq!(failed_at, Some(21));
    assert_eq!(c.stats().steps, 21);
    // The observer's correction itself: a prior of 5e306 and a measurement of
    // -f64::MAX make the innovation -inf.
    let mut c = ball("ball-and-beam");
    for _ in 0..3 {
        c.begin_step(&[5e306, 0.0], 0.0).unwrap();
        assert_eq!(c.finish_step(Vec::new()).u, vec![10.0]);
    }
    refused(
        &mut c,
        &[-f64::MAX, 0.0],
        "the state estimate is not finite after the measurement \
         y = [-1.7976931348623157e308, 0.0]: x_hat = [-inf, -inf, inf]",
    );
    // The nonlinear model overflows at a finite estimate: its message says so.
    let mut c = ball("ball-and-beam-nonlinear");
    c.begin_step(&[5e306, 0.0], 0.0).unwrap();
    c.finish_step(Vec::new());
    refused(
        &mut c,
        &[5e306, 0.0],
        "the model is not finite at x = [5e306, 0.0, 0.0], u = [10.0] (the prediction): \
         one sample of its integrator gives [inf, inf, ",
    );
}

/// The nonlinear ball and beam with a term that is 0 where it is defined and NaN where
/// it is not (`|r| > 0.1`), the whole state measured.
fn nan_beam() -> Arc<Design> {
    static NAN_BEAM: OnceLock<Arc<Design>> = OnceLock::new();
    NAN_BEAM
        .get_or_init(|| {
            let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
            raw.name = "nan-beam".into();
            raw.dynamics.as_mut().unwrap().f[1] =
                "5/7*(r*(0.44*V)^2 - g*sin(a)) + 0*sqrt(0.01 - r^2)".into();
            raw.c = Some(plant_model::spec::RawMatrix::Rows(vec![
                vec![1.0, 0.0, 0.0],
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 1.0],
            ]));
            raw.output_names = None;
            // The interval enclosure of sqrt over the state box is not finite: no robust
            // terminal set.
            raw.terminal = Some("none".into());
            let spec = plant_model::ProblemSpec::from_raw(&raw).unwrap();
            Arc::new(Design::new(spec).unwrap())
        })
        .clone()
}

fn nan_beam_controller() -> Controller {
    let config = Config {
        cloud: true,
        horizons: vec![5],
        ..Config::new("nan-beam")
    };
    Controller::new(nan_beam(), config).unwrap()
}

#[test]
fn a_model_that_is_nan_at_a_finite_state_is_named_not_called_an_overflow() {
    let mut c = nan_beam_controller();
    let message = refused(
        &mut c,
        &[0.3, 0.0, 0.0],
        "the model is not finite at x = [0.3, 0.0, 0.0], u = [0.0] (the prediction): \
         one sample of its integrator gives [NaN, NaN, 0.0]",
    );
    assert!(!message.contains("overflow"), "{message}");
    // Where the term is defined the controller runs.
    c.begin_step(&[0.05, 0.0, 0.0], 0.0).unwrap();
    let out = c.finish_step(Vec::new());
    assert_eq!(out.mode, Mode::Local);
    assert!(out.u[0].is_finite());
}

#[test]
fn a_plan_under_which_the_model_is_not_finite_is_discarded_naming_where() {
    let d = nan_beam();
    let mut c = nan_beam_controller();
    // From r = 0 at 1 m/s the ball passes r = 0.1 in the plan's second sample.
    let out = c.begin_step(&[0.0, 1.0, 0.0], 0.0).unwrap();
    let mut plan = honest(&d, &out[0].request.state, &[0.0; 5]);
    assert!(plan.states.as_ref().unwrap()[2].iter().any(|v| v.is_nan()));
    // Finite claimed states (NaN would be refused as malformed before the roll-out).
    edit_rows(plan.states.as_mut().unwrap(), |rows| {
        for v in rows.iter_mut().flatten() {
            if v.is_nan() {
                *v = 0.0;
            }
        }
    });
    let mut arrived = answer(&d, &out[0]);
    arrived.response.results = vec![plan];
    let output = c.finish_step(vec![arrived]).clone();
    assert_eq!(output.mode, Mode::Local);
    assert!(c.failure().is_none());
    let discards = c.step_discards();
    assert_eq!(discards.len(), 1);
    assert_eq!(discards[0].reason, DiscardReason::Model);
    assert_eq!(
        discards[0].message,
        "Cloud node: horizon 5: the model is not finite at x = [0.09999999999999999, 1.0, 0.0], \
         u = [0.0] (step 1 of this controller's rollout of the plan's inputs): it gives \
         [NaN, NaN, 0.0]"
    );
}

#[test]
fn a_transition_whose_next_state_is_not_finite_fails_the_controller_and_keeps_the_output() {
    let d = nan_beam();
    let mut c = nan_beam_controller();
    // Assisted at rest: the LQR's plan from the origin.
    let out = c.begin_step(&[0.0, 0.0, 0.0], 0.0).unwrap();
    let arrived = answer_all(&d, &out);
    assert_eq!(c.finish_step(arrived).mode, Mode::Assisted);
    let assisted = c.output().clone();
    let saved = c.save_state();
    // Then no answer, and the ball at 1.5 m/s: the prediction (r = 0.075) is defined,
    // the next state under the transition's blend (r near 0.15) is not.
    c.begin_step(&[0.0, 1.5, 0.0], 0.0).unwrap();
    let x_pred = c.pending.as_ref().unwrap().x_pred.clone();
    assert!(x_pred[0] > 0.07 && x_pred[0] < 0.1, "{x_pred}");
    let stats = *c.stats();
    assert_eq!(c.finish_step(Vec::new()), &assisted);
    let failure = c.failure().unwrap().to_string();
    assert!(
        failure.starts_with(&format!(
            "the model is not finite at x = {:?}, u = [",
            x_pred.as_slice()
        )),
        "{failure}"
    );
    assert!(
        failure.contains(
            "(the next state of transition mode's blend of the LQR and the plan): \
             one sample of its integrator gives [NaN, NaN"
        ),
        "{failure}"
    );
    assert_eq!(
        (c.stats().transition, c.stats().local),
        (stats.transition, stats.local)
    );
    // Failed: every sample is refused, saying why, until a state is restored.
    for _ in 0..2 {
        let err = c.begin_step(&[0.0, 0.0, 0.0], 0.0).unwrap_err();
        assert!(err.is_failure());
        assert_eq!(
            err.to_string(),
            format!(
                "the controller has failed: the decision of the previous sample could not be \
                 made ({failure})"
            )
        );
        assert_eq!(c.output(), &assisted);
    }
    c.restore_state(&saved).unwrap();
    assert!(c.failure().is_none());
    c.begin_step(&[0.0, 0.0, 0.0], 0.0).unwrap();
    assert_eq!(c.finish_step(Vec::new()).mode, Mode::Transition);
}

#[test]
fn a_pending_sample_whose_lqr_input_is_not_finite_is_never_applied() {
    // A restored state can hold any finite prediction; its LQR input is checked when the
    // decision is made, not only when the sample began.
    let mut c = paper(|_| {});
    c.begin_step(&[1.0, 0.1], 0.0).unwrap();
    let before = c.output().clone();
    c.pending.as_mut().unwrap().x_pred = vec(&[1e308, -1e308]);
    assert_eq!(c.finish_step(Vec::new()), &before);
    let failure = c.failure().unwrap().to_string();
    assert!(
        failure.starts_with(
            "the LQR input u_r - K (x_hat - x_r) is not finite at the predicted state \
             x_hat = [1e308, -1e308] (set-point 0.0): u = ["
        ),
        "{failure}"
    );
    assert_eq!(c.stats().local, 0);
    assert!(c.begin_step(&[1.0, 0.1], 0.0).unwrap_err().is_failure());
}
