//! A session's backlog (docs/API.md "Backlog"): under `latest` (the default) frames that
//! wait while one is decided are skipped, never decided late, and the next decision counts
//! them; under `queue` every frame is decided. Over a gRPC `Drive` stream and over REST.

use crate::common::{self, frame};
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::{create_session_to, frame_from};
use rowguard::service::proto as pb;
use rowguard::service::{Backlog, CoreConfig, CreateSession, DecisionOut, SessionSettings};
use tokio_stream::StreamExt;

const FRAMES: u64 = 30;

/// A POMCP session slow enough (a hundred milliseconds or more a frame) that frames sent
/// at once wait behind the first.
fn slow(backlog: Backlog) -> CreateSession {
    CreateSession {
        settings: SessionSettings {
            simulations: Some(100_000),
            deadline_ms: Some(1_000.0),
            backlog,
            ..SessionSettings::default()
        },
        ..common::create(PlannerKind::Pomcp)
    }
}

/// Streams `n` frames at once and returns the decisions' (frame_index, frames_skipped).
async fn drive_all(c: &mut common::Grpc, request: &CreateSession, n: u64) -> Vec<(u64, u64)> {
    let id = common::open_with(c, create_session_to(request)).await;
    let frames: Vec<pb::DriveRequest> = (0..n)
        .map(|t| pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame(t as f64 * 0.1)),
        })
        .collect();
    let mut out = c
        .drive(tokio_stream::iter(frames))
        .await
        .unwrap()
        .into_inner();
    let mut seen = Vec::new();
    while let Some(r) = out.next().await {
        let d = r.unwrap().decision.unwrap();
        seen.push((d.frame_index, d.frames_skipped));
    }
    seen
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drive_stream_decides_the_newest_frame_and_counts_the_skipped() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let seen = drive_all(&mut c, &slow(Backlog::Latest), FRAMES).await;
    assert!(
        seen.len() < FRAMES as usize,
        "frames sent at once behind a slow decision are skipped: {seen:?}"
    );
    // Each decision answers the frame after the ones it skipped; the last frame always
    // wins, and every frame is either decided or counted as skipped.
    let mut next = 0;
    for &(index, skipped) in &seen {
        assert_eq!(index, next + skipped, "{seen:?}");
        next = index + 1;
    }
    assert_eq!(next, FRAMES, "the newest frame is decided: {seen:?}");
    let skipped: u64 = seen.iter().map(|(_, s)| s).sum();
    let metrics = common::Exposition::scrape(&common::rest(&server)).await;
    assert_eq!(
        metrics.value("rowguard_frames_skipped_total"),
        Some(skipped as f64)
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queue_backlog_decides_every_frame_in_order() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    // Fewer frames: each is decided, at the slow session's pace.
    let seen = drive_all(&mut c, &slow(Backlog::Queue), 8).await;
    let expected: Vec<(u64, u64)> = (0..8).map(|i| (i, 0)).collect();
    assert_eq!(seen, expected);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_frames_that_wait_behind_a_newer_one_are_aborted() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let id = common::open_rest_as(&http, &base, None, &slow(Backlog::Latest)).await;
    let url = format!("{base}/v1/sessions/{id}/frames");
    let body = |t: f64| serde_json::to_value(frame_from(frame(t)).unwrap()).unwrap();
    // The first frame starts a slow decision; six more come, in order, while it runs.
    let mut posts = Vec::new();
    for k in 0..7 {
        let (http, url, json) = (http.clone(), url.clone(), body(k as f64 * 0.1));
        posts.push(tokio::spawn(async move {
            let r = http.post(url).json(&json).send().await.unwrap();
            (
                r.status().as_u16(),
                r.json::<serde_json::Value>().await.unwrap(),
            )
        }));
        tokio::time::sleep(std::time::Duration::from_millis(if k == 0 {
            30
        } else {
            10
        }))
        .await;
    }
    let mut answers = Vec::new();
    for p in posts {
        answers.push(p.await.unwrap());
    }
    assert_eq!(answers[0].0, 200, "{:?}", answers[0]);
    for (status, body) in &answers[1..6] {
        assert_eq!(*status, 409, "{body}");
        assert_eq!(body["error"]["code"], "aborted", "{body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains("superseded"), "{body}");
    }
    let (status, last) = &answers[6];
    assert_eq!(*status, 200, "{last}");
    let last: DecisionOut = serde_json::from_value(last.clone()).unwrap();
    assert_eq!((last.frame_index, last.frames_skipped), (6, 5));
    server.shutdown().await;
}
