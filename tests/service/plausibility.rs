//! Frames that are valid but cannot describe the session's scene are answered degraded,
//! never GO, with the failed check named in the reason, over both transports; the session
//! carries on once the frames make sense again.

use super::common::{self, frame, open};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use serde_json::Value;

/// The implausible variants of the good frame at time `t`, each with the text its reason
/// must hold. The good frames around them put the ego on the south approach at
/// `y = -(30 - 2t)`.
fn implausible(t: f64) -> Vec<(&'static str, pb::Frame, &'static str)> {
    let with_ego = |x: f64, y: f64| {
        let mut f = frame(t);
        let ego = f.ego.as_mut().expect("an ego");
        (ego.x, ego.y) = (x, y);
        f
    };
    let mut teleported = frame(t);
    teleported.objects.as_mut().expect("objects").objects[0].x = 250.0;
    vec![
        ("5 km away", with_ego(1.75, -5000.0), "ego too far"),
        (
            "on the east approach",
            with_ego(25.0, 1.75),
            "ego off its approach",
        ),
        ("leaving west", with_ego(-20.0, 1.75), "ego off its route"),
        (
            "between the roads",
            with_ego(30.0, -30.0),
            "ego off the map",
        ),
        (
            "reversing",
            with_ego(1.75, -(30.0 - 2.0 * t) - 6.0),
            "ego moving backwards",
        ),
        ("teleported object", teleported, "object position jump"),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn implausible_frames_are_degraded_over_grpc() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let mut t = 0.0;
    for (name, bad, reason) in implausible(4.0) {
        let id = open(&mut c, PlannerKind::Qmdp).await;
        let mut decide = async |f: pb::Frame| {
            common::decide(&mut c, &id, f)
                .await
                .expect("a valid frame is answered")
        };
        for k in 0..4 {
            t = k as f64;
            let d = decide(frame(t)).await;
            assert!(!d.degraded, "{name}: a plausible frame {k}: {}", d.reason);
        }
        let d = decide(bad).await;
        assert!(d.degraded, "{name}: {}", d.reason);
        assert_ne!(d.action, pb::Action::Go as i32, "{name}");
        assert_eq!(d.confidence, 0.0, "{name}");
        assert!(d.reason.contains(reason), "{name}: {}", d.reason);
        // Two plausible frames later the planner decides again (the first is measured
        // against the implausible one).
        decide(frame(5.0)).await;
        let d = decide(frame(6.0)).await;
        assert!(!d.degraded, "{name}: recovered: {}", d.reason);
    }
    assert!(t > 0.0);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn implausible_frames_are_degraded_over_rest() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    for (name, bad, reason) in implausible(4.0) {
        let id = common::open_rest(&http, &base, PlannerKind::Fsm).await;
        let url = format!("{base}/v1/sessions/{id}/frames");
        let decide = async |f: &pb::Frame| -> Value {
            let frame = rowguard::service::grpc::frame_from(f.clone()).expect("a valid frame");
            let r = http.post(&url).json(&frame).send().await.unwrap();
            assert_eq!(r.status(), 200, "{name}");
            r.json().await.unwrap()
        };
        for k in 0..4 {
            let d = decide(&frame(k as f64)).await;
            assert_eq!(d["degraded"], false, "{name}: frame {k}: {d}");
        }
        let d = decide(&bad).await;
        assert_eq!(d["degraded"], true, "{name}: {d}");
        assert_ne!(d["action"], "GO", "{name}");
        let why = d["reason"].as_str().unwrap_or_default();
        assert!(why.contains(reason), "{name}: {why}");
    }
    server.shutdown().await;
}
