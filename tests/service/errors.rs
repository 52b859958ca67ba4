//! Every error case over gRPC and REST: the right status, a message naming the field, and
//! the session left as it was.

use super::common::{self, frame, open};
use rowguard::pipeline::PlannerKind;
use rowguard::sensors::FrameLimits;
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, ServeConfig};
use serde_json::{Value, json};
use tonic::Code;

fn lidar(points: u32, bytes: usize) -> pb::LidarBatch {
    common::lidar_batch(points, vec![0u8; bytes])
}

/// A camera of `width` pixels with one box from `x_min` to `x_max`.
fn camera(width: u32, x_min: f32, x_max: f32) -> pb::CameraFrame {
    pb::CameraFrame {
        camera_id: "front".into(),
        width,
        height: 720,
        intrinsics: vec![800.0, 800.0, 640.0, 360.0],
        extrinsics: vec![0.0, 0.0, 1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.4],
        boxes: vec![pb::CameraBox {
            object_class: pb::ObjectClass::Vehicle as i32,
            score: 0.9,
            x_min,
            y_min: 300.0,
            x_max,
            y_max: 400.0,
            turn_signal: pb::TurnSignal::Off as i32,
        }],
    }
}

/// Bytes sent as they are, to reach the server's protobuf decoding.
#[derive(Clone, Copy, Default)]
struct RawCodec;

impl tonic::codec::Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawCodec;
    type Decoder = RawCodec;
    fn encoder(&mut self) -> RawCodec {
        RawCodec
    }
    fn decoder(&mut self) -> RawCodec {
        RawCodec
    }
}

impl tonic::codec::Encoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Vec<u8>,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        prost::bytes::BufMut::put_slice(dst, &item);
        Ok(())
    }
}

impl tonic::codec::Decoder for RawCodec {
    type Item = Vec<u8>;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut tonic::codec::DecodeBuf<'_>,
    ) -> Result<Option<Vec<u8>>, tonic::Status> {
        use prost::bytes::Buf;
        Ok(Some(src.copy_to_bytes(src.remaining()).to_vec()))
    }
}

/// `Decide` with `body` as the request message's bytes.
async fn raw_decide(addr: std::net::SocketAddr, body: Vec<u8>) -> tonic::Status {
    let channel = tonic::transport::Channel::from_shared(format!("http://{addr}"))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready().await.unwrap();
    let path =
        tonic::codegen::http::uri::PathAndQuery::from_static("/rowguard.v1.DecisionService/Decide");
    grpc.unary(tonic::Request::new(body), path, RawCodec)
        .await
        .expect_err("malformed bytes are refused")
}

type GrpcClient = pb::decision_service_client::DecisionServiceClient<tonic::transport::Channel>;

/// What a rejected frame must leave as it was: frames decided, the last timestamp, the
/// belief's particles.
async fn grpc_state(c: &mut GrpcClient, id: &str) -> (u64, f64, Option<u32>) {
    let s = c
        .get_session(pb::GetSessionRequest {
            session_id: id.to_string(),
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    (s.frames, s.last_timestamp_s, s.belief.map(|b| b.particles))
}

/// Frames the gRPC edge must refuse: each with its status and a text its message holds.
fn bad_grpc_frames() -> Vec<(&'static str, pb::Frame, Code, &'static str)> {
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
    let mut stride = frame(2.0);
    stride.lidar = vec![lidar(1, 0)];
    stride.lidar[0].point_step = 1_000_000;
    let mut inverted = frame(2.0);
    inverted.cameras = vec![camera(1280, 700.0, 500.0)];
    let mut narrow = frame(2.0);
    narrow.cameras = vec![camera(0, 0.0, 0.0)];
    let mut negative = frame(2.0);
    negative.ego.as_mut().unwrap().speed = -3.0;
    vec![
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
            "absurd point_step",
            stride,
            Code::InvalidArgument,
            "lidar[0].point_step",
        ),
        (
            "negative box",
            inverted,
            Code::InvalidArgument,
            "cameras[0].boxes[0]",
        ),
        (
            "zero-width camera",
            narrow,
            Code::InvalidArgument,
            "cameras[0].width",
        ),
        (
            "negative speed",
            negative,
            Code::InvalidArgument,
            "frame.ego.speed",
        ),
        (
            "backwards",
            frame(0.5),
            Code::InvalidArgument,
            "timestamp_s",
        ),
        (
            "repeated with other content",
            {
                let mut f = frame(1.0);
                f.ego.as_mut().unwrap().speed += 1.0;
                f
            },
            Code::InvalidArgument,
            "timestamp_s",
        ),
        (
            "oversized",
            big,
            Code::ResourceExhausted,
            "exceeds the limit",
        ),
    ]
}

/// Bytes that are no message, a message cut short, a string field sent as a number: each
/// INVALID_ARGUMENT, named as malformed protobuf.
async fn grpc_refuses_malformed_protobuf(addr: std::net::SocketAddr, id: &str) {
    let whole = prost::Message::encode_to_vec(&pb::DecideRequest {
        session_id: id.to_string(),
        frame: Some(frame(2.0)),
    });
    for (name, bytes) in [
        ("garbage", vec![0xff, 0xff, 0xff, 0xff]),
        ("truncated", whole[..whole.len() - 7].to_vec()),
        ("wrong wire type", vec![0x08, 0x01]),
    ] {
        let e = raw_decide(addr, bytes).await;
        assert_eq!(e.code(), Code::InvalidArgument, "{name}: {e:?}");
        assert!(
            e.message().contains("malformed protobuf message"),
            "{name}: {}",
            e.message()
        );
    }
}

/// Unknown and closed sessions are NOT_FOUND, naming the session.
async fn grpc_refuses_missing_sessions(c: &mut GrpcClient) {
    let e = c
        .decide(pb::DecideRequest {
            session_id: "0123".into(),
            frame: Some(frame(3.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let closed = open(c, PlannerKind::Fsm).await;
    c.close_session(pb::CloseSessionRequest {
        session_id: closed.clone(),
    })
    .await
    .unwrap();
    let e = c
        .decide(pb::DecideRequest {
            session_id: closed.clone(),
            frame: Some(frame(3.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains(&closed), "{}", e.message());
}

/// A rejected frame on a stream ends the stream with its status; the session keeps the
/// frames decided before it.
async fn grpc_stream_ends_on_a_rejected_frame(c: &mut GrpcClient, id: &str) {
    let requests = vec![
        pb::DriveRequest {
            session_id: id.to_string(),
            frame: Some(frame(3.0)),
        },
        pb::DriveRequest {
            session_id: id.to_string(),
            frame: Some(frame(2.5)),
        },
    ];
    let mut out = c
        .drive(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    let first = out.message().await.unwrap().unwrap().decision.unwrap();
    assert_eq!(first.frame_index, 2);
    let e = out.message().await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let (frames, last, _) = grpc_state(c, id).await;
    assert_eq!((frames, last), (3, 3.0));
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
    let before = grpc_state(&mut c, &id).await;
    for (name, f, code, text) in bad_grpc_frames() {
        let e = c
            .decide(pb::DecideRequest {
                session_id: id.clone(),
                frame: Some(f),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), code, "{name}: {e:?}");
        assert!(e.message().contains(text), "{name}: {:?}", e.message());
        assert_eq!(
            grpc_state(&mut c, &id).await,
            before,
            "{name} changed the session"
        );
    }
    grpc_refuses_malformed_protobuf(server.grpc_addr, &id).await;
    assert_eq!(
        grpc_state(&mut c, &id).await,
        before,
        "malformed messages changed the session"
    );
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
    grpc_refuses_missing_sessions(&mut c).await;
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
    grpc_stream_ends_on_a_rejected_frame(&mut c, &id).await;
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
    let e = c.create_session(bad.clone()).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("planner"), "{}", e.message());
    bad.planner = pb::Planner::Pomcp as i32;
    bad.settings.as_mut().unwrap().particles = 1_000_000;
    let e = c.create_session(bad.clone()).await.unwrap_err();
    assert!(
        e.message().contains("settings.particles"),
        "{}",
        e.message()
    );
    bad.settings.as_mut().unwrap().particles = 0;
    bad.settings.as_mut().unwrap().exploration = f64::NAN;
    let e = c.create_session(bad.clone()).await.unwrap_err();
    assert!(
        e.message().contains("settings.exploration"),
        "{}",
        e.message()
    );
    bad.settings.as_mut().unwrap().exploration = 0.0;
    bad.context.as_mut().unwrap().ego_route = 0;
    let e = c.create_session(bad.clone()).await.unwrap_err();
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

/// A good REST frame at time `t`.
fn good_json(t: f64) -> Value {
    json!({"timestamp_s": t, "ego": {"x": 1.75, "y": -30.0, "speed": 4.0},
           "objects": {"objects": []}})
}

/// JSON frames the REST edge must refuse: each with its status, its error code and a text
/// its message holds.
fn bad_json_frames() -> Vec<(&'static str, Value, u16, &'static str, &'static str)> {
    let good = good_json;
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
    vec![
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
            "repeated with other content",
            json!({"timestamp_s": 1.0, "ego": {"x": 1.75, "y": -30.0, "speed": 5.0},
                   "objects": {"objects": []}}),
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
    ]
}

/// Bodies that are no JSON frame: malformed JSON, and numbers JSON cannot carry or our
/// types cannot hold; each with a text its message holds.
fn malformed_json_bodies() -> Vec<(&'static str, String, &'static str)> {
    let frame_text =
        |ego: &str, extra: &str| format!(r#"{{"timestamp_s": 2.0, "ego": {{{ego}}}{extra}}}"#);
    let lidar_text = |step: &str, count: &str| {
        frame_text(
            r#""x": 1.75, "y": -30.0, "speed": 4.0"#,
            &format!(
                r#", "lidar": [{{"fields": [], "point_step": {step}, "point_count": {count}, "data": ""}}]"#
            ),
        )
    };
    vec![
        ("truncated", "{\"timestamp_s\": ".into(), ""),
        (
            "NaN",
            frame_text(r#""x": NaN, "y": -30.0, "speed": 4.0"#, ""),
            "",
        ),
        (
            "infinity",
            frame_text(r#""x": 1e999, "y": -30.0, "speed": 4.0"#, ""),
            "",
        ),
        ("negative size", lidar_text("-12", "1"), "point_step"),
        ("absurd count", lidar_text("12", "1e12"), "point_count"),
        (
            "wrong type",
            frame_text(r#""x": "east", "y": -30.0, "speed": 4.0"#, ""),
            "ego.x",
        ),
        ("not JSON", "\u{0}\u{1}binary".into(), ""),
    ]
}

/// Bad session requests: each 400, and once two sessions are open, a third is 429.
async fn rest_refuses_bad_sessions(http: &reqwest::Client, base: &str, create: &Value) {
    let url = format!("{base}/v1/sessions");
    for (name, field, value, text) in [
        ("unknown planner", "planner", json!("magic"), "magic"),
        (
            "too many particles",
            "settings",
            json!({"particles": 100000}),
            "settings.particles",
        ),
        (
            "negative deadline",
            "settings",
            json!({"deadline_ms": -1}),
            "deadline_ms",
        ),
        ("the oracle", "planner", json!("oracle"), "oracle"),
    ] {
        let mut bad = create.clone();
        bad[field] = value;
        let (status, err) = post(http, url.clone(), bad).await;
        assert_eq!(status, 400, "{name}: {err}");
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(text), "{name}: {message}");
    }
    let (status, _) = post(http, url.clone(), create.clone()).await;
    assert_eq!(status, 201);
    let (status, err) = post(http, url, create.clone()).await;
    assert_eq!(status, 429);
    assert_eq!(err["error"]["code"], "resource_exhausted");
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
    let (status, d) = post(&http, frames.clone(), good_json(1.0)).await;
    assert_eq!(status, 200, "{d}");
    let session = format!("{base}/v1/sessions/{id}");
    for (name, body, want, code, text) in bad_json_frames() {
        let (status, err) = post(&http, frames.clone(), body).await;
        assert_eq!(status, want, "{name}: {err}");
        assert_eq!(err["error"]["code"], code, "{name}: {err}");
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(text), "{name}: {message}");
        let info = common::get_json(&http, session.clone()).await;
        assert_eq!(info["frames"], 1, "{name} changed the session");
        assert_eq!(info["last_timestamp_s"], 1.0, "{name} changed the session");
    }
    for (name, body, text) in malformed_json_bodies() {
        let r = http
            .post(frames.clone())
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{name}");
        let err: Value = r.json().await.unwrap();
        assert_eq!(err["error"]["code"], "invalid_argument", "{name}");
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(text), "{name}: {message}");
        let info = common::get_json(&http, session.clone()).await;
        assert_eq!(info["frames"], 1, "{name} changed the session");
    }
    // A closed session's frames are not found, and so are an unknown one's.
    let other = common::open_rest(&http, &base, PlannerKind::Fsm).await;
    let r = http
        .delete(format!("{base}/v1/sessions/{other}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    for missing in [other.as_str(), "abc"] {
        let url = format!("{base}/v1/sessions/{missing}/frames");
        let (status, err) = post(&http, url, good_json(5.0)).await;
        assert_eq!(
            (status, err["error"]["code"].as_str()),
            (404, Some("not_found")),
            "{missing}"
        );
    }
    rest_refuses_bad_sessions(&http, &base, &create).await;
    server.shutdown().await;
}

fn base64_zeros(n: usize) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(vec![0u8; n])
}
