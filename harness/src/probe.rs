//! `harness probe URL --out trace.csv`: measures real round trips of a deployed
//! function, for replay with the `trace` latency model.
//!
//! Probes are sent one at a time, `interval_ms` apart (a probe slower than the interval
//! delays the next), each a real solve request; the CSV has the columns of
//! [`crate::trace::TRACE_HEADER`]. `rtt_ms` is what the `trace` model replays; it
//! includes the function's own time (`server_ms`), so a replay with the paper's
//! execution-time model on top counts the solve twice unless `exec = { kind = "fixed",
//! ms = 0 }` is set.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use mpc_protocol::SolveRequest;

use crate::backend::Http;
use crate::stats::quantile_sorted;
use crate::text::num;

/// What to send.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeOptions {
    /// Number of probes.
    pub count: usize,
    /// Time between the starts of two probes.
    pub interval: Duration,
    /// Per-probe timeout.
    pub timeout: Duration,
    /// The request sent (its `seq` is set per probe).
    pub request: SolveRequest,
}

/// The outcome of a probe run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeResult {
    /// The trace CSV.
    pub csv: String,
    /// Round trips of the successful probes, ms.
    pub rtts_ms: Vec<f64>,
    /// Failed probes.
    pub failures: usize,
}

impl ProbeResult {
    /// One line: count, failures, median and 95th percentile.
    pub fn summary(&self) -> String {
        let mut s = self.rtts_ms.clone();
        s.sort_by(f64::total_cmp);
        format!(
            "{} probes, {} failed; round trip median {} ms, 95% {} ms, max {} ms",
            self.rtts_ms.len() + self.failures,
            self.failures,
            num(quantile_sorted(&s, 0.5), 2),
            num(quantile_sorted(&s, 0.95), 2),
            num(s.last().copied().unwrap_or(f64::NAN), 2)
        )
    }
}

/// Sends the probes.
pub fn probe(http: &Http, options: &ProbeOptions, mut on_probe: impl FnMut(usize)) -> ProbeResult {
    let mut csv = format!("{}\n", crate::trace::TRACE_HEADER);
    let mut rtts_ms = Vec::new();
    let mut failures = 0;
    let start = Instant::now();
    for i in 0..options.count {
        let due = options.interval * u32::try_from(i).unwrap_or(u32::MAX);
        let elapsed = start.elapsed();
        if due > elapsed {
            std::thread::sleep(due - elapsed);
        }
        let mut request = options.request.clone();
        request.seq = Some(i as u64);
        request.request_id = Some(format!("probe-{i}"));
        let sent = start.elapsed().as_secs_f64();
        let t = Instant::now();
        let result = http.block_on(http.client().solve_with_timeout(&request, options.timeout));
        let rtt = t.elapsed().as_secs_f64() * 1000.0;
        match result {
            Ok(response) => {
                rtts_ms.push(rtt);
                let _ = writeln!(
                    csv,
                    "{i},{},{},{},ok",
                    num(sent, 3),
                    num(rtt, 3),
                    num(response.total_time_us as f64 / 1000.0, 3)
                );
            }
            Err(e) => {
                failures += 1;
                let why = e.to_string().replace([',', '\n', '\r'], " ");
                let _ = writeln!(csv, "{i},{},,,{why}", num(sent, 3));
            }
        }
        on_probe(i);
    }
    ProbeResult {
        csv,
        rtts_ms,
        failures,
    }
}
