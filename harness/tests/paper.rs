//! `harness paper` end to end, run once for every test of this file (the binary): the
//! paper's orderings, the files it writes (`harness/README.md`), the facts of the report,
//! and report.html in headless Chromium.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::harness_ok;
use serde_json::Value;

/// Runs `harness paper` once for every test of this file.
fn paper_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("harness-paper-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = harness_ok(&["paper", "--quiet", "--out", dir.to_str().unwrap()]);
        // stdout is table1.csv.
        let table = std::fs::read_to_string(dir.join("table1.csv")).unwrap();
        assert_eq!(String::from_utf8_lossy(&out.stdout), table);
        dir
    })
}

fn summary() -> Value {
    serde_json::from_str(&std::fs::read_to_string(paper_dir().join("summary.json")).unwrap())
        .unwrap()
}

fn metrics(summary: &Value, name: &str) -> Value {
    summary["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("{name} not in summary.json"))["metrics"]
        .clone()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn the_papers_orderings_hold() {
    let s = summary();
    let m = |n: &str| metrics(&s, n);
    // Fig. 5-I: the full-range LQR leaves +-0.55, the limited one does not.
    assert!(
        f(&m("lqr-full"), "max_abs_x1") > 0.55 + 1e-3,
        "{}",
        m("lqr-full")["max_abs_x1"]
    );
    assert!(
        f(&m("lqr-limited"), "max_abs_x1") <= 0.55,
        "{}",
        m("lqr-limited")["max_abs_x1"]
    );
    // No assisted scenario leaves +-0.55 by more than numerical tolerance.
    for name in [
        "assisted-longest",
        "assisted-shortest",
        "assisted-netdown",
        "assisted-lambda-a",
        "assisted-badnet-b",
        "assisted-badnet-b-edge",
    ] {
        let x = f(&m(name), "max_abs_x1");
        assert!(x <= 0.55 + 1e-6, "{name}: max |x1| = {x}");
    }
    // Without delay the MPC runs in closed loop in at least 95% of the samples.
    let pct = |n: &str| f(&m(n), "closed_loop_pct");
    assert!(
        pct("assisted-shortest") >= 95.0,
        "{}",
        pct("assisted-shortest")
    );
    assert!(
        pct("assisted-longest") >= 95.0,
        "{}",
        pct("assisted-longest")
    );
    // A connection loss and distribution B lower the closed-loop share ...
    assert!(pct("assisted-netdown") < pct("assisted-shortest") - 5.0);
    assert!(pct("assisted-badnet-b") < pct("assisted-lambda-a") - 5.0);
    // ... and the edge node recovers most of what B loses.
    let lost = pct("assisted-shortest") - pct("assisted-badnet-b");
    let recovered = pct("assisted-badnet-b-edge") - pct("assisted-badnet-b");
    assert!(
        recovered > 0.5 * lost,
        "edge recovers {recovered} of {lost} points"
    );
    // Distribution A costs little (the paper: "a small effect").
    assert!(pct("assisted-lambda-a") >= 90.0);
    // The LQR scenarios never ask the cloud.
    assert_eq!(f(&m("lqr-full"), "closed_loop_pct"), 0.0);
    assert_eq!(m("lqr-limited")["invocations"]["total"], 0);
    // Nothing an honest function sends is discarded.
    for name in harness::scenario::PAPER_SCENARIOS {
        assert_eq!(m(name)["results"]["discarded"], 0, "{name}");
    }
    // A wrong cloud: the ball stays on the beam, the unsafe answers are discarded for
    // their reasons, and the closed-loop share drops by at most the share of wrong
    // answers.
    let wrong = m("assisted-wrong-cloud");
    assert!(f(&wrong, "max_abs_x1") <= 0.55 + 1e-9, "{wrong}");
    let delivered = wrong["invocations"]["delivered"].as_f64().unwrap();
    let share = 100.0 * f(&wrong["invocations"], "wrong_delivered") / delivered;
    assert!(share > 15.0 && share < 25.0, "wrong share {share}");
    assert!(
        f(&wrong, "closed_loop_pct") >= pct("assisted-shortest") - share,
        "{wrong}"
    );
    for reason in ["fingerprint", "model", "state_bound"] {
        assert!(
            f(&wrong["results"]["discarded_by_reason"], reason) > 0.0,
            "{reason}: {wrong}"
        );
    }
    // The longest-horizon run uses the 19-22 group, the shortest mostly 6.
    assert!(f(&m("assisted-longest")["horizon_groups"], "h19_22") > 0.9);
    assert!(f(&m("assisted-shortest")["horizon_groups"], "h6") > 0.5);
}

#[test]
fn table1_and_trajectories_have_the_documented_shape() {
    let dir = paper_dir();
    let table = std::fs::read_to_string(dir.join("table1.csv")).unwrap();
    let mut lines = table.lines();
    assert_eq!(
        lines.next(),
        Some("scenario,closed_loop_pct,h6,h7_9,h10_12,h13_15,h16_18,h19_22")
    );
    let names: Vec<&str> = lines.map(|l| l.split(',').next().unwrap()).collect();
    let want: Vec<&str> = harness::scenario::PAPER_SCENARIOS
        .iter()
        .chain(&harness::scenario::EXTRA_SCENARIOS)
        .copied()
        .collect();
    assert_eq!(names, want);
    for name in want {
        let csv = std::fs::read_to_string(dir.join(format!("{name}.csv"))).unwrap();
        let mut rows = csv.lines();
        assert_eq!(
            rows.next(),
            Some("t,r,x1,x2,x3,u,mode,horizon,beta"),
            "{name}"
        );
        // 0 to 12 s at 20 Hz.
        assert_eq!(rows.count(), 241, "{name}");
    }
    for stem in [
        "fig5",
        "fig6_exec_times",
        "fig7_latency",
        "example_horizons",
        "example_connection_loss",
    ] {
        for ext in ["svg", "png"] {
            let len = std::fs::metadata(dir.join(format!("{stem}.{ext}"))).map_or(0, |m| m.len());
            assert!(len > 5_000, "{stem}.{ext} is {len} bytes");
        }
    }
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    for needle in [
        "fig5.png",
        "fig6_exec_times.png",
        "fig7_latency.png",
        "example_horizons.png",
        "example_connection_loss.png",
        "table1.csv",
        "harness paper --seed 1",
    ] {
        assert!(
            html.contains(needle),
            "report.html does not mention {needle}"
        );
    }
    assert!(
        !html.contains("does not hold"),
        "an ordering of the paper does not hold; see report.html"
    );
}

#[test]
fn the_report_has_a_nonlinear_section_with_its_scenarios() {
    let dir = paper_dir();
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let start = html
        .find("<h2>Beyond the paper: the nonlinear ball and beam</h2>")
        .expect("report.html has the nonlinear section");
    let section = &html[start..start + html[start..].find("<h2>Files</h2>").unwrap()];
    let scenarios = harness::scenario::NONLINEAR_SCENARIOS;
    for name in scenarios {
        assert!(
            section.contains(&format!("<tr><td>{name}</td>")),
            "no table row for {name}"
        );
        assert!(
            section.contains(&format!("<li>{name}: ")),
            "no text for {name}"
        );
        assert!(
            section.contains(&format!("href=\"{name}.csv\"")),
            "no file for {name}"
        );
    }
    assert!(section.contains("nonlinear_ball_position.png"));
    assert!(section.contains("+-0.55 m ends of the beam"));
    // The nonlinear MPC's runs say what the execution-time model counts.
    let sqp = section
        .lines()
        .find(|l| l.starts_with("<li>nonlinear-assisted-shortest: "))
        .unwrap();
    assert!(
        sqp.contains("counts the interior-point iterations of every QP of the SQP"),
        "{sqp}"
    );
    // The true plant is named, not as matrix entries.
    assert!(
        section
            .contains("<td class=\"text\">the nonlinear dynamics of ball-and-beam-nonlinear</td>")
    );
    for ext in ["svg", "png"] {
        let len = std::fs::metadata(dir.join(format!("nonlinear_ball_position.{ext}")))
            .map_or(0, |m| m.len());
        assert!(len > 5_000, "nonlinear_ball_position.{ext} is {len} bytes");
    }

    // The text's numbers are the run's: max |x1| and the samples off the beam of the
    // assisted linear MPC, counted here from its trajectory.
    let s = summary();
    let entry = |name: &str| -> Value {
        s["nonlinear"]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["name"] == name)
            .unwrap_or_else(|| panic!("{name} not under nonlinear in summary.json"))
            .clone()
    };
    let assisted = entry("nonlinear-assisted-linear-mpc");
    assert_eq!(assisted["problem"], "ball-and-beam");
    assert_eq!(assisted["plant"], "ball-and-beam-nonlinear");
    let csv = std::fs::read_to_string(dir.join("nonlinear-assisted-linear-mpc.csv")).unwrap();
    let off = csv
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap().abs() > 0.55 + 1e-6)
        .count();
    assert!(
        off > 0,
        "the assisted linear MPC keeps the ball on the beam"
    );
    assert_eq!(assisted["nonlinear"]["samples_outside_x1"], off);
    let max = f(&assisted["metrics"], "max_abs_x1");
    let text = section
        .lines()
        .find(|l| l.starts_with("<li>nonlinear-assisted-linear-mpc: "))
        .unwrap();
    let max_text = format!("{max:.4}");
    assert!(
        text.contains(&format!("max |x1| = {}", max_text.trim_end_matches('0'))),
        "{text}"
    );
    assert!(
        text.contains(&format!("off the beam in {off} of 241 samples")),
        "{text}"
    );
    let nominal = entry("nonlinear-assisted-linear-mpc-nominal");
    assert_eq!(nominal["plant"], "ball-and-beam");
    assert_eq!(nominal["nonlinear"]["samples_outside_x1"], 0);
    assert!(text.contains("nonlinear-assisted-linear-mpc-nominal, the same on ball-and-beam"));

    let table = std::fs::read_to_string(dir.join("nonlinear.csv")).unwrap();
    let mut lines = table.lines();
    assert_eq!(lines.next(), Some(harness::output::NONLINEAR_HEADER));
    let rows: Vec<&str> = lines.map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(
        rows,
        [
            scenarios[0],
            scenarios[1],
            "nonlinear-assisted-linear-mpc-nominal",
            scenarios[2],
            scenarios[3],
            scenarios[4],
        ]
    );
    // Table I is the paper's alone.
    let table1 = std::fs::read_to_string(dir.join("table1.csv")).unwrap();
    assert!(!table1.contains("nonlinear"));
}

#[test]
fn report_opens_in_headless_chromium_and_shows_the_figures() {
    let dir = paper_dir();
    let profile = std::env::temp_dir().join(format!("harness-chromium-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&profile);
    std::fs::create_dir_all(&profile).unwrap();
    let shot = dir.join("report-screenshot.png");
    let _ = std::fs::remove_file(&shot);
    let url = format!("file://{}", dir.join("report.html").display());
    let mut child = Command::new(test_support::chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--hide-scrollbars",
            "--window-size=1280,9000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("chromium starts");
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = std::fs::remove_dir_all(&profile);
    let file = std::fs::File::open(&shot).expect("chromium wrote a screenshot");
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    let pixels = (info.width * info.height) as usize;
    let (mut non_white, mut colored) = (0usize, 0usize);
    for px in buf[..pixels * channels].chunks(channels) {
        let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
        if r < 240 || g < 240 || b < 240 {
            non_white += 1;
        }
        // Saturated pixels: the figures' lines and bars (text and tables are gray).
        if r.max(g).max(b) - r.min(g).min(b) > 90 {
            colored += 1;
        }
    }
    assert!(
        info.width >= 1000 && info.height >= 5000,
        "{}x{}",
        info.width,
        info.height
    );
    assert!(
        non_white > pixels / 20,
        "page almost blank: {non_white} of {pixels} pixels drawn"
    );
    assert!(
        colored > 50_000,
        "figures not shown: only {colored} colored pixels"
    );
}

/// The same seed gives byte-identical outputs, without running the paper twice:
/// `harness run` of a scenario with random draws, in a process of its own, writes the
/// same trajectory and invocations as that scenario's run inside `harness paper`
/// (where the others run in parallel), through the same writer.
#[test]
fn harness_run_writes_the_same_bytes_as_the_papers_run() {
    let paper = paper_dir();
    for name in [
        "assisted-badnet-b",
        "assisted-lambda-a",
        "assisted-wrong-cloud",
        "nonlinear-assisted-linear-mpc",
    ] {
        let dir =
            std::env::temp_dir().join(format!("harness-paper-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        harness_ok(&["run", name, "--seed", "1", "--out", dir.to_str().unwrap()]);
        for file in [format!("{name}.csv"), format!("invocations/{name}.csv")] {
            let a = std::fs::read(paper.join(&file)).unwrap();
            let b = std::fs::read(dir.join(&file)).unwrap();
            assert!(
                a == b,
                "{file} differs between harness paper and harness run"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
