//! The FMU instance driven through its safe API, as the ABI shims drive it: call
//! sequences, variables, closed loops against the simulated ball and beam (local, and
//! assisted by the MPC engine in process), transports that fail, FMU states, numbers
//! that are not finite. One file (about 1000 lines) because every test shares the
//! instance fixtures and the simulated plant above them.

use std::cell::RefCell;
use std::ffi::{CStr, CString};
use std::net::TcpListener;
use std::rc::Rc;
use std::time::{Duration, Instant};

use controller_fmu::core::{Arrived, Outgoing};
use controller_fmu::fmi::{
    Category, Component, FmuSpec, FmuType, Instance, Logger, Phase, Status, StatusKind,
    VariableTable,
};
use controller_fmu::transport::Transport;
use mpc_function::{Engine, EngineConfig};
use nalgebra::DVector;
use plant_model::{Plant, PlantConfig, catalog};

type Log = Rc<RefCell<Vec<(Status, Category, String)>>>;

const DT: f64 = 0.05;

struct Fmu {
    inst: Instance,
    table: VariableTable,
    log: Log,
    t: f64,
}

impl Fmu {
    fn new(name: &str) -> Fmu {
        let log: Log = Rc::default();
        let sink = Rc::clone(&log);
        let fmu = FmuSpec::catalog("ball-and-beam").unwrap();
        let table = fmu.table().clone();
        let guid = fmu.guid().to_owned();
        let logger = Logger::new(
            Some(Box::new(move |s, c, m: &str| {
                sink.borrow_mut().push((s, c, m.to_owned()))
            })),
            true,
        );
        let inst = Instance::new(name, FmuType::CoSimulation, &guid, fmu, logger).unwrap();
        Fmu {
            inst,
            table,
            log,
            t: 0.0,
        }
    }

    fn vr(&self, name: &str) -> u32 {
        self.table
            .vr(name)
            .unwrap_or_else(|| panic!("no variable {name}"))
    }

    fn set_str(&mut self, name: &str, value: &str) -> Status {
        let v = CString::new(value).unwrap();
        let vr = self.vr(name);
        self.inst.set_string(&[vr], &[v.as_c_str()])
    }

    fn set(&mut self, name: &str, value: f64) -> Status {
        let vr = self.vr(name);
        self.inst.set_real(&[vr], &[value])
    }

    fn real(&self, name: &str) -> f64 {
        let mut v = [f64::NAN];
        assert_eq!(self.inst.get_real(&[self.vr(name)], &mut v), Status::Ok);
        v[0]
    }

    fn int(&self, name: &str) -> i32 {
        let mut v = [-99];
        assert_eq!(self.inst.get_integer(&[self.vr(name)], &mut v), Status::Ok);
        v[0]
    }

    fn init(&mut self, strings: &[(&str, &str)], reals: &[(&str, f64)]) -> Status {
        assert_eq!(self.inst.setup_experiment(None, 0.0, None), Status::Ok);
        assert_eq!(self.inst.enter_initialization_mode(), Status::Ok);
        for (n, v) in strings {
            assert_eq!(self.set_str(n, v), Status::Ok, "{n} = {v}");
        }
        for (n, v) in reals {
            assert_eq!(self.set(n, *v), Status::Ok, "{n} = {v}");
        }
        self.inst.exit_initialization_mode()
    }

    /// Sets y and r and steps from the current time.
    fn step(&mut self, y: &[f64], r: f64) -> Status {
        let vrs = [self.vr("y[1]"), self.vr("y[2]"), self.vr("r")];
        assert_eq!(self.inst.set_real(&vrs, &[y[0], y[1], r]), Status::Ok);
        let s = self.inst.do_step(self.t, DT, true);
        if s == Status::Ok {
            self.t += DT;
        }
        s
    }

    fn last_error(&self) -> String {
        self.log
            .borrow()
            .iter()
            .rev()
            .find(|(s, _, _)| *s == Status::Error)
            .map(|(_, _, m)| m.clone())
            .unwrap_or_default()
    }
}

/// The paper's reference schedule (section VI).
fn reference(t: f64) -> f64 {
    match t {
        t if t < 0.5 => 0.0,
        t if t < 4.0 => 0.52,
        t if t < 6.5 => -0.52,
        t if t < 9.0 => 0.52,
        _ => -0.52,
    }
}

#[derive(Debug, Default)]
struct Trace {
    x1: Vec<f64>,
    x3: Vec<f64>,
    u: Vec<f64>,
    mode: Vec<i32>,
    beta: Vec<f64>,
}

impl Trace {
    /// First time after `from_s` at which the ball is within `tol` of `target`.
    fn settle_time(&self, from_s: f64, target: f64, tol: f64) -> Option<f64> {
        let k0 = (from_s / DT).round() as usize;
        (k0..self.x1.len())
            .find(|&k| (self.x1[k] - target).abs() <= tol)
            .map(|k| k as f64 * DT - from_s)
    }
}

/// Closed loop of the FMU with the (noiseless) ball and beam for `seconds`.
fn closed_loop(fmu: &mut Fmu, seconds: f64) -> Trace {
    let spec = catalog::get("ball-and-beam").unwrap();
    let mut plant = Plant::new(&spec, &PlantConfig::at(vec![0.0; 3])).unwrap();
    let mut trace = Trace::default();
    let steps = (seconds / DT).round() as usize;
    for _ in 0..steps {
        let u = fmu.real("u[1]");
        let x = plant.state().clone();
        trace.x1.push(x[0]);
        trace.x3.push(x[2]);
        trace.u.push(u);
        trace.mode.push(fmu.int("mode"));
        trace.beta.push(fmu.real("beta"));
        let y = plant.measure();
        let r = reference(fmu.t);
        assert_eq!(
            fmu.step(y.as_slice(), r),
            Status::Ok,
            "{}",
            fmu.last_error()
        );
        plant.step(&DVector::from_element(1, u)).unwrap();
    }
    trace
}

#[test]
fn local_mode_keeps_the_ball_on_the_beam_with_the_setpoint_limit() {
    let mut fmu = Fmu::new("local");
    assert_eq!(fmu.init(&[], &[("setpoint_limit", 0.4)]), Status::Ok);
    let trace = closed_loop(&mut fmu, 12.0);
    let max_x1 = trace.x1.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(max_x1 <= 0.55, "ball left the beam: |x1| = {max_x1}");
    assert!(trace.u.iter().all(|u| u.is_finite() && u.abs() <= 10.0));
    assert!(trace.mode.iter().all(|&m| m == 0));
    assert!(trace.beta.iter().all(|&b| b == 1.0));
    // It does track: the ball reaches each set-point.
    assert!(trace.settle_time(0.5, 0.52, 0.03).is_some_and(|t| t < 3.5));
    assert!(
        (trace.x1.last().unwrap() + 0.52).abs() < 0.03,
        "{:?}",
        trace.x1.last()
    );
}

/// Answers every request in process with the real MPC engine.
struct EngineTransport(Engine);

impl Transport for EngineTransport {
    fn exchange(&mut self, outgoing: Vec<Outgoing>, _deadline: Duration) -> Vec<Arrived> {
        outgoing
            .into_iter()
            .filter_map(|o| {
                let response = self.0.solve(&o.request).ok()?;
                Some(Arrived {
                    node: o.node,
                    response,
                })
            })
            .collect()
    }
}

fn with_engine(fmu: &mut Fmu) {
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();
    fmu.inst.set_transport_factory(Box::new(move |_| {
        Ok(Box::new(EngineTransport(engine.clone())) as Box<dyn Transport>)
    }));
}

#[test]
fn assisted_mode_tracks_faster_within_the_constraints() {
    let seconds = 4.0;
    let mut local = Fmu::new("local");
    assert_eq!(local.init(&[], &[("setpoint_limit", 0.4)]), Status::Ok);
    let local_trace = closed_loop(&mut local, seconds);

    let mut fmu = Fmu::new("assisted");
    with_engine(&mut fmu);
    let params = [
        ("cloud_url", "http://in-process.invalid"),
        ("horizons", "6-12"),
    ];
    assert_eq!(fmu.init(&params, &[("setpoint_limit", 0.4)]), Status::Ok);
    let trace = closed_loop(&mut fmu, seconds);

    let assisted = trace.mode.iter().filter(|&&m| m == 1).count();
    assert!(
        assisted * 10 >= trace.mode.len() * 9,
        "only {assisted} of {} samples assisted",
        trace.mode.len()
    );
    let max_x1 = trace.x1.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let max_x3 = trace.x3.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(max_x1 <= 0.55 + 1e-6, "|x1| = {max_x1}");
    assert!(
        max_x3 <= std::f64::consts::FRAC_PI_4 + 1e-6,
        "|x3| = {max_x3}"
    );
    assert!(trace.u.iter().all(|u| u.abs() <= 10.0 + 1e-9));
    let t_assisted = trace
        .settle_time(0.5, 0.52, 0.03)
        .expect("assisted settles");
    let t_local = local_trace
        .settle_time(0.5, 0.52, 0.03)
        .expect("local settles");
    assert!(
        t_assisted < t_local,
        "assisted {t_assisted} s, local {t_local} s"
    );
    let stats = fmu.inst.stats().unwrap();
    assert!(stats.valid > 0 && stats.discarded.total() == 0, "{stats:?}");
}

/// Answers the first `answer_steps` samples, then nothing (a lost connection).
struct Flaky {
    inner: EngineTransport,
    answer_steps: usize,
    seen: usize,
}

impl Transport for Flaky {
    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived> {
        self.seen += 1;
        if self.seen <= self.answer_steps {
            self.inner.exchange(outgoing, deadline)
        } else {
            Vec::new()
        }
    }
}

#[test]
fn a_lost_connection_means_transition_then_local_never_an_error() {
    let mut fmu = Fmu::new("flaky");
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();
    fmu.inst.set_transport_factory(Box::new(move |_| {
        Ok(Box::new(Flaky {
            inner: EngineTransport(engine.clone()),
            answer_steps: 20,
            seen: 0,
        }) as Box<dyn Transport>)
    }));
    let params = [
        ("cloud_url", "http://in-process.invalid"),
        ("horizons", "6-10"),
    ];
    assert_eq!(fmu.init(&params, &[("setpoint_limit", 0.4)]), Status::Ok);
    let trace = closed_loop(&mut fmu, 3.0);
    // trace[k] is the output before step k; step 20 is the first unanswered one.
    assert_eq!(trace.mode[20], 1);
    assert_eq!(trace.mode[21], 2, "{:?}", &trace.mode[15..40]);
    let transition: Vec<f64> = (21..trace.mode.len())
        .take_while(|&k| trace.mode[k] == 2)
        .map(|k| trace.beta[k])
        .collect();
    assert!(!transition.is_empty() && transition.len() <= 10);
    assert!(
        transition.windows(2).all(|w| w[0] <= w[1]),
        "{transition:?}"
    );
    assert!(transition.iter().all(|&b| (0.0..=1.0).contains(&b)));
    assert_eq!(*trace.mode.last().unwrap(), 0);
    let max_x1 = trace.x1.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(max_x1 <= 0.55, "|x1| = {max_x1}");
}

/// Answers with responses for another sample and with non-finite plans.
struct Garbage(EngineTransport);

impl Transport for Garbage {
    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived> {
        let mut arrived = self.0.exchange(outgoing, deadline);
        for (i, a) in arrived.iter_mut().enumerate() {
            if i % 2 == 0 {
                a.response.seq = a.response.seq.map(|s| s + 7);
            } else if let Some(r) = a.response.results.first_mut() {
                if let Some(inputs) = r.inputs.as_mut() {
                    inputs[0][0] = f64::NAN;
                }
                a.response.seq = a.response.seq.map(|s| s + 1000);
            }
        }
        arrived
    }
}

#[test]
fn garbage_answers_are_discarded_and_counted() {
    let mut fmu = Fmu::new("garbage");
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();
    fmu.inst.set_transport_factory(Box::new(move |_| {
        Ok(Box::new(Garbage(EngineTransport(engine.clone()))) as Box<dyn Transport>)
    }));
    let params = [
        ("cloud_url", "http://in-process.invalid"),
        ("horizons", "6,7"),
    ];
    assert_eq!(fmu.init(&params, &[("setpoint_limit", 0.4)]), Status::Ok);
    let trace = closed_loop(&mut fmu, 1.0);
    assert!(trace.mode.iter().all(|&m| m == 0), "{:?}", trace.mode);
    assert!(trace.u.iter().all(|u| u.is_finite()));
    let stats = fmu.inst.stats().unwrap();
    assert_eq!(stats.valid, 0);
    assert!(stats.stale_seq > 0, "{stats:?}");
}

#[test]
fn an_unreachable_or_silent_function_costs_at_most_one_deadline_per_step() {
    // A listener that never accepts: connections succeed, answers never come.
    let silent = TcpListener::bind("127.0.0.1:0").unwrap();
    // A port nobody listens on: connections are refused at once.
    let refused = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    for url in [
        format!("http://{}", silent.local_addr().unwrap()),
        format!("http://{refused}"),
    ] {
        let mut fmu = Fmu::new("unreachable");
        let deadline_ms = 30.0;
        assert_eq!(
            fmu.init(&[("cloud_url", &url)], &[("deadline_ms", deadline_ms)]),
            Status::Ok
        );
        for k in 0..5 {
            let start = Instant::now();
            assert_eq!(fmu.step(&[0.1, 0.0], 0.0), Status::Ok, "{url}");
            let took = start.elapsed();
            // Never a stall: one deadline plus scheduling slack.
            assert!(
                took <= Duration::from_millis(deadline_ms as u64 + 150),
                "{url}: step {k} took {took:?}"
            );
            assert_eq!(fmu.int("mode"), 0, "{url}");
        }
    }
    drop(silent);
}

#[test]
fn illegal_call_sequences_are_refused_without_changing_anything() {
    let mut fmu = Fmu::new("sequence");
    assert_eq!(fmu.inst.do_step(0.0, DT, true), Status::Error);
    assert!(
        fmu.last_error()
            .starts_with("fmi2DoStep: illegal call sequence"),
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.inst.phase(), Phase::Instantiated);
    assert_eq!(fmu.inst.exit_initialization_mode(), Status::Error);
    assert_eq!(fmu.inst.terminate(), Status::Error);
    let mut v = [0.0];
    assert_eq!(fmu.inst.get_real(&[fmu.vr("u[1]")], &mut v), Status::Error);
    assert_eq!(fmu.inst.cancel_step(), Status::Error);
    assert_eq!(fmu.inst.phase(), Phase::Instantiated);

    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    assert_eq!(fmu.inst.enter_initialization_mode(), Status::Error);
    assert_eq!(fmu.inst.setup_experiment(None, 0.0, None), Status::Error);
    assert_eq!(fmu.inst.exit_initialization_mode(), Status::Error);
    assert_eq!(fmu.inst.phase(), Phase::StepComplete);
    assert_eq!(fmu.step(&[0.0, 0.0], 0.0), Status::Ok);
    assert_eq!(fmu.inst.terminate(), Status::Ok);
    assert_eq!(fmu.inst.do_step(fmu.t, DT, true), Status::Error);
    assert!(
        fmu.last_error().contains("terminated"),
        "{}",
        fmu.last_error()
    );
    // Outputs stay readable after termination.
    assert!(fmu.real("u[1]").is_finite());
    assert_eq!(fmu.inst.reset(), Status::Ok);
    assert_eq!(fmu.inst.phase(), Phase::Instantiated);
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
}

#[test]
fn bad_values_and_value_references_are_rejected_with_a_message() {
    let mut fmu = Fmu::new("values");
    assert_eq!(fmu.inst.enter_initialization_mode(), Status::Ok);
    let mut v = [0.0];
    assert_eq!(fmu.inst.get_real(&[999], &mut v), Status::Error);
    assert!(fmu.last_error().contains("unknown value reference 999"));
    assert_eq!(fmu.inst.get_real(&[fmu.vr("mode")], &mut v), Status::Error);
    assert!(fmu.last_error().contains("Integer"), "{}", fmu.last_error());
    assert_eq!(fmu.set("u[1]", 1.0), Status::Error);
    assert!(fmu.last_error().contains("is an output"));
    assert_eq!(fmu.set_str("horizons", "22-6"), Status::Error);
    assert!(
        fmu.last_error().contains("horizons"),
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.set_str("selection", "median"), Status::Error);
    assert_eq!(fmu.set_str("fanout", "all"), Status::Error);
    assert_eq!(fmu.set_str("cloud_url", "ftp://example"), Status::Error);
    assert_eq!(fmu.set("deadline_ms", -1.0), Status::Error);
    assert_eq!(fmu.set("setpoint_limit", f64::NAN), Status::Error);
    let mut bools = [false];
    assert_eq!(fmu.inst.get_boolean(&[0], &mut bools), Status::Error);
    assert_eq!(fmu.inst.get_boolean(&[], &mut []), Status::Ok);
    // Nothing was stored by the rejected calls.
    let mut s = Vec::new();
    assert_eq!(
        fmu.inst
            .get_string(&[fmu.vr("horizons"), fmu.vr("cloud_url")], &mut s),
        Status::Ok
    );
    assert_eq!(s, [c"6-22", c""]);
    assert_eq!(fmu.real("deadline_ms"), 45.0);
    assert_eq!(fmu.inst.phase(), Phase::InitializationMode);

    // A set with one bad value stores none of them.
    let vrs = [fmu.vr("y[1]"), fmu.vr("y[2]")];
    assert_eq!(
        fmu.inst.set_real(&vrs, &[0.2, f64::INFINITY]),
        Status::Error
    );
    assert_eq!(fmu.real("y[1]"), 0.0);
    assert_eq!(fmu.inst.exit_initialization_mode(), Status::Ok);

    // After initialization the parameters are fixed and non-finite inputs refused; the
    // outputs keep their last finite values.
    assert_eq!(fmu.set("setpoint_limit", 0.4), Status::Error);
    assert!(fmu.last_error().contains("fixed parameter"));
    assert_eq!(fmu.step(&[0.1, 0.0], 0.0), Status::Ok);
    let u = fmu.real("u[1]");
    assert_eq!(fmu.set("y[1]", f64::NAN), Status::Error);
    assert!(
        fmu.last_error()
            .contains("y[1] = NaN is not a finite number")
    );
    assert_eq!(fmu.set("r", f64::NEG_INFINITY), Status::Error);
    assert_eq!(fmu.real("y[1]"), 0.1);
    assert_eq!(fmu.real("u[1]"), u);
    assert_eq!(fmu.inst.phase(), Phase::StepComplete);
}

#[test]
fn the_step_size_must_be_the_problem_dt_and_steps_must_be_contiguous() {
    let mut fmu = Fmu::new("steps");
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    assert_eq!(fmu.inst.do_step(0.0, 0.1, true), Status::Error);
    assert!(
        fmu.last_error().contains("dt = 0.05"),
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.inst.do_step(0.0, f64::NAN, true), Status::Error);
    assert_eq!(fmu.inst.do_step(0.2, DT, true), Status::Error);
    assert!(fmu.last_error().contains("not the end of the last step"));
    assert_eq!(fmu.inst.do_step(0.0, DT * (1.0 + 1e-9), true), Status::Ok);
    let mut t = f64::NAN;
    assert_eq!(
        fmu.inst
            .get_real_status(StatusKind::LastSuccessfulTime as i32, &mut t),
        Status::Ok
    );
    assert!((t - DT).abs() < 1e-9, "{t}");
    assert_eq!(fmu.inst.get_status(0), Status::Discard);
    assert_eq!(fmu.inst.get_real_status(9, &mut t), Status::Error);
    let mut terminated = true;
    assert_eq!(fmu.inst.get_boolean_status(3, &mut terminated), Status::Ok);
    assert!(!terminated);
}

#[test]
fn a_problem_of_other_dimensions_fails_initialization_with_a_clear_message() {
    let mut fmu = Fmu::new("dims");
    assert_eq!(
        fmu.init(&[("problem", "paper-example")], &[]),
        Status::Error
    );
    let message = fmu.last_error();
    assert!(
        message.starts_with("fmi2ExitInitializationMode: problem \"paper-example\" has 2 states"),
        "{message}"
    );
    assert!(
        message.contains("3 states, 2 measured outputs and 1 control input"),
        "{message}"
    );
    assert_eq!(fmu.inst.phase(), Phase::Error);
    assert_eq!(fmu.inst.do_step(0.0, DT, true), Status::Error);
    assert_eq!(fmu.inst.reset(), Status::Ok);
    assert_eq!(
        fmu.init(&[("problem", "no-such-problem")], &[]),
        Status::Error
    );
    assert!(
        fmu.last_error().contains("unknown problem"),
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.inst.reset(), Status::Ok);
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
}

#[test]
fn a_spec_file_of_the_same_dimensions_is_accepted() {
    let dir = std::env::temp_dir().join(format!("fmi-spec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bb.json");
    let mut raw = catalog::raw("ball-and-beam").unwrap();
    raw.name = "bb-copy".into();
    std::fs::write(&path, serde_json::to_string(&raw).unwrap()).unwrap();
    let mut fmu = Fmu::new("file");
    assert_eq!(
        fmu.init(&[("problem", path.to_str().unwrap())], &[]),
        Status::Ok,
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.step(&[0.1, 0.0], 0.0), Status::Ok);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn outputs(fmu: &Fmu) -> Vec<f64> {
    let mut v = vec![fmu.real("u[1]"), fmu.real("beta"), fmu.real("x_hat[1]")];
    v.push(fmu.real("x_hat[2]"));
    v.push(f64::from(fmu.int("mode")));
    v
}

fn run(fmu: &mut Fmu, steps: usize, phase: f64) -> Vec<Vec<f64>> {
    (0..steps)
        .map(|k| {
            let y = [0.2 * (k as f64 * 0.3 + phase).sin(), 0.01];
            assert_eq!(fmu.step(&y, 0.1), Status::Ok);
            outputs(fmu)
        })
        .collect()
}

#[test]
fn fmu_state_get_set_restores_exactly() {
    let mut fmu = Fmu::new("state");
    assert_eq!(fmu.init(&[], &[("setpoint_limit", 0.4)]), Status::Ok);
    run(&mut fmu, 10, 0.0);
    let saved = fmu.inst.get_fmu_state(None).unwrap();
    let t_saved = fmu.t;
    let first = run(&mut fmu, 15, 1.0);
    assert_eq!(fmu.inst.set_fmu_state(saved), Status::Ok);
    fmu.t = t_saved;
    let again = run(&mut fmu, 15, 1.0);
    assert_eq!(first, again);

    // Serialized bytes restore into a fresh instance (which rebuilds its controller).
    assert_eq!(fmu.inst.set_fmu_state(saved), Status::Ok);
    fmu.t = t_saved;
    let size = fmu.inst.serialized_fmu_state_size(saved).unwrap();
    let mut bytes = vec![0u8; size];
    assert_eq!(fmu.inst.serialize_fmu_state(saved, &mut bytes), Status::Ok);
    assert_eq!(
        fmu.inst
            .serialize_fmu_state(saved, &mut vec![0u8; size + 1]),
        Status::Error
    );
    let mut other = Fmu::new("other");
    let id = other.inst.deserialize_fmu_state(&bytes, None).unwrap();
    assert_eq!(other.inst.set_fmu_state(id), Status::Ok);
    assert_eq!(other.inst.phase(), Phase::StepComplete);
    other.t = t_saved;
    assert_eq!(other.real("setpoint_limit"), 0.4);
    assert_eq!(run(&mut other, 15, 1.0), first);

    // Reuse in place, free, and stale or foreign ids.
    assert_eq!(fmu.inst.get_fmu_state(Some(saved)), Ok(saved));
    assert_eq!(fmu.inst.free_fmu_state(saved), Status::Ok);
    assert_eq!(fmu.inst.free_fmu_state(saved), Status::Error);
    assert_eq!(fmu.inst.set_fmu_state(saved), Status::Error);
    assert!(fmu.last_error().contains("was not made by this instance"));
    assert!(fmu.inst.get_fmu_state(Some(12345)).is_err());
    assert!(
        other
            .inst
            .deserialize_fmu_state(b"not a state", None)
            .is_err()
    );
    let mut truncated = bytes.clone();
    truncated.pop();
    assert!(other.inst.deserialize_fmu_state(&truncated, None).is_err());
}

#[test]
fn a_state_taken_before_initialization_returns_there() {
    let mut fmu = Fmu::new("early");
    assert_eq!(fmu.set_str("horizons", "6-8"), Status::Ok);
    let early = fmu.inst.get_fmu_state(None).unwrap();
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    assert_eq!(fmu.step(&[0.1, 0.0], 0.0), Status::Ok);
    assert_eq!(fmu.inst.set_fmu_state(early), Status::Ok);
    assert_eq!(fmu.inst.phase(), Phase::Instantiated);
    let mut s = Vec::new();
    assert_eq!(fmu.inst.get_fmu_state(None).map(|_| ()), Ok(()));
    assert_eq!(fmu.inst.enter_initialization_mode(), Status::Ok);
    assert_eq!(
        fmu.inst.get_string(&[fmu.vr("horizons")], &mut s),
        Status::Ok
    );
    assert_eq!(s, [c"6-8"]);
}

#[test]
fn two_instances_are_independent() {
    let mut a = Fmu::new("a");
    let mut b = Fmu::new("b");
    assert_eq!(a.init(&[], &[("setpoint_limit", 0.4)]), Status::Ok);
    assert_eq!(b.init(&[("horizons", "6-8")], &[]), Status::Ok);
    let mut a_alone = Fmu::new("a-alone");
    assert_eq!(a_alone.init(&[], &[("setpoint_limit", 0.4)]), Status::Ok);
    let mut interleaved = Vec::new();
    for k in 0..20 {
        let y = [0.3 * (k as f64 * 0.2).cos(), 0.0];
        assert_eq!(a.step(&y, 0.5), Status::Ok);
        assert_eq!(b.step(&[-0.2, 0.05], -0.3), Status::Ok);
        interleaved.push(outputs(&a));
    }
    let alone: Vec<Vec<f64>> = (0..20)
        .map(|k| {
            let y = [0.3 * (k as f64 * 0.2).cos(), 0.0];
            assert_eq!(a_alone.step(&y, 0.5), Status::Ok);
            outputs(&a_alone)
        })
        .collect();
    assert_eq!(interleaved, alone);
    assert_ne!(outputs(&a), outputs(&b));
    assert_eq!(a.inst.name(), "a");
}

#[test]
fn instantiate_refuses_what_this_binary_is_not() {
    let fmu = FmuSpec::catalog("ball-and-beam").unwrap();
    let guid = fmu.guid().to_owned();
    let log: Log = Rc::default();
    let sink = Rc::clone(&log);
    let logger = || {
        let sink = Rc::clone(&sink);
        Logger::new(
            Some(Box::new(move |s, c, m: &str| {
                sink.borrow_mut().push((s, c, m.to_owned()))
            })),
            false,
        )
    };
    let new = |name: &str, ty, guid: &str| Instance::new(name, ty, guid, fmu.clone(), logger());
    assert!(new("x", FmuType::CoSimulation, "{wrong}").is_err());
    assert!(new("x", FmuType::ModelExchange, &guid).is_err());
    assert!(new("", FmuType::CoSimulation, &guid).is_err());
    // The GUID of another spec's FMU.
    let other = FmuSpec::catalog("paper-example").unwrap();
    assert!(new("x", FmuType::CoSimulation, other.guid()).is_err());
    // No resources, or resources without a valid spec.
    let inst =
        |loc: Option<&str>| Instance::instantiate("x", FmuType::CoSimulation, &guid, loc, logger());
    assert!(inst(None).is_err());
    assert!(inst(Some("file:///nonexistent/resources")).is_err());
    let dir = std::env::temp_dir().join(format!("fmi-instance-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("problem.json"), b"{\"name\": \"broken\"").unwrap();
    let uri = format!("file://{}", dir.display());
    assert!(inst(Some(&uri)).is_err());
    std::fs::write(dir.join("problem.json"), fmu.bytes()).unwrap();
    assert!(inst(Some(&uri)).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
    let messages: Vec<String> = log.borrow().iter().map(|(_, _, m)| m.clone()).collect();
    assert_eq!(messages.len(), 7, "{messages:?}");
    assert!(messages[0].contains("fmuGUID"));
    assert!(messages[1].contains("Co-Simulation only"));
    assert!(messages[2].contains("instanceName"));
    assert!(messages[3].contains("fmuGUID"));
    assert!(
        messages[4].contains("fmuResourceLocation is NULL"),
        "{}",
        messages[4]
    );
    assert!(
        messages[5].contains("cannot read") && messages[5].contains("problem.json"),
        "{}",
        messages[5]
    );
    assert!(messages[6].contains("malformed"), "{}", messages[6]);
}

#[test]
fn debug_logging_follows_the_categories() {
    let mut fmu = Fmu::new("log");
    assert_eq!(fmu.inst.set_debug_logging(false, &[]), Status::Ok);
    fmu.log.borrow_mut().clear();
    assert_eq!(fmu.inst.setup_experiment(None, 0.0, None), Status::Ok);
    assert!(fmu.log.borrow().is_empty());
    assert_eq!(fmu.inst.set_debug_logging(true, &["logCalls"]), Status::Ok);
    assert_eq!(fmu.inst.enter_initialization_mode(), Status::Ok);
    assert!(
        fmu.log
            .borrow()
            .iter()
            .any(|(_, c, m)| *c == Category::Calls && m.starts_with("fmi2EnterInitializationMode"))
    );
    assert_eq!(
        fmu.inst.set_debug_logging(true, &["logNothing"]),
        Status::Error
    );
    assert!(fmu.last_error().contains("unknown log category"));
    // Errors are sent even with debug logging off.
    assert_eq!(fmu.inst.set_debug_logging(false, &[]), Status::Ok);
    fmu.log.borrow_mut().clear();
    assert_eq!(fmu.inst.do_step(0.0, DT, true), Status::Error);
    assert_eq!(fmu.log.borrow().len(), 1);
}

#[test]
fn unsupported_functions_log_and_fail_in_every_phase() {
    use controller_fmu::fmi::Call;
    let mut fmu = Fmu::new("unsupported");
    for call in Call::ALL.into_iter().filter(|c| c.is_unsupported()) {
        assert_eq!(fmu.inst.unsupported(call), Status::Error);
        assert!(fmu.last_error().contains("not supported"));
    }
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    assert_eq!(fmu.inst.unsupported(Call::EnterEventMode), Status::Error);
    assert_eq!(fmu.inst.phase(), Phase::StepComplete);
}

#[test]
fn strings_stay_valid_until_set_again() {
    let mut fmu = Fmu::new("strings");
    assert_eq!(fmu.inst.enter_initialization_mode(), Status::Ok);
    assert_eq!(fmu.set_str("api_key", "k-1"), Status::Ok);
    let mut s: Vec<&CStr> = Vec::new();
    assert_eq!(
        fmu.inst.get_string(&[fmu.vr("api_key")], &mut s),
        Status::Ok
    );
    assert_eq!(s, [c"k-1"]);
}

#[test]
fn a_failed_restore_changes_nothing() {
    use controller_fmu::fmi::snapshot::Snapshot;

    let mut fmu = Fmu::new("restore");
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    run(&mut fmu, 5, 0.0);
    let id = fmu.inst.get_fmu_state(None).unwrap();
    let size = fmu.inst.serialized_fmu_state_size(id).unwrap();
    let mut bytes = vec![0u8; size];
    assert_eq!(fmu.inst.serialize_fmu_state(id, &mut bytes), Status::Ok);
    let good = Snapshot::from_bytes(&bytes).unwrap();

    let mut twin = Fmu::new("twin");
    assert_eq!(twin.init(&[], &[]), Status::Ok);
    run(&mut twin, 5, 0.0);

    let mut bad_core = good.clone();
    bad_core.core = Some(vec![1, 2, 3]);
    let mut nan_input = good.clone();
    nan_input.y[0] = f64::NAN;
    let mut no_core = good.clone();
    no_core.core = None;
    let mut bad_problem = good.clone();
    bad_problem
        .params
        .set_str(
            controller_fmu::fmi::variables::Param::Problem,
            "no-such-problem",
        )
        .unwrap();
    // A state cannot even hold an out-of-range parameter.
    let mut endless_deadline = good.clone();
    assert!(
        endless_deadline
            .params
            .set_real(controller_fmu::fmi::variables::Param::DeadlineMs, 1e12)
            .is_err()
    );
    for bad in [bad_core, nan_input, no_core, bad_problem] {
        // Refused when the bytes are read (a NaN input) or when restored.
        match fmu.inst.deserialize_fmu_state(&bad.to_bytes(), None) {
            Ok(id) => assert_eq!(fmu.inst.set_fmu_state(id), Status::Error),
            Err(status) => assert_eq!(status, Status::Error),
        }
        assert_eq!(fmu.inst.phase(), Phase::StepComplete);
    }
    // The instance goes on exactly like one that never saw the bad states.
    assert_eq!(run(&mut fmu, 10, 2.0), run(&mut twin, 10, 2.0));
}

/// A state's bytes hold no outputs: after a restore they are those of the restored
/// controller, exactly what they were when the state was taken.
#[test]
fn a_restored_state_gives_back_the_outputs_of_its_time() {
    let mut fmu = Fmu::new("outputs");
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    run(&mut fmu, 5, 0.3);
    let outputs = |fmu: &Fmu| {
        (
            fmu.real("u[1]"),
            fmu.real("beta"),
            fmu.real("x_hat[2]"),
            fmu.int("mode"),
        )
    };
    let then = outputs(&fmu);
    let id = fmu.inst.get_fmu_state(None).unwrap();
    run(&mut fmu, 5, 1.3);
    assert_ne!(outputs(&fmu), then);
    assert_eq!(fmu.inst.set_fmu_state(id), Status::Ok);
    assert_eq!(outputs(&fmu), then);
}

/// An FMU made for another spec (two inputs, four states, two outputs): its own spec is
/// the default problem, its variables have its dimensions, and a catalog problem of
/// other dimensions is refused naming both.
#[test]
fn an_fmu_for_a_two_input_spec_steps_and_refuses_other_dimensions() {
    let spec = plant_model::ProblemSpec::from_toml(include_str!(
        "../../tests/python/specs/quad-tank.toml"
    ))
    .unwrap();
    let fmu = FmuSpec::new(&spec);
    let table = fmu.table().clone();
    assert!(table.vr("u[2]").is_some() && table.vr("x_hat[4]").is_some());
    assert!(table.vr("y[3]").is_none() && table.vr("x_hat[5]").is_none());
    let log: Log = Rc::default();
    let sink = Rc::clone(&log);
    let logger = Logger::new(
        Some(Box::new(move |s, c, m: &str| {
            sink.borrow_mut().push((s, c, m.to_owned()))
        })),
        false,
    );
    let guid = fmu.guid().to_owned();
    let mut inst = Instance::new("tank", FmuType::CoSimulation, &guid, fmu, logger).unwrap();
    let vr = |name: &str| table.vr(name).unwrap();
    assert_eq!(inst.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(inst.enter_initialization_mode(), Status::Ok);
    let problem = CString::new("ball-and-beam").unwrap();
    assert_eq!(
        inst.set_string(&[vr("problem")], &[problem.as_c_str()]),
        Status::Ok
    );
    assert_eq!(inst.exit_initialization_mode(), Status::Error);
    let message = log.borrow().last().unwrap().2.clone();
    assert!(
        message.contains("problem \"ball-and-beam\" has 3 states")
            && message.contains("declares 4 states, 2 measured outputs and 2 control inputs")
            && message.contains("\"quad-tank\""),
        "{message}"
    );
    assert_eq!(inst.reset(), Status::Ok);
    assert_eq!(inst.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(inst.enter_initialization_mode(), Status::Ok);
    assert_eq!(inst.exit_initialization_mode(), Status::Ok);
    let inputs = [vr("y[1]"), vr("y[2]"), vr("r")];
    assert_eq!(inst.set_real(&inputs, &[0.4, -0.3, 0.0]), Status::Ok);
    assert_eq!(inst.do_step(0.0, 0.1, true), Status::Ok);
    let mut u = [f64::NAN; 2];
    assert_eq!(inst.get_real(&[vr("u[1]"), vr("u[2]")], &mut u), Status::Ok);
    assert!(
        u.iter().all(|x| x.abs() <= 1.5) && u.iter().any(|&x| x < 0.0),
        "{u:?}"
    );
    // The step size is this spec's, 0.1 s.
    assert_eq!(inst.do_step(0.1, 0.05, true), Status::Error);
}

#[test]
fn a_measurement_that_overflows_the_estimate_is_the_error_state_never_a_silent_zero() {
    let mut fmu = Fmu::new("overflow");
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    for _ in 0..3 {
        assert_eq!(fmu.step(&[0.2, 0.01], 0.0), Status::Ok);
    }
    let saved = fmu.inst.get_fmu_state(None).unwrap();
    let t_saved = fmu.t;
    let before = outputs(&fmu);
    assert_ne!(fmu.real("u[1]"), 0.0);
    // y = 1e308 is finite, so fmi2SetReal takes it; the estimate overflows in the step.
    assert_eq!(fmu.step(&[1e308, 1e308], 0.0), Status::Error);
    let message = fmu.last_error();
    assert!(
        message.starts_with(
            "fmi2DoStep: the state estimate is not finite after the measurement \
             y = [1e308, 1e308]: x_hat = ["
        ),
        "{message}"
    );
    assert!(
        message.ends_with(
            "; the outputs keep their last values; the instance is now in the error state \
             (fmi2Reset or fmi2SetFMUstate to go on)"
        ),
        "{message}"
    );
    assert_eq!(fmu.inst.phase(), Phase::Error);
    // The outputs are readable, finite and the last ones decided: not a silent u = 0.
    assert_eq!(outputs(&fmu), before);
    assert_eq!(fmu.inst.do_step(fmu.t, DT, true), Status::Error);
    assert!(fmu.last_error().contains("illegal call sequence"));
    // A state taken before goes on from there, as fmi2Reset does from the start.
    assert_eq!(fmu.inst.set_fmu_state(saved), Status::Ok);
    assert_eq!(fmu.inst.phase(), Phase::StepComplete);
    fmu.t = t_saved;
    assert_eq!(fmu.step(&[0.2, 0.01], 0.0), Status::Ok);
    assert_eq!(fmu.inst.reset(), Status::Ok);
    fmu.t = 0.0;
    assert_eq!(fmu.init(&[], &[]), Status::Ok);
    // f64::MAX at the first step: C⁺ y itself overflows.
    assert_eq!(fmu.step(&[f64::MAX, f64::MAX], 0.0), Status::Error);
    assert!(
        fmu.last_error().starts_with(
            "fmi2DoStep: the state estimate is not finite after the measurement \
             y = [1.7976931348623157e308, 1.7976931348623157e308]"
        ),
        "{}",
        fmu.last_error()
    );
    assert_eq!(outputs(&fmu), vec![0.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(fmu.inst.phase(), Phase::Error);
}

#[test]
fn a_model_that_is_not_finite_at_the_estimate_is_named_in_the_error() {
    // The nonlinear ball and beam with a term that is NaN for |r| > 0.1.
    let dir = std::env::temp_dir().join(format!("fmi-nan-spec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("nan-beam.json");
    let mut raw = catalog::raw("ball-and-beam-nonlinear").unwrap();
    raw.name = "nan-beam".into();
    raw.dynamics.as_mut().unwrap().f[1] =
        "5/7*(r*(0.44*V)^2 - g*sin(a)) + 0*sqrt(0.01 - r^2)".into();
    raw.terminal = Some("none".into());
    std::fs::write(&path, serde_json::to_string(&raw).unwrap()).unwrap();
    let mut fmu = Fmu::new("nan-model");
    assert_eq!(
        fmu.init(&[("problem", path.to_str().unwrap())], &[]),
        Status::Ok,
        "{}",
        fmu.last_error()
    );
    assert_eq!(fmu.step(&[0.05, 0.0], 0.0), Status::Ok);
    let before = outputs(&fmu);
    assert_eq!(fmu.step(&[0.3, 0.0], 0.0), Status::Error);
    let message = fmu.last_error();
    assert!(
        // The estimate after the jump from 0.05: r̂ near 0.3 (the measured position).
        message.starts_with("fmi2DoStep: the model is not finite at x = [0.29"),
        "{message}"
    );
    assert!(
        message.contains("(the prediction): one sample of its integrator gives [NaN, NaN"),
        "{message}"
    );
    assert!(!message.contains("overflow"), "{message}");
    assert_eq!(fmu.inst.phase(), Phase::Error);
    assert_eq!(outputs(&fmu), before);
    std::fs::remove_dir_all(&dir).unwrap();
}
