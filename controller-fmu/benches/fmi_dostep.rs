//! What one FMU sample costs, through the exported C functions as a master calls them.
//!
//! * `fmi2DoStep/local`: `fmi2SetReal` (y, r), `fmi2DoStep`, `fmi2GetReal` (u) in
//!   local mode (target: at most 20 µs), and `fmi2DoStep` alone.
//! * `fmi2DoStep/assisted`: the same against the real MPC function served in process
//!   on loopback (horizons 6-22, one request per horizon), next to the bare HTTP round
//!   trip of the same 17 requests.
//! * Finally the FMU's own cost in assisted mode, sample by sample: `do_step` time minus
//!   the time spent inside the transport (target: under 0.2 ms).
//!
//! Run with `cargo bench -p controller-fmu --bench fmi_dostep`.

// Calling a C ABI needs `unsafe`; each call states the argument contract it relies on.
#![allow(unsafe_code)]

mod common;

use std::ffi::CString;
use std::hint::black_box;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use controller_fmu::core::{Arrived, Config, Controller, Outgoing};
use controller_fmu::fmi::abi::*;
use controller_fmu::fmi::{Component, FmuType, Instance, Logger, Status};
use controller_fmu::transport::{HttpConfig, HttpTransport, Transport};
use criterion::Criterion;
use mpc_function::{AppOptions, AppState, Engine, EngineConfig};
use plant_model::{Design, catalog};

use common::{DT, fmu, instance, vr};

/// Value references of a master's sample: inputs y[1], y[2], r and output u[1].
struct Refs {
    inputs: [fmi2ValueReference; 3],
    u: [fmi2ValueReference; 1],
}

impl Refs {
    fn new() -> Refs {
        Refs {
            inputs: [vr("y[1]"), vr("y[2]"), vr("r")],
            u: [vr("u[1]")],
        }
    }
}

/// One master sample: inputs, step, output.
fn sample(c: fmi2Component, t: f64, y1: f64, r: f64, refs: &Refs) -> f64 {
    let mut u = [0.0];
    // SAFETY: `c` is live; the arrays have the counts passed.
    unsafe {
        assert_eq!(
            fmi2SetReal(c, refs.inputs.as_ptr(), 3, [y1, 0.0, r].as_ptr()),
            0
        );
        assert_eq!(fmi2DoStep(c, t, DT, 1), 0);
        assert_eq!(fmi2GetReal(c, refs.u.as_ptr(), 1, u.as_mut_ptr()), 0);
    }
    u[0]
}

fn bench_local(c: &mut Criterion) {
    let refs = Refs::new();
    let mut group = c.benchmark_group("fmi2DoStep/local");
    let fmu = instance(&[], &[("setpoint_limit", 0.4)]);
    let mut k = 0u64;
    group.bench_function("SetReal+DoStep+GetReal", |b| {
        b.iter(|| {
            let t = k as f64 * DT;
            k += 1;
            black_box(sample(fmu, t, 0.2 * (t * 0.7).sin(), 0.3, &refs))
        })
    });
    let mut t = k as f64 * DT;
    group.bench_function("DoStep", |b| {
        b.iter(|| {
            // SAFETY: `fmu` is live.
            let s = unsafe { fmi2DoStep(fmu, t, DT, 1) };
            t += DT;
            black_box(s)
        })
    });
    group.finish();
    // SAFETY: freed once, not used afterwards.
    unsafe { fmi2FreeInstance(fmu) };
}

/// The MPC function on a loopback port of a runtime owned by the caller.
fn serve_function() -> (String, tokio::runtime::Runtime) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let engine = Engine::with_catalog(EngineConfig::default()).expect("engine");
    let state = AppState::new(engine, AppOptions::default());
    runtime.spawn(mpc_function::serve(
        listener,
        state,
        std::future::pending(),
        Duration::from_secs(1),
    ));
    (url, runtime)
}

/// The requests of one sample near the ball-and-beam's set-point 0.3.
fn sample_requests() -> Vec<Outgoing> {
    let design =
        Arc::new(Design::new(catalog::get("ball-and-beam").expect("catalog")).expect("design"));
    let mut config = Config::new("ball-and-beam");
    config.cloud = true;
    let mut controller = Controller::new(design, config).expect("controller");
    controller.begin_step(&[0.25, 0.0], 0.3).expect("step")
}

fn bench_assisted(c: &mut Criterion, url: &str) {
    let refs = Refs::new();
    let mut group = c.benchmark_group("fmi2DoStep/assisted");
    group.sample_size(50);
    let deadline = Duration::from_millis(45);
    let outgoing = sample_requests();
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(url.to_owned()),
        ..HttpConfig::default()
    })
    .expect("transport");
    group.bench_function("round trip of 17 per-horizon requests", |b| {
        b.iter(|| {
            let arrived = transport.exchange(outgoing.clone(), deadline);
            assert_eq!(arrived.len(), outgoing.len());
            black_box(arrived)
        })
    });
    let fmu = instance(&[("cloud_url", url)], &[("setpoint_limit", 0.4)]);
    let mut k = 0u64;
    group.bench_function("SetReal+DoStep+GetReal", |b| {
        b.iter(|| {
            let t = k as f64 * DT;
            k += 1;
            black_box(sample(fmu, t, 0.25, 0.3, &refs))
        })
    });
    group.finish();
    // SAFETY: freed once, not used afterwards.
    unsafe { fmi2FreeInstance(fmu) };
}

/// Times every exchange of the transport it wraps.
struct Timed {
    inner: HttpTransport,
    spent: Arc<Mutex<Vec<Duration>>>,
}

impl Transport for Timed {
    fn exchange(&mut self, outgoing: Vec<Outgoing>, deadline: Duration) -> Vec<Arrived> {
        let start = Instant::now();
        let arrived = self.inner.exchange(outgoing, deadline);
        self.spent.lock().expect("lock").push(start.elapsed());
        arrived
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// `do_step` minus the time inside the transport, per sample, in assisted mode.
fn assisted_overhead(url: &str) {
    let spec = fmu();
    let table = spec.table();
    let mut fmu = Instance::new(
        "overhead",
        FmuType::CoSimulation,
        spec.guid(),
        spec.clone(),
        Logger::new(None, false),
    )
    .expect("instance");
    let spent = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&spent);
    fmu.set_transport_factory(Box::new(move |config: &HttpConfig| {
        let inner = HttpTransport::new(config.clone()).map_err(|e| e.to_string())?;
        Ok(Box::new(Timed {
            inner,
            spent: Arc::clone(&sink),
        }) as Box<dyn Transport>)
    }));
    let v = |n: &str| table.vr(n).expect("variable");
    let url_c = CString::new(url).expect("url");
    assert_eq!(fmu.setup_experiment(None, 0.0, None), Status::Ok);
    assert_eq!(fmu.enter_initialization_mode(), Status::Ok);
    assert_eq!(
        fmu.set_string(&[v("cloud_url")], &[url_c.as_c_str()]),
        Status::Ok
    );
    assert_eq!(fmu.exit_initialization_mode(), Status::Ok);
    let steps = 400;
    let mut overhead_us = Vec::with_capacity(steps);
    let mut total_us = Vec::with_capacity(steps);
    let mut assisted = 0;
    for k in 0..steps {
        let t = k as f64 * DT;
        let y1 = 0.25 + 0.05 * (t * 0.5).sin();
        assert_eq!(
            fmu.set_real(&[v("y[1]"), v("y[2]"), v("r")], &[y1, 0.0, 0.3]),
            Status::Ok
        );
        let start = Instant::now();
        assert_eq!(fmu.do_step(t, DT, true), Status::Ok);
        let took = start.elapsed();
        let inside = spent.lock().expect("lock").pop().unwrap_or_default();
        let mut mode = [0];
        assert_eq!(fmu.get_integer(&[v("mode")], &mut mode), Status::Ok);
        assisted += usize::from(mode[0] == 1);
        if k >= 20 {
            overhead_us.push((took - inside).as_secs_f64() * 1e6);
            total_us.push(took.as_secs_f64() * 1e6);
        }
    }
    overhead_us.sort_by(f64::total_cmp);
    total_us.sort_by(f64::total_cmp);
    println!(
        "assisted do_step (per-horizon, 6-22, {} samples, {assisted} of {steps} assisted): \
         total median {:.0} µs; FMU + controller beyond the round trip: median {:.1} µs, \
         p95 {:.1} µs, max {:.1} µs",
        overhead_us.len(),
        percentile(&total_us, 0.5),
        percentile(&overhead_us, 0.5),
        percentile(&overhead_us, 0.95),
        overhead_us.last().copied().unwrap_or_default()
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench_local(&mut c);
    let (url, runtime) = serve_function();
    bench_assisted(&mut c, &url);
    c.final_summary();
    assisted_overhead(&url);
    runtime.shutdown_background();
}
