//! Faults, each over real sockets: a client that disconnects mid-stream and resumes, a
//! consumer that stops reading, sensor dropouts and total loss, idle expiry.

use super::common::{self, frame, frames_of, open};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;

fn drive(id: &str, t: f64) -> pb::DriveRequest {
    pb::DriveRequest {
        session_id: id.to_string(),
        frame: Some(frame(t)),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_stream_keeps_its_session_until_expiry_and_a_new_one_resumes() {
    let server = common::start(CoreConfig {
        idle_timeout_s: 1.5,
        ..CoreConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = open(&mut c, PlannerKind::Qmdp).await;
    {
        // Its own connection, so that dropping it is a real disconnect.
        let mut gone = common::grpc(&server).await;
        let (tx, rx) = mpsc::channel(4);
        let mut replies = gone
            .drive(ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        for t in 0..2 {
            tx.send(drive(&id, t as f64)).await.unwrap();
            let d = replies.message().await.unwrap().unwrap().decision.unwrap();
            assert_eq!(d.frame_index, t);
        }
        // The client vanishes with the stream open.
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        frames_of(&mut c, &id).await.unwrap(),
        2,
        "the session is kept"
    );

    // A new stream on a new connection continues where the old one stopped.
    let mut again = common::grpc(&server).await;
    let requests = vec![drive(&id, 2.0), drive(&id, 3.0)];
    let mut replies = again
        .drive(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    for want in 2..4 {
        let d = replies.message().await.unwrap().unwrap().decision.unwrap();
        assert_eq!(d.frame_index, want);
    }
    assert!(replies.message().await.unwrap().is_none());

    // Left alone, it expires; then it is gone for every caller.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let e = frames_of(&mut c, &id).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let e = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(9.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let r = reqwest::get(format!("{}/v1/sessions/{id}", common::rest(&server)))
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_consumer_that_stops_reading_stops_the_stream_not_the_server() {
    const FRAMES: u64 = 6000;
    let server = common::start(CoreConfig {
        frame_rate_hz: 0.0,
        client_frame_rate_hz: 0.0,
        ..CoreConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = open(&mut c, PlannerKind::Fsm).await;
    // A reader with small HTTP/2 windows, so that what it buffers unread is small: h2
    // (0.4.21) closes its own connection with ENHANCE_YOUR_CALM once about a hundred
    // small DATA frames sit unread, and each decision is one (see docs/RELIABILITY.md).
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{}", server.grpc_addr))
        .unwrap()
        .initial_stream_window_size(8_192)
        .initial_connection_window_size(8_192)
        .http2_adaptive_window(false)
        .connect()
        .await
        .unwrap();
    let mut reader = DecisionServiceClient::new(channel);
    let requests: Vec<_> = (0..FRAMES).map(|t| drive(&id, t as f64 * 0.1)).collect();
    let mut replies = reader
        .drive(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    // Read nothing: the server decides until its bounded buffers are full, then stops
    // reading frames.
    let mut plateau = 0;
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let now = frames_of(&mut c, &id).await.unwrap();
        if now == plateau && now > 0 {
            break;
        }
        plateau = now;
    }
    assert!(
        plateau > 0 && plateau < FRAMES,
        "the server decided {plateau} of {FRAMES} frames with no one reading"
    );
    eprintln!("decided with no one reading: {plateau} of {FRAMES} frames");
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        frames_of(&mut c, &id).await.unwrap(),
        plateau,
        "it went on deciding"
    );
    // Other sessions are served meanwhile.
    let other = open(&mut c, PlannerKind::Fsm).await;
    c.decide(pb::DecideRequest {
        session_id: other,
        frame: Some(frame(0.0)),
    })
    .await
    .expect("the server is not blocked");
    // Reading resumes the stream: every frame is answered, in order.
    for want in 0..FRAMES {
        let d = replies.message().await.unwrap().unwrap().decision.unwrap();
        assert_eq!(d.frame_index, want);
    }
    assert!(replies.message().await.unwrap().is_none());
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensor_loss_makes_decisions_degraded_conservative_and_less_confident() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let id = open(&mut c, PlannerKind::Qmdp).await;
    let (tx, rx) = mpsc::channel(4);
    let mut replies = c.drive(ReceiverStream::new(rx)).await.unwrap().into_inner();
    let mut ask = async |f: pb::Frame| {
        tx.send(pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(f),
        })
        .await
        .unwrap();
        replies.message().await.unwrap().unwrap().decision.unwrap()
    };
    let lost = |t: f64| pb::Frame {
        objects: None,
        ..frame(t)
    };
    let mut fresh = Vec::new();
    for t in 0..3 {
        fresh.push(ask(frame(t as f64)).await);
    }
    assert!(fresh.iter().all(|d| !d.degraded), "{fresh:?}");
    let confident = fresh.last().unwrap().confidence;
    assert!(confident > 0.0);
    // Dropouts within the staleness bound (2.5 s): the belief carries on.
    let d = ask(lost(3.0)).await;
    assert!(!d.degraded, "{}", d.reason);
    // Total loss past the bound: the flagged fallback, never GO, confidence zero.
    for t in [5.5, 7.0, 8.5] {
        let d = ask(lost(t)).await;
        assert!(d.degraded, "at {t}: {}", d.reason);
        assert!(d.reason.contains("no fresh perception"), "{}", d.reason);
        assert_ne!(d.action, pb::Action::Go as i32);
        assert!(d.confidence < confident, "{} vs {confident}", d.confidence);
        assert!(d.action_values.is_empty());
    }
    // Data again: the planner decides again.
    let d = ask(frame(9.0)).await;
    assert!(!d.degraded, "{}", d.reason);
    server.shutdown().await;
}
