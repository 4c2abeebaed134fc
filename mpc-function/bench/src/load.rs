//! `mpc-bench load`: constant-rate load over loopback HTTP, open loop; latency
//! percentiles and the server's RSS along the run.

use std::time::Duration;

use anyhow::{Context, bail};
use mpc_protocol::SolveRequest;

use crate::http::client;
use crate::workload::percentiles;

pub async fn run(
    url: &str,
    requests: &[SolveRequest],
    rate: f64,
    duration_s: f64,
    server_pid: Option<u32>,
) -> anyhow::Result<()> {
    if !(rate.is_finite() && rate > 0.0 && duration_s.is_finite() && duration_s > 0.0) {
        bail!("--rate and --duration-s must be positive");
    }
    let client = client(url)?;
    for request in requests.iter().cycle().take(200) {
        client.solve(request).await.context("warm-up request")?;
    }
    let total = (rate * duration_s).round() as usize;
    let period = Duration::from_secs_f64(1.0 / rate);
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Duration, bool)>();
    // Collected as they come into storage allocated up front, so that the RSS readings
    // show the server's memory, not this benchmark's growing list of latencies.
    // (Filled with zeros, not just reserved: reserved pages count only once touched.)
    let mut times = vec![Duration::ZERO; total];
    let collector = tokio::spawn(async move {
        let mut count = 0usize;
        let mut errors = 0usize;
        while let Some((latency, ok)) = rx.recv().await {
            if let Some(slot) = times.get_mut(count) {
                *slot = latency;
            }
            count += 1;
            if !ok {
                errors += 1;
            }
        }
        times.truncate(count);
        (times, errors)
    });
    let mut rss = vec![rss_kib(server_pid)?];
    let t0 = tokio::time::Instant::now();
    let mut max_lag = Duration::ZERO;
    for (i, request) in requests.iter().cycle().take(total).enumerate() {
        let scheduled = t0 + period.mul_f64(i as f64);
        tokio::time::sleep_until(scheduled).await;
        // Timed from the actual send: tokio's timer wakes up to a millisecond late, which
        // is the generator's lag, not the server's latency. Sending never waits for
        // responses (open loop), so slow responses still cannot hold requests back.
        let sent = tokio::time::Instant::now();
        max_lag = max_lag.max(sent - scheduled);
        if i > 0 && i % (total / 4).max(1) == 0 {
            rss.push(rss_kib(server_pid)?);
        }
        let client = client.clone();
        let request = request.clone();
        let tx = tx.clone();
        tokio::spawn(async move {
            let result = client.solve(&request).await;
            let _ = tx.send((sent.elapsed(), result.is_ok()));
        });
    }
    drop(tx);
    let (mut times, errors) = collector.await.context("collector")?;
    let elapsed = t0.elapsed().as_secs_f64();
    rss.push(rss_kib(server_pid)?);
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "load {rate} req/s for {duration_s} s ({} requests in {elapsed:.1} s, {errors} errors): p50 {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms (largest send lag {:.3} ms)",
        times.len(),
        max_lag.as_secs_f64() * 1e3
    );
    let readings: Vec<String> = rss
        .into_iter()
        .map(|kib| format!("{:.1} MiB", kib as f64 / 1024.0))
        .collect();
    println!(
        "  RSS{} at 0, 25, 50, 75, 100 % of the run: {}",
        server_pid.map_or_else(String::new, |p| format!(" of pid {p}")),
        readings.join(", ")
    );
    Ok(())
}

/// Resident set size in KiB of a process, this one by default (`VmRSS` of
/// `/proc/<pid>/status`); an error, not a made-up figure, when it cannot be read.
fn rss_kib(pid: Option<u32>) -> anyhow::Result<u64> {
    let process = match pid {
        Some(pid) => i32::try_from(pid)
            .context("--server-pid is not a process id")
            .and_then(|pid| Ok(procfs::process::Process::new(pid)?)),
        None => Ok(procfs::process::Process::myself()?),
    };
    let which = pid.map_or_else(|| "this process".to_owned(), |p| format!("pid {p}"));
    process
        .and_then(|p| Ok(p.status()?))
        .and_then(|status| status.vmrss.context("no VmRSS line"))
        .with_context(|| format!("cannot read the RSS of {which} from /proc"))
}
