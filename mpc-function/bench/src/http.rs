//! `mpc-bench http`: loopback HTTP round trips of the request, one after another; and
//! the server and client that the HTTP modes share.

use std::time::{Duration, Instant};

use anyhow::Context;
use mpc_client::{Client, ClientConfig};
use mpc_function::{AppOptions, AppState, Engine, serve};
use mpc_protocol::SolveRequest;

use crate::workload::percentiles;

/// Starts the server on 127.0.0.1:0 in this process; returns its URL.
pub async fn start_server(engine: Engine) -> anyhow::Result<String> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let state = AppState::new(
        engine,
        AppOptions {
            log_requests: false,
            ..AppOptions::default()
        },
    );
    tokio::spawn(serve(
        listener,
        state,
        std::future::pending(),
        Duration::from_secs(1),
    ));
    Ok(url)
}

/// The client of the HTTP modes (5 s timeout).
pub fn client(url: &str) -> anyhow::Result<Client> {
    Client::new(ClientConfig {
        timeout: Duration::from_secs(5),
        ..ClientConfig::new(url)
    })
    .context("cannot build the client")
}

pub async fn run(url: &str, requests: &[SolveRequest], n: usize) -> anyhow::Result<()> {
    let client = client(url)?;
    for request in requests.iter().cycle().take(100) {
        client.solve(request).await.context("warm-up request")?;
    }
    let mut times = Vec::with_capacity(n);
    for request in requests.iter().cycle().take(n) {
        let start = Instant::now();
        client.solve(request).await.context("request")?;
        times.push(start.elapsed());
    }
    let (median, p99, max) = percentiles(&mut times);
    println!(
        "loopback HTTP round trip ({n} sequential requests): median {median:.3} ms, p99 {p99:.3} ms, max {max:.3} ms"
    );
    Ok(())
}
