//! Connections that never finish a request: a flood of half-open ones cannot lock real
//! clients or health out (the oldest half-open one is closed for each newcomer at the
//! limit), a header or body sent too slowly is cut off, and one connection cannot buffer
//! more than its share of request bodies.

use super::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::proto as pb;
use rowguard::service::{ConnectionLimits, ServeConfig};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

fn limited(limits: ConnectionLimits) -> ServeConfig {
    ServeConfig {
        connections: limits,
        ..ServeConfig::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_open_connections_do_not_lock_clients_out() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start_with(limited(ConnectionLimits {
        max_connections: 30,
        ..ConnectionLimits::default()
    }))
    .await;
    // Ten times the limit on each port, sending nothing (REST: half a header). (The test
    // process holds both ends: 600 of its own descriptors and at most 60 of the server's.)
    let mut held = Vec::new();
    for _ in 0..300 {
        let mut rest = TcpStream::connect(server.http_addr).await.unwrap();
        let _ = rest
            .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            .await;
        held.push(rest);
        held.push(TcpStream::connect(server.grpc_addr).await.unwrap());
    }
    // A new client on each transport is served, and health answers.
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let t0 = Instant::now();
    let health = http.get(format!("{base}/healthz")).send().await.unwrap();
    assert_eq!(health.status(), 200);
    eprintln!("health with the ports full: {:?}", t0.elapsed());
    common::open_rest(&http, &base, PlannerKind::Fsm).await;
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    for transport in ["grpc", "rest"] {
        let refused = metric(
            &server,
            &format!("rowguard_connections_refused_total{{transport=\"{transport}\"}}"),
        );
        assert!(refused >= 250.0, "{transport}: {refused} refused");
        let open = open_connections(&server, transport);
        assert!(open <= 30.0, "{transport}: {open} open");
    }
    drop(held);
    server.shutdown().await;
}

/// Reads until the server closes `s` or `within` passes; whether it closed.
async fn closed_within(s: &mut TcpStream, within: Duration) -> bool {
    let mut buf = [0u8; 4096];
    let end = Instant::now() + within;
    loop {
        match tokio::time::timeout_at(end.into(), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return true,
            Ok(Ok(_)) => continue,
            Err(_) => return false,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_headers_and_bodies_are_cut_off() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start_with(limited(ConnectionLimits {
        header_timeout_s: 0.5,
        body_timeout_s: 0.5,
        ..ConnectionLimits::default()
    }))
    .await;
    // Half a header, then nothing.
    let mut slow = TcpStream::connect(server.http_addr).await.unwrap();
    slow.write_all(b"POST /v1/sessions HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    assert!(
        closed_within(&mut slow, Duration::from_secs(5)).await,
        "REST header"
    );
    // A gRPC connection that never sends a request.
    let mut idle = TcpStream::connect(server.grpc_addr).await.unwrap();
    assert!(
        closed_within(&mut idle, Duration::from_secs(5)).await,
        "gRPC preface"
    );
    // A whole header, then a tenth of the body it announces.
    let mut body = TcpStream::connect(server.http_addr).await.unwrap();
    body.write_all(
        b"POST /v1/sessions HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{\"planner\":",
    )
    .await
    .unwrap();
    let mut answer = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(5), body.read_to_end(&mut answer)).await;
    let answer = String::from_utf8_lossy(&answer);
    assert!(answer.starts_with("HTTP/1.1 4"), "{answer}");
    assert!(answer.contains("body_timeout_s"), "{answer}");
    // A kept-alive connection idle after its answer is closed too.
    let mut kept = TcpStream::connect(server.http_addr).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    assert!(
        closed_within(&mut kept, Duration::from_secs(5)).await,
        "keep-alive"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_connection_buffers_at_most_its_limit() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start_with(ServeConfig {
        max_message_bytes: 1 << 20,
        connections: ConnectionLimits {
            max_buffered_bytes: 64 * 1024,
            ..ConnectionLimits::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let big = lidar_frame(20_000);
    let e = common::decide(&mut c, &id, big).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("max_buffered_bytes"),
        "{}",
        e.message()
    );
    // Within the limit, the connection carries on.
    let d = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    assert_eq!(d.frame_index, 0);
    server.shutdown().await;
}

/// The value of the metric line that starts with `series` (its name and labels).
fn metric(server: &rowguard::service::RunningServer, series: &str) -> f64 {
    server
        .core
        .metrics()
        .render()
        .lines()
        .find(|l| l.starts_with(series))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN)
}

/// The open connections of `transport`, from the metrics.
fn open_connections(server: &rowguard::service::RunningServer, transport: &str) -> f64 {
    metric(
        server,
        &format!("rowguard_connections{{transport=\"{transport}\"}}"),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_http2_connections_are_closed_and_streams_are_not_idle() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let mut config = limited(ConnectionLimits {
        idle_timeout_s: 0.5,
        ..ConnectionLimits::default()
    });
    // The idle timeout is never below the request timeout plus the body's.
    config.core.request_timeout_s = 0.2;
    config.connections.body_timeout_s = 0.2;
    let server = common::start_with(config).await;
    // One call, then nothing: the connection is closed.
    let mut idle = common::grpc(&server).await;
    common::open(&mut idle, PlannerKind::Fsm).await;
    assert_eq!(open_connections(&server, "grpc"), 1.0);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(
        open_connections(&server, "grpc"),
        0.0,
        "the idle connection stays"
    );
    // A Drive stream open and quiet is a request in progress: its connection stays.
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let mut replies = c
        .drive(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    tx.send(pb::DriveRequest {
        session_id: id.clone(),
        frame: Some(common::frame(1.0)),
    })
    .await
    .unwrap();
    assert!(replies.message().await.unwrap().is_some());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    tx.send(pb::DriveRequest {
        session_id: id,
        frame: Some(common::frame(2.0)),
    })
    .await
    .unwrap();
    let d = replies.message().await.unwrap().unwrap().decision.unwrap();
    assert_eq!(d.frame_index, 1);
    drop(tx);
    server.shutdown().await;
}

/// A frame carrying `points` lidar points (12 bytes each), all at the origin.
fn lidar_frame(points: u32) -> pb::Frame {
    let mut f = common::frame(1.0);
    f.lidar = vec![common::lidar_batch(points, vec![0u8; 12 * points as usize])];
    f
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn all_connections_together_buffer_at_most_their_limit() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start_with(ServeConfig {
        max_message_bytes: 1 << 20,
        connections: ConnectionLimits {
            max_buffered_bytes: 1 << 20,
            max_buffered_bytes_total: 512 * 1024,
            ..ConnectionLimits::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let e = common::decide(&mut c, &id, lidar_frame(60_000))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("connections.max_buffered_bytes_total"),
        "{}",
        e.message()
    );
    server.shutdown().await;
}
