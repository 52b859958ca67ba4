//! The routing header `x-rowguard-session` (docs/API.md "Routing"): a caller-chosen id,
//! header and body that must agree, and ALREADY_EXISTS for an id in use, over both
//! transports.

use crate::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, SESSION_HEADER};
use tonic::Code;

fn with_key<T>(message: T, key: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    r.metadata_mut()
        .insert(SESSION_HEADER, key.parse().expect("ascii"));
    r
}

const ID: &str = "0123456789abcdef0123456789abcdef";
const OTHER: &str = "fedcba9876543210fedcba9876543210";

#[tokio::test]
async fn grpc_sessions_are_routed_by_a_header_that_must_agree_with_the_body() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    // The id in the header alone names the new session.
    let created = c
        .create_session(with_key(
            create_session_to(&common::create(PlannerKind::Fsm)),
            ID,
        ))
        .await
        .expect("created")
        .into_inner();
    assert_eq!(created.session.expect("a session").session_id, ID);
    // The same id again: taken.
    let mut again = create_session_to(&common::create(PlannerKind::Fsm));
    again.session_id = ID.into();
    let e = c.create_session(again.clone()).await.unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists, "{e:?}");
    // Header and body disagree on creation.
    again.session_id = OTHER.into();
    let e = c
        .create_session(with_key(again.clone(), ID))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains(SESSION_HEADER), "{}", e.message());
    // An id not of the service's form.
    again.session_id = "not-hex".into();
    let e = c.create_session(again).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("session_id"), "{}", e.message());

    // Decide, Get and Close with an agreeing header work, a disagreeing one is refused
    // before it touches the session.
    let decide = |key: &str, t: f64| {
        with_key(
            pb::DecideRequest {
                session_id: ID.into(),
                frame: Some(common::frame(t)),
            },
            key,
        )
    };
    c.decide(decide(ID, 0.0)).await.expect("decided");
    let e = c.decide(decide(OTHER, 0.1)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let get = |key| {
        with_key(
            pb::GetSessionRequest {
                session_id: ID.into(),
            },
            key,
        )
    };
    assert_eq!(
        c.get_session(get(ID))
            .await
            .unwrap()
            .into_inner()
            .session
            .unwrap()
            .frames,
        1
    );
    assert_eq!(
        c.get_session(get(OTHER)).await.unwrap_err().code(),
        Code::InvalidArgument
    );

    // A Drive stream: the header is checked against the first message.
    let first = pb::DriveRequest {
        session_id: ID.into(),
        frame: Some(common::frame(0.2)),
    };
    let mut replies = c
        .drive(with_key(tokio_stream::iter(vec![first.clone()]), OTHER))
        .await
        .expect("the stream opens")
        .into_inner();
    let e = replies.message().await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    let mut replies = c
        .drive(with_key(tokio_stream::iter(vec![first]), ID))
        .await
        .expect("the stream opens")
        .into_inner();
    assert!(replies.message().await.expect("a reply").is_some());

    let close = |key| {
        with_key(
            pb::CloseSessionRequest {
                session_id: ID.into(),
            },
            key,
        )
    };
    assert_eq!(
        c.close_session(close(OTHER)).await.unwrap_err().code(),
        Code::InvalidArgument
    );
    assert_eq!(
        c.close_session(close(ID))
            .await
            .unwrap()
            .into_inner()
            .frames,
        2
    );
    server.shutdown().await;
}

#[tokio::test]
async fn rest_sessions_are_routed_by_a_header_that_must_agree_with_the_path() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let create = common::create(PlannerKind::Fsm);
    let post = |key: Option<&str>, body: &rowguard::service::CreateSession| {
        let mut r = http.post(format!("{base}/v1/sessions")).json(body);
        if let Some(k) = key {
            r = r.header(SESSION_HEADER, k);
        }
        r.send()
    };
    let r = post(Some(ID), &create).await.unwrap();
    assert_eq!(r.status(), 201);
    let info: serde_json::Value = r.json().await.unwrap();
    assert_eq!(info["session_id"], ID);
    let mut chosen = create.clone();
    chosen.session_id = Some(ID.into());
    let r = post(None, &chosen).await.unwrap();
    assert_eq!(r.status(), 409);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "already_exists");
    chosen.session_id = Some(OTHER.into());
    let r = post(Some(ID), &chosen).await.unwrap();
    assert_eq!(r.status(), 400);
    // The body's id alone names the session too.
    let r = post(None, &chosen).await.unwrap();
    assert_eq!(r.status(), 201);

    let frame = serde_json::json!({
        "timestamp_s": 0.0,
        "ego": {"x": 1.75, "y": -30.0, "speed": 4.0, "heading": std::f64::consts::FRAC_PI_2},
        "objects": {"objects": []}
    });
    // The status of `request` with the header's values `keys`.
    let status = |request: reqwest::RequestBuilder, keys: &[&str]| {
        let request = keys
            .iter()
            .fold(request, |r, k| r.header(SESSION_HEADER, *k));
        async move { request.send().await.unwrap().status() }
    };
    let frames = format!("{base}/v1/sessions/{ID}/frames");
    let r = http
        .post(&frames)
        .header(SESSION_HEADER, OTHER)
        .json(&frame)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let body: serde_json::Value = r.json().await.unwrap();
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("differs from the path's session id"),
        "{body}"
    );
    // Two values of the header: refused, whatever they say.
    assert_eq!(
        status(http.post(&frames).json(&frame), &[ID, ID]).await,
        400
    );
    assert_eq!(status(http.post(&frames).json(&frame), &[ID]).await, 200);
    let session = format!("{base}/v1/sessions/{ID}");
    assert_eq!(status(http.get(&session), &[OTHER]).await, 400);
    assert_eq!(status(http.delete(&session), &[OTHER]).await, 400);
    assert_eq!(status(http.delete(&session), &[ID]).await, 200);
    // The OpenAPI document names the header on every route of a session, and the 409.
    let doc = common::get_json(&http, format!("{base}/openapi.json")).await;
    for (path, method) in [
        ("/v1/sessions", "post"),
        ("/v1/sessions/{session_id}", "get"),
        ("/v1/sessions/{session_id}", "delete"),
        ("/v1/sessions/{session_id}/frames", "post"),
    ] {
        let params = doc["paths"][path][method]["parameters"]
            .as_array()
            .expect(path);
        assert!(
            params
                .iter()
                .any(|p| p["name"] == SESSION_HEADER && p["in"] == "header"),
            "{method} {path}: {params:?}"
        );
    }
    assert!(doc["paths"]["/v1/sessions"]["post"]["responses"]["409"].is_object());
    assert!(doc["components"]["schemas"]["CreateSession"]["properties"]["session_id"].is_object());
    // Refusals are counted as the caller's errors.
    let m = common::Exposition::scrape(&base).await;
    assert!(
        m.sum("rowguard_errors_total", &["code=\"invalid_argument\""])
            .unwrap_or(0.0)
            >= 5.0,
        "invalid_argument not counted"
    );
    assert_eq!(
        m.sum("rowguard_errors_total", &["code=\"already_exists\""]),
        Some(1.0)
    );
    server.shutdown().await;
}
