//! A spec the user wrote, used by every part: `mpc-function --problems FILE` serves it
//! over real HTTP on loopback, the controller core designs itself from the same file
//! and closes the loop on the `plant-model` plant through the HTTP transport.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use controller_fmu::core::{Config, Controller, Mode};
use controller_fmu::transport::{HttpConfig, HttpTransport, Transport};
use mpc_function::http::{AppOptions, AppState};
use mpc_function::{Engine, EngineConfig};
use plant_model::{Design, Plant, PlantConfig, ProblemSpec};

/// A cart on a rail (double integrator), continuous-time, position measured only:
/// exercises ZOH discretization, the observer and a velocity bound that the
/// set-point step below would break without the constraint handling.
const CART_TOML: &str = r#"
name = "cart"
dt = 0.05
Ac = [[0.0, 1.0], [0.0, 0.0]]
Bc = [[0.0], [1.0]]
C = [[1.0, 0.0]]
Q = [[20.0, 0.0], [0.0, 1.0]]
R = [[0.1]]
x_min = [-1.0, -0.6]
x_max = [1.0, 0.6]
u_min = [-2.0]
u_max = [2.0]
"#;

const REFERENCE: f64 = 0.5;
const SAMPLES: usize = 120;

fn spec_file() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("end-to-end-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cart.toml");
    std::fs::write(&path, CART_TOML).unwrap();
    path
}

/// The MPC function with the user's spec loaded, on a free loopback port.
struct Function {
    url: String,
    engine: Engine,
    _runtime: tokio::runtime::Runtime,
}

fn start_function(spec: &std::path::Path) -> Function {
    let engine = Engine::with_catalog(EngineConfig::default()).unwrap();
    assert_eq!(engine.load_problems(spec).unwrap(), ["cart"]);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let listener = runtime
        .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
        .unwrap();
    let url = format!("http://{}", listener.local_addr().unwrap());
    let state = AppState::new(
        engine.clone(),
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    );
    runtime.spawn(mpc_function::http::serve(
        listener,
        state,
        std::future::pending(),
        Duration::from_secs(1),
    ));
    Function {
        url,
        engine,
        _runtime: runtime,
    }
}

struct Run {
    x: Vec<[f64; 2]>,
    u: Vec<f64>,
    modes: Vec<Mode>,
}

/// Closes the loop from rest at -0.3 towards `REFERENCE`; `cloud_url: None` is the
/// local LQR alone.
fn run(design: &Arc<Design>, spec: &ProblemSpec, cloud_url: Option<String>) -> Run {
    let config = Config {
        cloud: cloud_url.is_some(),
        horizons: (8..=40).step_by(4).collect(),
        deadline_ms: 45.0,
        ..Config::new("cart")
    };
    let mut controller = Controller::new(Arc::clone(design), config).unwrap();
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url,
        ..HttpConfig::default()
    })
    .unwrap();
    let mut plant = Plant::new(spec, &PlantConfig::at(vec![-0.3, 0.0])).unwrap();
    let mut u = vec![0.0];
    let mut out = Run {
        x: Vec::new(),
        u: Vec::new(),
        modes: Vec::new(),
    };
    for _ in 0..SAMPLES {
        let y = plant.measure();
        let outgoing = controller.begin_step(y.as_slice(), REFERENCE).unwrap();
        let arrived = transport.exchange(outgoing, Duration::from_millis(45));
        plant.step(&u.clone().into()).unwrap();
        let x = plant.state();
        out.x.push([x[0], x[1]]);
        let decided = controller.finish_step(arrived);
        u.clone_from(&decided.u);
        out.u.push(u[0]);
        out.modes.push(decided.mode);
    }
    out
}

#[test]
fn a_user_spec_file_runs_assisted_over_http_and_keeps_its_constraints() {
    let path = spec_file();
    let function = start_function(&path);
    let spec = ProblemSpec::from_path(&path).unwrap();
    let design = Arc::new(Design::new(spec.clone()).unwrap());

    // One spec, one design: the function derived the same LQR and terminal set.
    let served = function.engine.design("cart").unwrap();
    assert_eq!(served.k, design.k);
    assert_eq!(served.p, design.p);
    let rows = |d: &Design| d.terminal.as_ref().map(plant_model::TerminalSet::rows);
    assert!(rows(&design).is_some_and(|r| r > 0));
    assert_eq!(rows(&served), rows(&design));

    let assisted = run(&design, &spec, Some(function.url.clone()));
    let local = run(&design, &spec, None);

    let assisted_share = assisted
        .modes
        .iter()
        .filter(|&&m| m == Mode::Assisted)
        .count() as f64
        / SAMPLES as f64;
    // Loopback answers in about a millisecond; a loaded CI machine may miss a few.
    assert!(assisted_share >= 0.8, "assisted {assisted_share}");
    assert!(local.modes.iter().all(|&m| m == Mode::Local));

    for run in [&assisted, &local] {
        assert!(run.u.iter().all(|u| u.is_finite() && u.abs() <= 2.0));
        let last = run.x.last().unwrap();
        assert!((last[0] - REFERENCE).abs() < 0.01, "ends at {last:?}");
    }
    // The MPC keeps the velocity bound that the saturated LQR, stepping 0.8 m at
    // once, breaks.
    let vmax = |r: &Run| r.x.iter().map(|x| x[1].abs()).fold(0.0, f64::max);
    assert!(
        vmax(&assisted) <= 0.6 + 1e-6,
        "assisted |v| {}",
        vmax(&assisted)
    );
    assert!(vmax(&local) > 0.6, "local |v| {}", vmax(&local));
}
