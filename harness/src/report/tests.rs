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

/// The report of Table I's scenarios and the nonlinear section's (cut to 1 s, with the
/// counts of a full run written into the metrics tables, so that their numbers are as
/// wide as a real report's), laid out by headless Chromium in a 1400 px window: the page
/// is no wider than the window, every table sits in its scrolling box and no box reaches
/// beyond the page's column, the metrics tables fit the column without scrolling, no
/// cell's text takes more than one line (the prose aside: the run parameters' values and
/// the cells of class `text`), and no word or number of any cell is split over two lines
/// (at a hyphen aside).
#[test]
fn the_report_fits_a_1400_px_window_in_headless_chromium() {
    let names = crate::scenario::PAPER_SCENARIOS
        .iter()
        .chain(crate::scenario::EXTRA_SCENARIOS.iter());
    let mut scenarios: Vec<Outcome> = names.map(|n| outcome(n, &[])).collect();
    for o in &mut scenarios {
        let c = &mut o.metrics.invocations;
        (c.total, c.delivered, c.late, c.lost_outage) = (7440, 3497, 3497, 446);
        o.metrics.results.infeasible = 1043;
        o.metrics.results.discarded = 617;
        o.metrics.results.discarded_by_reason = [
            ("fingerprint", 182),
            ("model", 198),
            ("state_bound", 221),
            ("terminal", 16),
        ]
        .map(|(reason, n)| (reason.to_string(), n))
        .into();
    }
    let mut result = result(scenarios);
    result.nonlinear = crate::scenario::NONLINEAR_SCENARIOS
        .iter()
        .map(|n| outcome(n, &[]))
        .collect();
    let html = paper_html(&result);
    // Measured by a script the copy adds, which leaves its findings in the title (the
    // numbers) and in a <pre> (the cells at fault, one a line).
    let probe = r#"<pre id="probe"></pre><script>(function(){
        var col=document.body.getBoundingClientRect().right-parseFloat(getComputedStyle(document.body).paddingRight);
        var over=0,bare=0,scrolled=[],faults=[];
        function lines(range){var tops={};Array.prototype.forEach.call(range.getClientRects(),function(q){if(q.width>0)tops[Math.round(q.top)]=1;});return Object.keys(tops).length;}
        document.querySelectorAll('table').forEach(function(t){
          var box=t.parentElement;
          if(!box.classList.contains('table')){bare++;return;}
          over=Math.max(over,box.getBoundingClientRect().right-col);
          if(box.scrollWidth>box.clientWidth&&t.classList.contains('metrics'))scrolled.push(t.rows[0].textContent);
        });
        document.querySelectorAll('td,th').forEach(function(c){
          var text=c.textContent.trim();
          var prose=c.matches('.params td:last-child, td.text');
          var r=document.createRange();r.selectNodeContents(c);
          var size=parseFloat(getComputedStyle(c).fontSize);
          if(!prose&&(lines(r)>1||r.getBoundingClientRect().height>=2*size))faults.push('wraps: '+text);
          var walk=document.createTreeWalker(c,NodeFilter.SHOW_TEXT),node,m;
          while((node=walk.nextNode())){
            var re=/[^\s-]+/g;
            while((m=re.exec(node.data))){
              var w=document.createRange();w.setStart(node,m.index);w.setEnd(node,m.index+m[0].length);
              if(lines(w)>1)faults.push('splits '+m[0]+': '+text);
            }
          }
        });
        document.getElementById('probe').textContent=scrolled.map(function(s){return 'scrolls: '+s;}).concat(faults).join('\n');
        document.title='layout '+document.documentElement.scrollWidth+' '+window.innerWidth+' '+Math.ceil(over)+' '+bare+' '+document.querySelectorAll('td').length;
        })();</script></body>"#;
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
    let (page_width, window, over, bare, cells) = (v[0], v[1], v[2], v[3], v[4]);
    let faults = dom
        .split("<pre id=\"probe\">")
        .nth(1)
        .and_then(|t| t.split("</pre>").next())
        .expect("the probe's findings")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&");
    assert_eq!(window, 1400, "{title}");
    assert!(cells > 100, "only {cells} cells laid out");
    assert!(
        page_width <= window,
        "the page is {page_width} px wide in a {window} px window"
    );
    assert_eq!(bare, 0, "{bare} tables outside a scrolling box");
    assert!(
        over <= 0,
        "a table's box reaches {over} px beyond the page's column"
    );
    assert!(faults.is_empty(), "cells at fault:\n{faults}");
}
