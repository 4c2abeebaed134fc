//! `mpc-bench costly`: normal requests while costly inline specs are designed.
//!
//! Six distinct costly inline specs are posted at once (two 20- and 19-state linear
//! chains with a terminal set, two nonlinear ball-and-beam specs with 1000 and 999
//! integrator sub-steps, two whose first expression is a chain of 8000 terms), while the
//! normal request of the workload is sent open loop at `--rate`. Printed: what each
//! costly request was answered and when, the normal requests' statuses and latency
//! percentiles during that time, and the process's CPU time in the second that starts
//! one second after the last costly answer, with no request in flight (the server runs
//! in this process, so that is what it still computes).

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use mpc_client::{Client, ClientConfig, ClientError};
use mpc_protocol::SolveRequest;
use plant_model::catalog;

use crate::in_process::cpu_seconds;
use crate::workload::percentiles;

/// The six costly inline requests (module docs), with a label each.
fn costly_requests() -> anyhow::Result<Vec<(String, SolveRequest)>> {
    let mut specs: Vec<(String, serde_json::Value)> = Vec::new();
    for states in [20, 19] {
        specs.push((
            format!("{states}-state chain"),
            test_support::linear_chain_spec(states),
        ));
    }
    let nonlinear = serde_json::to_value(
        catalog::raw("ball-and-beam-nonlinear").context("the catalog's nonlinear spec")?,
    )?;
    for substeps in [1000, 999] {
        let mut spec = nonlinear.clone();
        spec["name"] = format!("substeps-{substeps}").into();
        spec["dynamics"]["integrator"]["substeps"] = substeps.into();
        specs.push((format!("substeps = {substeps}"), spec));
    }
    for (i, term) in ["+0", "-0"].into_iter().enumerate() {
        let mut spec = nonlinear.clone();
        spec["name"] = format!("terms-{i}").into();
        spec["dynamics"]["f"][0] = format!("v{}", term.repeat(8000)).into();
        specs.push((format!("8000 terms `{term}`"), spec));
    }
    specs
        .into_iter()
        .map(|(label, spec)| {
            let states = spec["dynamics"]["states"]
                .as_array()
                .map_or_else(|| spec["A"].as_array().map_or(0, Vec::len), Vec::len);
            let request = serde_json::json!({
                "spec": spec,
                "state": vec![0.0; states],
                "horizons": [6, 10],
            });
            Ok((label, serde_json::from_value(request)?))
        })
        .collect()
}

pub async fn run(url: &str, normal: &[SolveRequest], rate: f64) -> anyhow::Result<()> {
    if !(rate.is_finite() && rate > 0.0) {
        bail!("--rate must be positive");
    }
    let client = crate::http::client(url)?;
    for request in normal.iter().cycle().take(100) {
        client.solve(request).await.context("warm-up request")?;
    }
    let costly_client = Client::new(ClientConfig {
        timeout: Duration::from_secs(30),
        ..ClientConfig::new(url)
    })?;
    let t0 = Instant::now();
    let costly: Vec<_> = costly_requests()?
        .into_iter()
        .map(|(label, request)| {
            let client = costly_client.clone();
            tokio::spawn(async move {
                let answer = client.solve(&request).await;
                (label, answer, t0.elapsed())
            })
        })
        .collect();
    let all_costly = tokio::spawn(futures_join(costly));
    // Normal requests, open loop, until every costly one is answered.
    let period = Duration::from_secs_f64(1.0 / rate);
    let mut normal_answers = Vec::new();
    let mut i = 0usize;
    while !all_costly.is_finished() {
        let request = normal[i % normal.len()].clone();
        let client = client.clone();
        normal_answers.push(tokio::spawn(async move {
            let sent = Instant::now();
            let result = client.solve(&request).await;
            (result.map(|_| ()), sent.elapsed())
        }));
        i += 1;
        tokio::time::sleep(period).await;
    }
    let answered = all_costly.await.context("costly requests")?;
    let last = answered
        .iter()
        .map(|(_, _, at)| *at)
        .max()
        .unwrap_or_default();
    for (label, answer, at) in &answered {
        let what = match answer {
            Ok(response) => format!("200 ({} horizons)", response.results.len()),
            Err(ClientError::Status {
                status,
                code,
                message,
            }) => format!("{status} {code}: {}", clip(message)),
            Err(e) => format!("error: {e}"),
        };
        println!(
            "  costly {label}: {what}, at {:.0} ms",
            at.as_secs_f64() * 1e3
        );
    }
    let mut times = Vec::new();
    let mut failures = 0usize;
    for handle in normal_answers {
        let (result, latency) = handle.await.context("normal request")?;
        if result.is_err() {
            failures += 1;
        }
        times.push(latency);
    }
    let count = times.len();
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "normal requests while the costly ones were answered ({count} at {rate} req/s, {failures} not 200): p50 {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms"
    );
    // Nothing in flight now: what the process computes from 1 s after the last costly
    // answer for one second.
    let quiet_from = t0 + last + Duration::from_secs(1);
    tokio::time::sleep_until(quiet_from.into()).await;
    let before = cpu_seconds()?;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let cpu = cpu_seconds()? - before;
    println!(
        "CPU time of the process in the second from 1 s after the last costly answer ({:.0} ms): {:.0} ms",
        last.as_secs_f64() * 1e3,
        cpu * 1e3
    );
    Ok(())
}

/// Awaits every handle, in order.
async fn futures_join<T>(handles: Vec<tokio::task::JoinHandle<T>>) -> Vec<T> {
    let mut out = Vec::with_capacity(handles.len());
    for handle in handles {
        if let Ok(value) = handle.await {
            out.push(value);
        }
    }
    out
}

/// A message cut to 160 characters for the table.
fn clip(message: &str) -> String {
    match message.char_indices().nth(160) {
        Some((at, _)) => format!("{}...", &message[..at]),
        None => message.to_owned(),
    }
}
