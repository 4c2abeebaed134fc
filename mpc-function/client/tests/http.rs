//! The client against a real HTTP/1.1 server on 127.0.0.1, written here by hand so that
//! every byte it answers is under the test's control.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mpc_client::{Client, ClientConfig, ClientError};
use mpc_protocol::{SolveRequest, Status};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};

/// One request as the server saw it.
#[derive(Debug, Clone)]
struct Recorded {
    method: String,
    path: String,
    /// Header names lowercased, values as sent.
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Recorded {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

/// What the server answers.
#[derive(Debug, Clone)]
struct Reply {
    status: u16,
    body: String,
    delay: Duration,
}

impl Reply {
    fn json(status: u16, body: &str) -> Self {
        Self {
            status,
            body: body.to_owned(),
            delay: Duration::ZERO,
        }
    }
}

type Handler = dyn Fn(&Recorded) -> Reply + Send + Sync;

/// A keep-alive HTTP/1.1 server that records requests and answers via a handler.
struct Server {
    addr: SocketAddr,
    requests: Arc<Mutex<Vec<Recorded>>>,
    connections: Arc<AtomicUsize>,
}

impl Server {
    async fn start(handler: impl Fn(&Recorded) -> Reply + Send + Sync + 'static) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("local addr");
        let requests = Arc::new(Mutex::new(Vec::new()));
        let connections = Arc::new(AtomicUsize::new(0));
        let handler: Arc<Handler> = Arc::new(handler);
        {
            let requests = Arc::clone(&requests);
            let connections = Arc::clone(&connections);
            tokio::spawn(async move {
                while let Ok((stream, _)) = listener.accept().await {
                    connections.fetch_add(1, Ordering::SeqCst);
                    tokio::spawn(serve(stream, Arc::clone(&handler), Arc::clone(&requests)));
                }
            });
        }
        Self {
            addr,
            requests,
            connections,
        }
    }

    fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    fn requests(&self) -> Vec<Recorded> {
        self.requests.lock().expect("requests lock").clone()
    }
}

/// Serves requests on one connection until the client closes it.
async fn serve(stream: TcpStream, handler: Arc<Handler>, requests: Arc<Mutex<Vec<Recorded>>>) {
    let mut stream = BufReader::new(stream);
    while let Some(request) = read_request(&mut stream).await {
        let reply = handler(&request);
        requests.lock().expect("requests lock").push(request);
        tokio::time::sleep(reply.delay).await;
        let head = format!(
            "HTTP/1.1 {} Whatever\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
            reply.status,
            reply.body.len()
        );
        let stream = stream.get_mut();
        if stream.write_all(head.as_bytes()).await.is_err()
            || stream.write_all(reply.body.as_bytes()).await.is_err()
        {
            return;
        }
    }
}

/// Reads one request (head and `content-length` body); `None` at end of stream.
async fn read_request(stream: &mut BufReader<TcpStream>) -> Option<Recorded> {
    let mut line = String::new();
    stream.read_line(&mut line).await.ok().filter(|&n| n > 0)?;
    let mut parts = line.split_whitespace();
    let method = parts.next()?.to_owned();
    let path = parts.next()?.to_owned();

    let mut headers = Vec::new();
    loop {
        let mut line = String::new();
        stream.read_line(&mut line).await.ok().filter(|&n| n > 0)?;
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        let (name, value) = line.split_once(':')?;
        headers.push((name.trim().to_ascii_lowercase(), value.trim().to_owned()));
    }
    let length = headers
        .iter()
        .find(|(name, _)| name == "content-length")
        .and_then(|(_, value)| value.parse::<usize>().ok())
        .unwrap_or(0);
    let mut body = vec![0; length];
    stream.read_exact(&mut body).await.ok()?;
    Some(Recorded {
        method,
        path,
        headers,
        body,
    })
}

fn request() -> SolveRequest {
    SolveRequest {
        problem: Some("paper-example".to_owned()),
        state: vec![1.0, 0.0],
        horizons: vec![1, 2],
        deadline_ms: Some(30.0),
        request_id: Some("r-7".to_owned()),
        seq: Some(7),
        ..SolveRequest::default()
    }
}

const SOLVE_RESPONSE: &str = r#"{
  "request_id": "r-7", "seq": 7, "problem": "paper-example",
  "results": [
    {"horizon": 1, "status": "infeasible", "iterations": 9, "solve_time_us": 85},
    {"horizon": 2, "status": "optimal", "cost": 12.3,
     "inputs": [[0.5], [0.25]], "states": [[1.0, 0.0], [0.9, 0.1], [0.8, 0.1]],
     "iterations": 11, "solve_time_us": 96}
  ],
  "total_time_us": 700
}"#;

fn client(url: &str, api_key: Option<&str>, timeout: Duration) -> Client {
    Client::new(ClientConfig {
        api_key: api_key.map(str::to_owned),
        timeout,
        ..ClientConfig::new(url)
    })
    .expect("valid config")
}

#[tokio::test]
async fn solve_posts_json_and_decodes_the_response() {
    let server = Server::start(|_| Reply::json(200, SOLVE_RESPONSE)).await;
    let client = client(&server.url(), None, Duration::from_secs(5));

    let response = client.solve(&request()).await.expect("solve");
    assert_eq!(response.seq, Some(7));
    assert_eq!(response.request_id.as_deref(), Some("r-7"));
    assert_eq!(response.results.len(), 2);
    assert_eq!(response.results[1].status, Status::Optimal);
    assert_eq!(
        response.results[1].inputs,
        Some(vec![vec![0.5], vec![0.25]].into())
    );

    let seen = server.requests();
    assert_eq!(seen.len(), 1);
    assert_eq!(seen[0].method, "POST");
    assert_eq!(seen[0].path, "/v1/solve");
    assert_eq!(seen[0].header("content-type"), Some("application/json"));
    assert_eq!(seen[0].header("authorization"), None);
    let sent: SolveRequest = serde_json::from_slice(&seen[0].body).expect("request JSON");
    assert_eq!(sent, request());
}

#[tokio::test]
async fn bearer_key_is_sent_when_configured() {
    let server = Server::start(|_| Reply::json(200, SOLVE_RESPONSE)).await;
    let client = client(&server.url(), Some("k-123"), Duration::from_secs(5));
    client.solve(&request()).await.expect("solve");
    assert_eq!(
        server.requests()[0].header("authorization"),
        Some("Bearer k-123")
    );
}

#[tokio::test]
async fn trailing_slash_in_base_url_gives_the_same_paths() {
    let server = Server::start(|request| match request.path.as_str() {
        "/health" => Reply::json(200, r#"{"status":"ok"}"#),
        "/v1/solve" => Reply::json(200, SOLVE_RESPONSE),
        _ => Reply::json(
            404,
            r#"{"error":{"code":"not_found","message":"no route"}}"#,
        ),
    })
    .await;
    let client = client(&format!("{}/", server.url()), None, Duration::from_secs(5));
    assert!(client.health().await.expect("health").is_ok());
    client.solve(&request()).await.expect("solve");
    let paths: Vec<String> = server.requests().into_iter().map(|r| r.path).collect();
    assert_eq!(paths, ["/health", "/v1/solve"]);
}

#[tokio::test]
async fn error_body_is_mapped_to_status_error() {
    let server = Server::start(|_| {
        Reply::json(
            422,
            r#"{"error":{"code":"invalid_dimension","message":"state has length 2, expected 3"}}"#,
        )
    })
    .await;
    let client = client(&server.url(), None, Duration::from_secs(5));
    let err = client.solve(&request()).await.unwrap_err();
    assert_eq!(
        err,
        ClientError::Status {
            status: 422,
            code: "invalid_dimension".to_owned(),
            message: "state has length 2, expected 3".to_owned(),
        }
    );
}

#[tokio::test]
async fn non_json_error_body_is_kept_as_raw_text() {
    let server = Server::start(|_| Reply::json(502, "bad gateway from proxy")).await;
    let client = client(&server.url(), None, Duration::from_secs(5));
    let err = client.solve(&request()).await.unwrap_err();
    assert_eq!(
        err,
        ClientError::Status {
            status: 502,
            code: ClientError::UNKNOWN_CODE.to_owned(),
            message: "bad gateway from proxy".to_owned(),
        }
    );
}

#[tokio::test]
async fn slow_server_gives_timeout() {
    let server = Server::start(|_| Reply {
        delay: Duration::from_secs(3),
        ..Reply::json(200, SOLVE_RESPONSE)
    })
    .await;
    let client = client(&server.url(), None, Duration::from_secs(5));

    let start = Instant::now();
    let err = client
        .solve_with_timeout(&request(), Duration::from_millis(150))
        .await
        .unwrap_err();
    assert_eq!(err, ClientError::Timeout);
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );

    // The configured timeout applies when none is given per request.
    let short = self::client(&server.url(), None, Duration::from_millis(150));
    let start = Instant::now();
    assert_eq!(short.health().await.unwrap_err(), ClientError::Timeout);
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
}

#[tokio::test]
async fn refused_connection_is_a_transport_error() {
    let addr = {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        listener.local_addr().expect("local addr")
    };
    let client = client(
        &format!("http://{addr}"),
        Some("k-123"),
        Duration::from_secs(5),
    );
    let err = client.solve(&request()).await.unwrap_err();
    match &err {
        ClientError::Transport(message) => {
            assert!(!message.contains("k-123"), "{message}");
        }
        other => panic!("expected a transport error, got {other:?}"),
    }
}

#[tokio::test]
async fn garbage_body_is_a_decode_error() {
    let server = Server::start(|_| Reply::json(200, "this is not json")).await;
    let client = client(&server.url(), None, Duration::from_secs(5));
    let err = client.solve(&request()).await.unwrap_err();
    match &err {
        ClientError::Decode(message) => assert!(message.contains("this is not json"), "{message}"),
        other => panic!("expected a decode error, got {other:?}"),
    }

    let wrong_shape = Server::start(|_| Reply::json(200, r#"{"status": 1}"#)).await;
    let client = self::client(&wrong_shape.url(), None, Duration::from_secs(5));
    assert!(matches!(
        client.health().await.unwrap_err(),
        ClientError::Decode(_)
    ));
}

#[tokio::test]
async fn connections_are_kept_alive_between_requests() {
    let server = Server::start(|_| Reply::json(200, SOLVE_RESPONSE)).await;
    let client = client(&server.url(), None, Duration::from_secs(5));
    for _ in 0..3 {
        client.solve(&request()).await.expect("solve");
    }
    // Errors also leave the connection reusable (their body is read in full).
    let failing =
        Server::start(|_| Reply::json(422, r#"{"error":{"code":"x","message":"y"}}"#)).await;
    let failing_client = self::client(&failing.url(), None, Duration::from_secs(5));
    for _ in 0..3 {
        assert!(failing_client.solve(&request()).await.is_err());
    }
    assert_eq!(server.requests().len(), 3);
    assert_eq!(server.connections.load(Ordering::SeqCst), 1);
    assert_eq!(failing.connections.load(Ordering::SeqCst), 1);
}

#[tokio::test]
async fn problems_lists_the_loaded_problems() {
    let server = Server::start(|_| {
        Reply::json(
            200,
            r#"{"problems":[{"name":"paper-example","states":2,"inputs":1,"outputs":2,
                "dt":0.05,"terminal":"invariant"}]}"#,
        )
    })
    .await;
    let client = client(&server.url(), None, Duration::from_secs(5));
    let problems = client.problems().await.expect("problems");
    assert_eq!(problems.problems.len(), 1);
    assert_eq!(problems.problems[0].name, "paper-example");
    assert_eq!(server.requests()[0].method, "GET");
    assert_eq!(server.requests()[0].path, "/v1/problems");
}

/// An `https` base URL opens a TLS session (the crypto provider is in place: no panic,
/// a ClientHello on the wire); a server that does not speak TLS is a transport error.
#[tokio::test]
async fn https_speaks_tls_and_a_plain_server_is_a_transport_error() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let first_byte = tokio::spawn(async move {
        let (mut stream, _) = listener.accept().await.unwrap();
        let mut byte = [0u8; 1];
        stream.read_exact(&mut byte).await.unwrap();
        // Not TLS: answer in plain HTTP, which the client cannot accept.
        let _ = stream
            .write_all(b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n")
            .await;
        byte[0]
    });
    let client = Client::new(ClientConfig::new(format!("https://{addr}"))).unwrap();
    let err = client.health().await.unwrap_err();
    assert!(matches!(err, ClientError::Transport(_)), "{err}");
    // 0x16: a TLS handshake record, the ClientHello.
    assert_eq!(first_byte.await.unwrap(), 0x16);
}
