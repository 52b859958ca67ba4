//! The limits against resource exhaustion that the other tests do not reach: the
//! per-session frame rate (unary calls, streams, REST) and the request timeout.

use super::common::{self, frame, frames_of, open};
use rowguard::intersection::Control;
use rowguard::pipeline::PlannerKind;
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, DecisionService};
use serde_json::Value;
use tonic::Code;

fn limited() -> CoreConfig {
    CoreConfig {
        frame_rate_hz: 2.0,
        frame_burst: 3,
        ..CoreConfig::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_above_the_rate_are_refused_on_every_transport() {
    let server = common::start(limited()).await;
    let mut c = common::grpc(&server).await;

    // Unary gRPC: the burst passes, the next is refused and changes nothing.
    let id = open(&mut c, PlannerKind::Fsm).await;
    for t in 0..3 {
        c.decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(t as f64)),
        })
        .await
        .expect("within the burst");
    }
    let e = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(3.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message()
            .contains("frame rate above the limit of 2 frames/s"),
        "{}",
        e.message()
    );
    assert_eq!(frames_of(&mut c, &id).await.unwrap(), 3);
    // Half a second later one token is back: the refused frame can be sent again.
    tokio::time::sleep(std::time::Duration::from_millis(600)).await;
    let d = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(3.0)),
        })
        .await
        .expect("a token came back")
        .into_inner()
        .decision
        .unwrap();
    assert_eq!(d.frame_index, 3);

    // A stream: the same bucket, and the refusal ends the stream with its status.
    let id = open(&mut c, PlannerKind::Fsm).await;
    let requests: Vec<_> = (0..6)
        .map(|t| pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame(t as f64)),
        })
        .collect();
    let mut out = c
        .drive(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    for want in 0..3 {
        let r = out.message().await.unwrap().unwrap();
        assert_eq!(r.decision.unwrap().frame_index, want);
    }
    let e = out.message().await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert_eq!(frames_of(&mut c, &id).await.unwrap(), 3);

    // REST: 429 with Retry-After, and the session as it was.
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let session = common::open_rest(&http, &base, PlannerKind::Fsm).await;
    let url = format!("{base}/v1/sessions/{session}/frames");
    let body = |t: f64| {
        serde_json::json!({"timestamp_s": t, "ego": {"x": 1.75, "y": -30.0, "speed": 4.0},
                           "objects": {"objects": []}})
    };
    for t in 0..3 {
        let r = http.post(&url).json(&body(t as f64)).send().await.unwrap();
        assert_eq!(r.status(), 200);
    }
    let r = http.post(&url).json(&body(3.0)).send().await.unwrap();
    assert_eq!(r.status(), 429);
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=2).contains(&retry), "{retry}");
    let err: Value = r.json().await.unwrap();
    assert_eq!(err["error"]["code"], "resource_exhausted");
    assert!(
        err["error"]["message"]
            .as_str()
            .unwrap()
            .contains("frame rate")
    );
    let info = common::get_json(&http, format!("{base}/v1/sessions/{session}")).await;
    assert_eq!(info["frames"], 3);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_past_the_timeout_fails_and_creates_nothing() {
    // QMDP's first session of a context solves its components (about 2 s): far past
    // a 0.3 s timeout. An FSM session and a frame are well within it.
    let server = common::start(CoreConfig {
        request_timeout_s: 0.3,
        ..CoreConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    // Quick work is unaffected (first: the cut-off solves below go on in the planning
    // pool for a while, and work queued behind them waits).
    let id = open(&mut c, PlannerKind::Fsm).await;
    c.decide(pb::DecideRequest {
        session_id: id.clone(),
        frame: Some(frame(0.0)),
    })
    .await
    .expect("within the timeout");
    let e = c
        .create_session(rowguard::service::grpc::create_session_to(&common::create(
            PlannerKind::Qmdp,
        )))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
    assert!(
        e.message().contains("request timeout of 0.3 s"),
        "{}",
        e.message()
    );

    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let mut create = common::create(PlannerKind::Qmdp);
    create.context.control = Control::Uncontrolled;
    let r = http
        .post(format!("{base}/v1/sessions"))
        .json(&create)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 504);
    let err: Value = r.json().await.unwrap();
    assert_eq!(err["error"]["code"], "deadline_exceeded");

    let listed = c
        .list_sessions(pb::ListSessionsRequest {})
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(
        listed.iter().map(|s| &s.session_id).collect::<Vec<_>>(),
        [&id],
        "a timed-out create left a session"
    );
    server.shutdown().await;
}

#[test]
fn unusable_limits_are_refused_at_start() {
    for (name, config) in [
        (
            "core.request_timeout_s",
            CoreConfig {
                request_timeout_s: f64::NAN,
                ..CoreConfig::default()
            },
        ),
        (
            "core.frame_rate_hz",
            CoreConfig {
                frame_rate_hz: -1.0,
                ..CoreConfig::default()
            },
        ),
        (
            "core.idle_timeout_s",
            CoreConfig {
                idle_timeout_s: f64::INFINITY,
                ..CoreConfig::default()
            },
        ),
    ] {
        let e = DecisionService::new(CoreConfig {
            warm_up: false,
            ..config
        })
        .err()
        .unwrap_or_else(|| panic!("{name} accepted"));
        assert!(e.to_string().contains(name), "{e}");
    }
}
