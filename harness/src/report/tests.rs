//! Tests of the report page: its content and, in headless Chromium, its layout.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::*;
use crate::backend::{Backend, InProcess};
use crate::example::HorizonFigure;
use crate::scenario::Scenario;
use crate::sim::{Prepared, Problems, RunOptions};

/// A built-in scenario cut to 1 s with `overrides` (TOML values), run with seed 1.
fn outcome(name: &str, overrides: &[(&str, &str)]) -> Outcome {
    let engine = mpc_function::Engine::with_catalog(Default::default()).unwrap();
    let backend: Arc<dyn Backend> = Arc::new(InProcess::new(engine.clone()));
    let mut scenario = Scenario::builtin(name).unwrap();
    for (path, value) in [("duration_s", "1.0")].iter().chain(overrides) {
        let value: toml::Table = toml::from_str(&format!("v = {value}")).unwrap();
        scenario = scenario.with_override(path, value["v"].clone()).unwrap();
    }
    let prepared = Prepared::new(&scenario, &Problems::new(engine)).unwrap();
    let options = RunOptions {
        seed: 1,
        realtime: false,
        cloud: Arc::clone(&backend),
        edge: backend,
    };
    Outcome::run(Arc::new(prepared), &options).unwrap()
}

fn result(scenarios: Vec<Outcome>) -> PaperResult {
    PaperResult {
        scenarios,
        examples: Vec::new(),
        nonlinear: Vec::new(),
        horizons: HorizonFigure {
            bounds: ([0.0; 2], [0.0; 2]),
            terminal: Vec::new(),
            paths: Vec::new(),
            beta: [0.0; 2],
        },
        predicted: Vec::new(),
        seed: 7,
        realtime: false,
        cloud: "in-process".into(),
        edge: "in-process".into(),
        solver: mpc_function::SolverKind::Riccati,
        elapsed_s: 0.0,
    }
}

#[test]
fn the_run_parameters_are_read_from_the_scenarios() {
    let changed = outcome(
        "assisted-shortest",
        &[
            ("controller.deadline_ms", "30.0"),
            ("controller.horizons", "\"6-10,15\""),
            ("reference.steps", "[{ t_s = 0.25, value = 0.3 }]"),
            ("timing.accept_ms", "40.0"),
            ("cloud.exec.ms_at_n20", "2.0"),
        ],
    );
    let full = outcome("lqr-full", &[]);
    let rows: BTreeMap<&str, String> =
        run_parameters(&result(vec![changed.clone(), changed, full]))
            .into_iter()
            .collect();
    assert_eq!(
        rows["plant and controller"],
        "ball-and-beam, 20 Hz, horizons 6-10,15 (lqr-full: 6-22), per-horizon fan-out, \
         set-point limit 0.4 in local mode (lqr-full: none), requests' deadline_ms 30 (lqr-full: 45)"
    );
    assert_eq!(
        rows["reference"],
        "0 -&gt; +0.3 at 0.25 s, end 1 s (lqr-full: 0 -&gt; +0.52 at 0.5 s, end 1 s)"
    );
    assert_eq!(
        rows["acceptance"],
        "a response counts if latency + execution time &lt;= 40 ms (lqr-full: 50 ms (the period))"
    );
    assert_eq!(
        rows["execution time"],
        "2 ms x iterations x N / 20 (eq. exectime), iterations of that solver"
    );
    assert_eq!(rows["command"], "<code>harness paper --seed 7</code>");
}

#[test]
fn the_spec_facts_are_read_from_the_spec() {
    let o = outcome("assisted-shortest", &[]);
    let mut spec = o.run.prepared.spec().clone();
    assert_eq!(
        spec_text(&spec),
        "Q = diag(400, 5, 0), R = 0.25, |x1| <= 0.55, |u| <= 10"
    );
    spec.q[(0, 0)] = 100.0;
    spec.q[(0, 1)] = 1.0;
    spec.r[(0, 0)] = 2.0;
    spec.x_min[0] = -0.5;
    spec.x_max[0] = 0.6;
    spec.u_min[0] = f64::NEG_INFINITY;
    assert_eq!(
        spec_text(&spec),
        "Q = [[100, 1, 0], [0, 5, 0], [0, 0, 0]], R = 2, -0.5 <= x1 <= 0.6, u <= 10"
    );
    assert_eq!(x1_bounds(&[o], |_| true), "+-0.55");
}

#[test]
fn the_model_error_is_where_the_plant_differs_from_the_model() {
    let o = outcome("example-open-loop", &[]);
    assert_eq!(model_error(&o), "A[0][0] = 0.95");
    let nominal = outcome("example-continuous", &[("problem", "\"paper-example\"")]);
    assert_eq!(model_error(&nominal), "the nominal model");
    let linear_mpc = outcome("nonlinear-assisted-linear-mpc", &[]);
    assert_eq!(
        model_error(&linear_mpc),
        "the nonlinear dynamics of ball-and-beam-nonlinear"
    );
    let own = outcome("nonlinear-lqr-limited", &[]);
    assert_eq!(
        model_error(&own),
        "the nonlinear dynamics of ball-and-beam-nonlinear (the controller's own model)"
    );
    let linear_plant = outcome(
        "nonlinear-assisted-linear-mpc",
        &[("plant.problem", "\"ball-and-beam\"")],
    );
    assert_eq!(model_error(&linear_plant), "the nominal model");
}

/// The report of Table I's scenarios (cut to 1 s), laid out by headless Chromium in a
/// 1400 px window: the page is no wider than the window, no table is wider than the
/// page's column, and no cell of the metrics tables wraps to more than two lines.
#[test]
fn the_report_fits_a_1400_px_window_in_headless_chromium() {
    let names = crate::scenario::PAPER_SCENARIOS
        .iter()
        .chain(crate::scenario::EXTRA_SCENARIOS.iter());
    let html = paper_html(&result(names.map(|n| outcome(n, &[])).collect()));
    // Measured by a script the copy adds, which leaves its findings in the title.
    let probe = "<script>(function(){\
        var body=document.body.getBoundingClientRect().right-parseFloat(getComputedStyle(document.body).paddingRight);\
        var over=0,lines=0;\
        document.querySelectorAll('table').forEach(function(t){over=Math.max(over,t.getBoundingClientRect().right-body);});\
        document.querySelectorAll('table.metrics td').forEach(function(td){\
          var r=document.createRange();r.selectNodeContents(td);var tops={};\
          Array.prototype.forEach.call(r.getClientRects(),function(q){tops[Math.round(q.top)]=1;});\
          lines=Math.max(lines,Object.keys(tops).length);});\
        document.title='layout '+document.documentElement.scrollWidth+' '+window.innerWidth+' '+Math.ceil(over)+' '+lines;\
        })();</script></body>";
    let html = html.replace("</body>", probe);
    let dir = std::env::temp_dir().join(format!("harness-report-width-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("profile")).unwrap();
    let page = dir.join("report.html");
    std::fs::write(&page, html).unwrap();
    let out = std::process::Command::new(test_support::chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--hide-scrollbars",
            "--window-size=1400,1000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", dir.join("profile").display()))
        .arg(format!("file://{}", page.display()))
        .stderr(std::process::Stdio::null())
        .output()
        .expect("chromium starts");
    let _ = std::fs::remove_dir_all(&dir);
    let dom = String::from_utf8_lossy(&out.stdout);
    let title = dom
        .split("<title>layout ")
        .nth(1)
        .and_then(|t| t.split("</title>").next())
        .unwrap_or_else(|| panic!("the probe did not run: {}", &dom[..dom.len().min(500)]));
    let v: Vec<i64> = title.split(' ').map(|x| x.parse().unwrap()).collect();
    let (page_width, window, over, lines) = (v[0], v[1], v[2], v[3]);
    assert_eq!(window, 1400, "{title}");
    assert!(
        page_width <= window,
        "the page is {page_width} px wide in a {window} px window"
    );
    assert!(
        over <= 0,
        "a table reaches {over} px beyond the page's column"
    );
    assert!(
        lines <= 2,
        "a cell of the metrics tables wraps to {lines} lines"
    );
}
