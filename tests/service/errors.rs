//! Every error case over gRPC and REST: the right status, a message naming the field, and
//! the session left as it was.

use super::common::{self, frame, open};
use rowguard::eval::suite::PlannerKind;
use rowguard::sensors::FrameLimits;
use rowguard::service::core::CoreConfig;
use rowguard::service::proto as pb;
use rowguard::service::server::ServeConfig;
use serde_json::{Value, json};
use tonic::Code;

fn lidar(points: u32, bytes: usize) -> pb::LidarBatch {
    pb::LidarBatch {
        sensor_id: "top".into(),
        fields: ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(k, n)| pb::PointField {
                name: n.to_string(),
                offset: 4 * k as u32,
                datatype: pb::PointFieldType::Float32 as i32,
            })
            .collect(),
        point_step: 12,
        point_count: points,
        data: vec![0u8; bytes],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_rejects_bad_frames_and_keeps_the_session() {
    let server = common::start_with(ServeConfig {
        max_message_bytes: 64 * 1024,
        core: CoreConfig {
            frame_limits: FrameLimits {
                max_points: 1000,
                ..FrameLimits::default()
            },
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = open(&mut c, PlannerKind::Qmdp).await;
    let ok = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(1.0)),
        })
        .await
        .unwrap();
    assert_eq!(ok.into_inner().decision.unwrap().frame_index, 0);
    let state = |s: pb::Session| (s.frames, s.last_timestamp_s, s.belief.map(|b| b.particles));
    let before = state(
        c.get_session(pb::GetSessionRequest {
            session_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap(),
    );

    let mut nan = frame(2.0);
    nan.ego.as_mut().unwrap().x = f64::NAN;
    let mut inf = frame(2.0);
    inf.objects.as_mut().unwrap().objects[0].vy = f64::INFINITY;
    let mut huge = frame(2.0);
    huge.ego.as_mut().unwrap().y = 1e12;
    let mut class = frame(2.0);
    class.objects.as_mut().unwrap().objects[0].object_class = 42;
    let mut ragged = frame(2.0);
    ragged.lidar = vec![lidar(2, 25)];
    let mut short = frame(2.0);
    short.lidar = vec![lidar(3, 24)];
    let mut too_many = frame(2.0);
    too_many.lidar = vec![lidar(400_000, 0)];
    too_many.lidar[0].point_count = 400_000;
    let mut no_ego = frame(2.0);
    no_ego.ego = None;
    let mut big = frame(2.0);
    big.lidar = vec![lidar(10_000, 120_000)];
    let cases: Vec<(&str, pb::Frame, Code, &str)> = vec![
        ("NaN", nan, Code::InvalidArgument, "frame.ego.x"),
        (
            "infinity",
            inf,
            Code::InvalidArgument,
            "frame.objects.objects[0].vy",
        ),
        ("huge", huge, Code::InvalidArgument, "frame.ego.y"),
        (
            "unknown class",
            class,
            Code::InvalidArgument,
            "objects[0].object_class",
        ),
        (
            "ragged lidar",
            ragged,
            Code::InvalidArgument,
            "not a multiple",
        ),
        (
            "short lidar",
            short,
            Code::InvalidArgument,
            "frame.lidar[0].data",
        ),
        (
            "empty lidar claiming points",
            too_many,
            Code::InvalidArgument,
            "lidar[0].data",
        ),
        ("no ego", no_ego, Code::InvalidArgument, "frame.ego"),
        (
            "backwards",
            frame(0.5),
            Code::InvalidArgument,
            "timestamp_s",
        ),
        ("repeated", frame(1.0), Code::InvalidArgument, "timestamp_s"),
        (
            "oversized",
            big,
            Code::ResourceExhausted,
            "exceeds the limit",
        ),
    ];
    for (name, f, code, text) in cases {
        let e = c
            .decide(pb::DecideRequest {
                session_id: id.clone(),
                frame: Some(f),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), code, "{name}: {e:?}");
        assert!(e.message().contains(text), "{name}: {:?}", e.message());
        let now = state(
            c.get_session(pb::GetSessionRequest {
                session_id: id.clone(),
            })
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap(),
        );
        assert_eq!(now, before, "{name} changed the session");
    }
    // More points than the limit in total, each batch consistent.
    let mut many = frame(2.0);
    many.lidar = vec![lidar(600, 7200), lidar(600, 7200)];
    let e = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(many),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("frame.lidar.point_count"),
        "{}",
        e.message()
    );

    let e = c
        .decide(pb::DecideRequest {
            session_id: "0123".into(),
            frame: Some(frame(3.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    // The next good frame continues where the session was.
    let d = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(2.0)),
        })
        .await
        .unwrap()
        .into_inner()
        .decision
        .unwrap();
    assert_eq!(d.frame_index, 1);

    // A rejected frame on a stream ends the stream with its status; the session stays.
    let requests = vec![
        pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame(3.0)),
        },
        pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame(2.5)),
        },
    ];
    let mut out = c
        .drive(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        out.message()
            .await
            .unwrap()
            .unwrap()
            .decision
            .unwrap()
            .frame_index,
        2
    );
    let e = out.message().await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let s = c
        .get_session(pb::GetSessionRequest { session_id: id })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!((s.frames, s.last_timestamp_s), (3, 3.0));
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_rejects_bad_sessions_and_enforces_the_limit() {
    let server = common::start(CoreConfig {
        max_sessions: 2,
        ..CoreConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let mut bad = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Pomcp));
    bad.planner = 99;
    let e = c.create_session(bad).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("planner"), "{}", e.message());
    bad.planner = pb::Planner::Pomcp as i32;
    bad.settings.as_mut().unwrap().particles = 1_000_000;
    let e = c.create_session(bad).await.unwrap_err();
    assert!(
        e.message().contains("settings.particles"),
        "{}",
        e.message()
    );
    bad.settings.as_mut().unwrap().particles = 0;
    bad.settings.as_mut().unwrap().exploration = f64::NAN;
    let e = c.create_session(bad).await.unwrap_err();
    assert!(
        e.message().contains("settings.exploration"),
        "{}",
        e.message()
    );
    bad.settings.as_mut().unwrap().exploration = 0.0;
    bad.context.as_mut().unwrap().ego_route = 0;
    let e = c.create_session(bad).await.unwrap_err();
    assert!(e.message().contains("context.ego_route"), "{}", e.message());

    open(&mut c, PlannerKind::Fsm).await;
    open(&mut c, PlannerKind::Fsm).await;
    let e = c
        .create_session(rowguard::service::grpc::create_session_to(&common::create(
            PlannerKind::Fsm,
        )))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(
        e.message().contains("session limit of 2"),
        "{}",
        e.message()
    );
    server.shutdown().await;
}

async fn post(http: &reqwest::Client, url: String, body: Value) -> (u16, Value) {
    let r = http.post(url).json(&body).send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_rejects_bad_input_with_stable_codes() {
    let server = common::start_with(ServeConfig {
        max_message_bytes: 64 * 1024,
        core: CoreConfig {
            max_sessions: 2,
            frame_limits: FrameLimits {
                max_points: 1000,
                ..FrameLimits::default()
            },
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let create = serde_json::to_value(common::create(PlannerKind::Qmdp)).unwrap();
    let (status, info) = post(&http, format!("{base}/v1/sessions"), create.clone()).await;
    assert_eq!(status, 201);
    let id = info["session_id"].as_str().unwrap().to_string();
    let frames = format!("{base}/v1/sessions/{id}/frames");
    let good = |t: f64| {
        json!({"timestamp_s": t, "ego": {"x": 1.75, "y": -30.0, "speed": 4.0},
               "objects": {"objects": []}})
    };
    let (status, d) = post(&http, frames.clone(), good(1.0)).await;
    assert_eq!(status, 200, "{d}");

    let lidar = |bytes: usize, points: u32| {
        json!({"timestamp_s": 2.0, "ego": {"x": 1.75, "y": -30.0, "speed": 4.0},
               "lidar": [{"fields": [
                   {"name": "x", "offset": 0, "datatype": "float32"},
                   {"name": "y", "offset": 4, "datatype": "float32"},
                   {"name": "z", "offset": 8, "datatype": "float32"}],
                 "point_step": 12, "point_count": points,
                 "data": base64_zeros(bytes)}]})
    };
    let mut huge = good(2.0);
    huge["ego"]["x"] = json!(1e12);
    let mut class = good(2.0);
    class["objects"]["objects"] = json!([{"id": 1, "class": "spaceship", "x": 0.0, "y": 20.0}]);
    let mut negative = good(2.0);
    negative["ego"]["speed"] = json!(-3.0);
    let cases: Vec<(&str, Value, u16, &str, &str)> = vec![
        ("huge", huge, 400, "invalid_argument", "frame.ego.x"),
        (
            "negative speed",
            negative,
            400,
            "invalid_argument",
            "frame.ego.speed",
        ),
        ("unknown class", class, 400, "invalid_argument", "spaceship"),
        (
            "ragged lidar",
            lidar(25, 2),
            400,
            "invalid_argument",
            "not a multiple",
        ),
        (
            "backwards",
            good(0.5),
            400,
            "invalid_argument",
            "timestamp_s",
        ),
        (
            "repeated",
            good(1.0),
            400,
            "invalid_argument",
            "timestamp_s",
        ),
        (
            "oversized",
            lidar(120_000, 10_000),
            413,
            "resource_exhausted",
            "",
        ),
        (
            "too many points",
            lidar(14_400, 1200),
            413,
            "resource_exhausted",
            "lidar.point_count",
        ),
        (
            "not a frame",
            json!({"hello": 1}),
            400,
            "invalid_argument",
            "",
        ),
    ];
    for (name, body, want, code, text) in cases {
        let (status, err) = post(&http, frames.clone(), body).await;
        assert_eq!(status, want, "{name}: {err}");
        assert_eq!(err["error"]["code"], code, "{name}: {err}");
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(text), "{name}: {message}");
        let info: Value = http
            .get(format!("{base}/v1/sessions/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(info["frames"], 1, "{name} changed the session");
        assert_eq!(info["last_timestamp_s"], 1.0, "{name} changed the session");
    }
    // Malformed JSON.
    let r = http
        .post(frames.clone())
        .header("content-type", "application/json")
        .body("{\"timestamp_s\": ")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let err: Value = r.json().await.unwrap();
    assert_eq!(err["error"]["code"], "invalid_argument");

    let (status, err) = post(&http, format!("{base}/v1/sessions/abc/frames"), good(5.0)).await;
    assert_eq!(
        (status, err["error"]["code"].as_str()),
        (404, Some("not_found"))
    );

    let mut bad = create.clone();
    bad["planner"] = json!("magic");
    let (status, err) = post(&http, format!("{base}/v1/sessions"), bad).await;
    assert_eq!(status, 400, "{err}");
    assert!(err["error"]["message"].as_str().unwrap().contains("magic"));
    let mut bad = create.clone();
    bad["settings"] = json!({"particles": 100000});
    let (status, err) = post(&http, format!("{base}/v1/sessions"), bad).await;
    assert_eq!(status, 400);
    assert!(
        err["error"]["message"]
            .as_str()
            .unwrap()
            .contains("settings.particles")
    );
    let mut bad = create.clone();
    bad["settings"] = json!({"deadline_ms": -1});
    let (status, _) = post(&http, format!("{base}/v1/sessions"), bad).await;
    assert_eq!(status, 400);
    let mut bad = create.clone();
    bad["planner"] = json!("oracle");
    let (status, _) = post(&http, format!("{base}/v1/sessions"), bad).await;
    assert_eq!(status, 400);

    let (status, _) = post(&http, format!("{base}/v1/sessions"), create.clone()).await;
    assert_eq!(status, 201);
    let (status, err) = post(&http, format!("{base}/v1/sessions"), create).await;
    assert_eq!(status, 429);
    assert_eq!(err["error"]["code"], "resource_exhausted");
    server.shutdown().await;
}

fn base64_zeros(n: usize) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(vec![0u8; n])
}
