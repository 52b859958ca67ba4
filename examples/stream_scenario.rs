//! Streams one recorded scenario to a running server over a gRPC `Drive` stream and prints
//! each decision as it comes back.
//!
//! ```sh
//! cargo run --release -- record --scenario 3 --out scenario3.jsonl   # a recording
//! cargo run --release -- serve &                                     # a server
//! cargo run --release --example stream_scenario -- scenario3.jsonl http://127.0.0.1:50051
//! ```
//!
//! A recording is JSON lines: the session request, then one frame per line.

use rowguard::Frame;
use rowguard::service::grpc::{create_session_to, decision_from, frame_to};
use rowguard::service::proto::DriveRequest;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{CreateSession, DecisionOut};

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: stream_scenario RECORDING.jsonl [TARGET]")?;
    let target = args
        .next()
        .unwrap_or_else(|| "http://127.0.0.1:50051".into());
    let text = std::fs::read_to_string(&path)?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let request: CreateSession = serde_json::from_str(lines.next().ok_or("empty recording")?)?;
    let frames = lines
        .map(serde_json::from_str)
        .collect::<Result<Vec<Frame>, _>>()?;

    let mut client = DecisionServiceClient::connect(target).await?;
    let session = client
        .create_session(create_session_to(&request))
        .await?
        .into_inner();
    let id = session
        .session
        .ok_or("the server sent no session")?
        .session_id;
    let requests = frames.iter().map(|f| DriveRequest {
        session_id: id.clone(),
        frame: Some(frame_to(f)),
    });
    let mut decisions = client
        .drive(tokio_stream::iter(requests.collect::<Vec<_>>()))
        .await?
        .into_inner();
    while let Some(reply) = decisions.message().await? {
        let d: DecisionOut = reply
            .decision
            .as_ref()
            .and_then(decision_from)
            .ok_or("a malformed decision")?;
        println!(
            "frame {:>2}: {:<5} confidence {:.2}{}  {}",
            d.frame_index,
            d.action.label(),
            d.confidence,
            if d.degraded { " (degraded)" } else { "" },
            d.reason
        );
    }
    Ok(())
}
