//! `mpc-bench in-process`: `Engine::solve` of the request, one after another, with the
//! CPU time per request and what it costs on AWS Lambda.

use std::time::Instant;

use anyhow::Context;
use mpc_function::Engine;
use mpc_protocol::{SolveRequest, Status};

use crate::lambda;
use crate::workload::{self, PROBLEM, percentiles};

pub fn run(engine: &Engine, requests: &[SolveRequest], n: usize) -> anyhow::Result<()> {
    let problem = requests
        .first()
        .and_then(|r| r.problem.as_deref())
        .unwrap_or(PROBLEM);
    let dt_s = plant_model::catalog::get(problem)
        .with_context(|| format!("{problem} is not in the catalog"))?
        .dt_s;
    // Warm-up: builds one solver per (problem, N) and worker.
    for request in requests.iter().cycle().take(100) {
        let _ = engine.solve(request);
    }
    let mut times = Vec::with_capacity(n);
    let mut counts = [0usize; 4];
    let cpu_start = cpu_seconds()?;
    let mut solve_us = 0u64;
    for request in requests.iter().cycle().take(n) {
        let start = Instant::now();
        let response = engine.solve(request);
        times.push(start.elapsed());
        if let Ok(response) = response {
            for r in &response.results {
                counts[r.status as usize] += 1;
                solve_us += r.solve_time_us;
            }
        }
    }
    let cpu_ms = (cpu_seconds()? - cpu_start) * 1e3 / n as f64;
    let min = times.iter().min().copied().unwrap_or_default();
    let (median, p99, max) = percentiles(&mut times);
    let horizons = workload::horizon_count();
    println!(
        "in-process {horizons}-horizon request ({n} requests, {} worker threads, {} cores): median {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms, min {:.3} ms",
        engine.threads(),
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        min.as_secs_f64() * 1e3
    );
    println!("  CPU time per request (all threads): {cpu_ms:.3} ms");
    println!("  {}", lambda::cost(cpu_ms, dt_s));
    println!(
        "  sum of the {horizons} solve times per request: {:.3} ms",
        solve_us as f64 / 1e3 / n as f64
    );
    println!(
        "  statuses: optimal {}, infeasible {}, skipped {}, failed {}",
        counts[Status::Optimal as usize],
        counts[Status::Infeasible as usize],
        counts[Status::Skipped as usize],
        counts[Status::Failed as usize]
    );
    Ok(())
}

/// User plus system CPU time of this process so far, in seconds (`/proc/self/stat`, in
/// the kernel's clock ticks).
pub fn cpu_seconds() -> anyhow::Result<f64> {
    let stat = procfs::process::Process::myself()
        .and_then(|p| p.stat())
        .context("cannot read this process's CPU time from /proc/self/stat")?;
    Ok((stat.utime + stat.stime) as f64 / procfs::ticks_per_second() as f64)
}
