//! The long-form memory attacks (`cargo test --release --test adversarial -- --ignored
//! --nocapture`): against the real binary, the server's RSS while a client floods it with
//! large gRPC messages it never finishes, and with idle `Drive` streams; docs/RELIABILITY.md
//! records the figures.

use super::common::{FREE_PORTS, spawn_binary, terminate};
use bytes::Bytes;
use std::time::Duration;
use tokio::net::TcpStream;

fn rss_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kib| kib.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

async fn connection(addr: &str) -> Option<h2::client::SendRequest<Bytes>> {
    let tcp = TcpStream::connect(addr).await.ok()?;
    let (send, conn) = h2::client::handshake(tcp).await.ok()?;
    tokio::spawn(async move {
        let _ = conn.await;
    });
    Some(send)
}

fn call(addr: &str, method: &str) -> axum::http::Request<()> {
    axum::http::Request::builder()
        .method("POST")
        .uri(format!(
            "http://{addr}/rowguard.v1.DecisionService/{method}"
        ))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(())
        .expect("a request")
}

/// Peak RSS over `seconds`, sampled every 100 ms.
async fn peak_over(pid: u32, seconds: f64) -> f64 {
    let mut peak: f64 = 0.0;
    for _ in 0..(seconds * 10.0) as usize {
        peak = peak.max(rss_mib(pid));
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    peak
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "long form: run with --release -- --ignored"]
async fn large_unfinished_messages_and_idle_streams_stay_within_the_memory_bound() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = spawn_binary(&FREE_PORTS, &[]);
    let pid = server.child.id();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let idle = rss_mib(pid);

    // 25 connections x 20 unary calls, each declaring just under the 8 MiB limit and
    // sending 7.5 MiB of it, never the rest: 3.75 GB offered.
    let payload = {
        let mut b = vec![0u8];
        b.extend_from_slice(&(8_300_000u32).to_be_bytes());
        b.resize(5 + 7_500_000, 0);
        Bytes::from(b)
    };
    let mut held = Vec::new();
    for _ in 0..25 {
        let Some(send) = connection(&server.grpc).await else {
            continue;
        };
        for _ in 0..20 {
            let Ok(mut ready) = send.clone().ready().await else {
                break;
            };
            if let Ok((response, mut stream)) =
                ready.send_request(call(&server.grpc, "Decide"), false)
            {
                let _ = stream.send_data(payload.clone(), false);
                held.push((response, stream));
            }
        }
    }
    let messages = peak_over(pid, 10.0).await;
    drop(held);
    tokio::time::sleep(Duration::from_secs(12)).await;
    let after_messages = rss_mib(pid);

    // 20 480 Drive streams that send nothing: 160 connections at the 128-stream limit.
    let mut streams = Vec::new();
    for _ in 0..160 {
        let Some(send) = connection(&server.grpc).await else {
            continue;
        };
        for _ in 0..128 {
            let Ok(mut ready) = send.clone().ready().await else {
                break;
            };
            if let Ok(s) = ready.send_request(call(&server.grpc, "Drive"), false) {
                streams.push(s);
            }
        }
    }
    let opened = streams.len();
    let idle_streams = peak_over(pid, 5.0).await;
    drop(streams);
    tokio::time::sleep(Duration::from_secs(12)).await;
    let after_streams = rss_mib(pid);
    eprintln!(
        "RSS: idle {idle:.0} MiB; 500 unfinished 8 MB messages: peak {messages:.0} MiB, \
         {after_messages:.0} MiB 12 s after; {opened} idle Drive streams: peak \
         {idle_streams:.0} MiB, {after_streams:.0} MiB 12 s after"
    );
    terminate(&server.child);
    assert!(messages <= 512.0, "{messages} MiB");
    assert!(idle_streams <= 512.0, "{idle_streams} MiB");
    assert!(
        after_streams <= 1.5 * idle.max(after_messages),
        "{after_streams} MiB"
    );
}
