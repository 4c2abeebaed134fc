//! Wall time of one [`HttpTransport::exchange`] against a loopback server that answers
//! at once: the transport's own overhead on top of the function's solve time (one
//! request, and the 17 concurrent per-horizon requests of horizons 6-22).

use std::hint::black_box;
use std::time::Duration;

use controller_fmu::core::{Node, Outgoing};
use controller_fmu::transport::{HttpConfig, HttpTransport, Transport};
use criterion::{Criterion, criterion_group, criterion_main};
use mpc_protocol::SolveRequest;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

/// An HTTP/1.1 keep-alive server answering every request with the same small body.
fn start_server() -> (String, tokio::runtime::Runtime) {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let listener = runtime
        .block_on(TcpListener::bind("127.0.0.1:0"))
        .expect("bind");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let body = r#"{"seq":1,"problem":"ball-and-beam","results":[{"horizon":6,"status":"infeasible","iterations":1,"solve_time_us":1}],"total_time_us":1}"#;
    let reply = format!(
        "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    runtime.spawn(async move {
        while let Ok((mut stream, _)) = listener.accept().await {
            let reply = reply.clone();
            tokio::spawn(async move {
                let mut buf = Vec::new();
                let mut chunk = [0u8; 8192];
                loop {
                    // Requests are small: head and body arrive together; answer each one.
                    let Ok(n) = stream.read(&mut chunk).await else {
                        return;
                    };
                    if n == 0 {
                        return;
                    }
                    buf.extend_from_slice(&chunk[..n]);
                    while let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                        let head = String::from_utf8_lossy(&buf[..end]).to_ascii_lowercase();
                        let len: usize = head
                            .lines()
                            .find_map(|l| l.strip_prefix("content-length:"))
                            .and_then(|v| v.trim().parse().ok())
                            .unwrap_or(0);
                        if buf.len() < end + 4 + len {
                            break;
                        }
                        buf.drain(..end + 4 + len);
                        if stream.write_all(reply.as_bytes()).await.is_err() {
                            return;
                        }
                    }
                }
            });
        }
    });
    (url, runtime)
}

fn requests(horizons: &[u32]) -> Vec<Outgoing> {
    horizons
        .iter()
        .map(|&h| Outgoing {
            node: Node::Cloud,
            request: SolveRequest {
                problem: Some("ball-and-beam".into()),
                state: vec![0.1, 0.0, 0.0],
                reference: Some(vec![0.52, 0.0, 0.0]),
                horizons: vec![h],
                deadline_ms: Some(45.0),
                seq: Some(1),
                ..SolveRequest::default()
            },
        })
        .collect()
}

fn exchange(c: &mut Criterion) {
    let (url, _server) = start_server();
    let mut transport = HttpTransport::new(HttpConfig {
        cloud_url: Some(url),
        ..HttpConfig::default()
    })
    .expect("transport");
    let per_horizon: Vec<u32> = (6..=22).collect();
    for (name, horizons) in [("1 request", vec![6]), ("17 requests", per_horizon)] {
        c.bench_function(&format!("exchange loopback, {name}"), |b| {
            b.iter_batched(
                || requests(&horizons),
                |outgoing| {
                    let arrived = transport.exchange(outgoing, Duration::from_secs(1));
                    assert_eq!(arrived.len(), horizons.len());
                    black_box(arrived)
                },
                criterion::BatchSize::SmallInput,
            );
        });
    }
}

criterion_group!(benches, exchange);
criterion_main!(benches);
