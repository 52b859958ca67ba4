//! Retries are safe: a frame whose answer the client never got (the request timed out, or
//! the client gave up) can be sent again and gets the answer it was given, never "not
//! after the previous frame"; a different frame that reuses the timestamp is refused.

use super::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::{CoreConfig, SessionSettings};
use std::time::Duration;
use tonic::Code;

/// A session whose search is long (100 000 simulations of depth 100, about 0.33 s in
/// release on 2 cores since the walked step of issue 16; the 1 s deadline bounds it).
fn slow_session() -> rowguard::service::CreateSession {
    let mut create = common::create(PlannerKind::Pomcp);
    create.settings = SessionSettings {
        simulations: Some(100_000),
        max_depth: Some(100),
        deadline_ms: Some(1_000.0),
        ..SessionSettings::default()
    };
    create
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_retried_after_a_timeout_gets_its_answer() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    // The request timeout cuts the call off long before the search ends: at 0.3 s it
    // was within 30 ms of the search's own time once the step got faster.
    let server = common::start(CoreConfig {
        request_timeout_s: 0.1,
        ..CoreConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = common::open_with(&mut c, create_session_to(&slow_session())).await;
    let e = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
    // Retries while the frame's search runs time out the same way; once it is done, the
    // retry gets what it decided. None is refused as out of order.
    let d = loop {
        match common::decide(&mut c, &id, common::frame(1.0)).await {
            Ok(d) => break d,
            Err(e) => assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}"),
        }
    };
    assert_eq!(d.frame_index, 0);
    let again = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    assert_eq!(
        (
            again.frame_index,
            again.action,
            again.degraded,
            &again.reason
        ),
        (d.frame_index, d.action, d.degraded, &d.reason)
    );
    // The same timestamp with other content is not a retry.
    let mut other = common::frame(1.0);
    other.ego.as_mut().unwrap().speed = 1.0;
    let e = common::decide(&mut c, &id, other).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().contains("retry repeats the frame"),
        "{}",
        e.message()
    );
    assert_eq!(common::frames_of(&mut c, &id).await.unwrap(), 1);

    // REST: the client gives up on its own; its retry is answered too.
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let rid = common::open_rest_as(&http, &base, None, &slow_session()).await;
    let frame = serde_json::json!({"timestamp_s": 1.0,
        "ego": {"x": 1.75, "y": -28.0, "speed": 4.0}, "objects": {"objects": []}});
    let url = format!("{base}/v1/sessions/{rid}/frames");
    let gave_up = http
        .post(&url)
        .json(&frame)
        .timeout(Duration::from_millis(100))
        .send()
        .await;
    assert!(gave_up.is_err(), "the client timed out");
    let d: serde_json::Value = loop {
        let retry = http.post(&url).json(&frame).send().await.unwrap();
        if retry.status() == 200 {
            break retry.json().await.unwrap();
        }
        assert_eq!(retry.status(), 504, "{:?}", retry.text().await);
    };
    assert_eq!(d["frame_index"], 0);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missed_deadline_is_answered_the_same_way_twice() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let mut create = slow_session();
    create.settings.deadline_ms = Some(20.0);
    let id = common::open_with(&mut c, create_session_to(&create)).await;
    let first = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    assert!(first.degraded, "the search cannot finish in 20 ms");
    let retry = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    assert_eq!(
        (
            retry.frame_index,
            retry.action,
            retry.degraded,
            &retry.reason
        ),
        (
            first.frame_index,
            first.action,
            first.degraded,
            &first.reason
        )
    );
    let next = common::decide(&mut c, &id, common::frame(2.0))
        .await
        .unwrap();
    assert_eq!(next.frame_index, 1);
    let retried = server.core.metrics().render();
    assert!(
        retried.contains("rowguard_frames_retried_total 1"),
        "{retried}"
    );
    server.shutdown().await;
}
