//! `mpc-bench cold-start`: the `mpc-function` binary started again and again, timed from
//! process start to its first `/health` answer and to its first answered request.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command as Process, Stdio};
use std::time::Instant;

use anyhow::{Context, bail};
use mpc_function::SolverKind;

use crate::workload::{self, Reference, States, percentiles};

/// Starts the `mpc-function` binary `runs` times and times process start to its first
/// `/health` answer and to its first answered request (the nominal one of
/// [`workload::requests`]); prints medians and maxima.
pub fn run(
    runs: usize,
    binary: Option<PathBuf>,
    solver: SolverKind,
    derive: bool,
) -> anyhow::Result<()> {
    let binary = match binary {
        Some(b) => b,
        None => std::env::current_exe()?
            .parent()
            .context("no executable directory")?
            .join("mpc-function"),
    };
    let size = std::fs::metadata(&binary)
        .with_context(|| {
            format!(
                "{} (build it with cargo build --release -p mpc-function)",
                binary.display()
            )
        })?
        .len();
    let body = serde_json::to_string(
        &workload::requests(workload::PROBLEM, States::Nominal, Reference::Fixed, 1)[0],
    )?;
    let post = format!(
        "POST /v1/solve HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let exchange = |addr: &str, request: &str| -> anyhow::Result<String> {
        let mut stream = TcpStream::connect(addr)?;
        stream.write_all(request.as_bytes())?;
        let mut answer = String::new();
        stream.read_to_string(&mut answer)?;
        Ok(answer)
    };
    let (mut health, mut first) = (Vec::new(), Vec::new());
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        let mut args = vec![
            "--listen",
            "127.0.0.1:0",
            "--quiet",
            "--solver",
            solver.name(),
        ];
        if !derive {
            args.push("--solve-every-horizon");
        }
        let mut child = Process::new(&binary)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("cannot start {}", binary.display()))?;
        let stdout = child.stdout.take().context("no stdout")?;
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line)?;
        let addr = line
            .trim()
            .rsplit("http://")
            .next()
            .context("no listening line")?
            .to_owned();
        let answer = exchange(
            &addr,
            "GET /health HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n",
        );
        health.push(start.elapsed());
        let solved = exchange(&addr, &post);
        first.push(start.elapsed());
        let _ = child.kill();
        let _ = child.wait();
        if !answer?.starts_with("HTTP/1.1 200") || !solved?.starts_with("HTTP/1.1 200") {
            bail!("the function did not answer 200");
        }
    }
    let (h50, _, hmax) = percentiles(&mut health);
    let (f50, _, fmax) = percentiles(&mut first);
    println!(
        "cold start of {} ({:.1} MB, {} runs): process start to first /health answer median {h50:.1} ms (max {hmax:.1}), to first answered {}-horizon request median {f50:.1} ms (max {fmax:.1})",
        binary.display(),
        size as f64 / 1e6,
        runs.max(1),
        workload::horizon_count()
    );
    Ok(())
}
