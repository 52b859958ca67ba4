//! Bearer-token authentication over both transports: without the token a call learns
//! UNAUTHENTICATED / 401 and nothing more; with it, everything works; health stays open.

use super::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::ServeConfig;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use tonic::Code;
use tonic_health::pb::health_client::HealthClient;

const TOKEN: &str = "rowguard-test-token-7f3a9c";

fn with_header<T>(message: T, value: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    if let Some(v) = value {
        r.metadata_mut()
            .insert("authorization", v.parse().expect("ascii"));
    }
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_needs_the_token_and_health_does_not() {
    let server = common::start_with(ServeConfig {
        auth_token: Some(TOKEN.into()),
        ..ServeConfig::default()
    })
    .await;
    let mut client = common::grpc(&server).await;
    let right = format!("Bearer {TOKEN}");
    for header in [None, Some("Bearer wrong-token-0000000000"), Some(TOKEN)] {
        let err = client
            .list_planners(with_header(pb::ListPlannersRequest {}, header))
            .await
            .unwrap_err();
        assert_eq!(err.code(), Code::Unauthenticated, "{header:?}");
        assert_eq!(err.message(), "missing or invalid bearer token");
        let err = client
            .create_session(with_header(
                create_session_to(&common::create(PlannerKind::Fsm)),
                header,
            ))
            .await
            .unwrap_err();
        assert_eq!(err.code(), Code::Unauthenticated);
    }
    assert!(
        server
            .core
            .list_sessions(&rowguard::service::Caller::named("default", true))
            .is_empty(),
        "nothing was created"
    );
    let planners = client
        .list_planners(with_header(pb::ListPlannersRequest {}, Some(&right)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(planners.planners.len(), 4);
    let session = client
        .create_session(with_header(
            create_session_to(&common::create(PlannerKind::Fsm)),
            Some(&right),
        ))
        .await
        .unwrap()
        .into_inner();
    assert!(session.session.is_some());
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", server.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let status = HealthClient::new(channel)
        .check(tonic_health::pb::HealthCheckRequest {
            service: "rowguard.v1.DecisionService".into(),
        })
        .await
        .unwrap()
        .into_inner()
        .status;
    assert_eq!(
        status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rest_needs_the_token_and_health_does_not() {
    let server = common::start_with(ServeConfig {
        auth_token: Some(TOKEN.into()),
        ..ServeConfig::default()
    })
    .await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    for path in ["/v1/planners", "/v1/sessions", "/metrics", "/openapi.json"] {
        for header in [None, Some("Bearer nope-nope-nope-nope"), Some(TOKEN)] {
            let mut request = http.get(format!("{base}{path}"));
            if let Some(h) = header {
                request = request.header("authorization", h);
            }
            let response = request.send().await.unwrap();
            assert_eq!(response.status(), 401, "{path} {header:?}");
            assert_eq!(
                response.headers()["www-authenticate"].to_str().unwrap(),
                "Bearer"
            );
            let body: serde_json::Value = response.json().await.unwrap();
            assert_eq!(body["error"]["code"], "unauthenticated");
            assert_eq!(body["error"]["message"], "missing or invalid bearer token");
        }
    }
    // An unauthenticated POST creates nothing, whatever its body.
    let response = http
        .post(format!("{base}/v1/sessions"))
        .json(&common::create(PlannerKind::Fsm))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 401);
    assert!(
        server
            .core
            .list_sessions(&rowguard::service::Caller::named("default", true))
            .is_empty()
    );
    let response = http
        .post(format!("{base}/v1/sessions"))
        .bearer_auth(TOKEN)
        .json(&common::create(PlannerKind::Fsm))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 201);
    for path in ["/healthz", "/readyz"] {
        let status = http
            .get(format!("{base}{path}"))
            .send()
            .await
            .unwrap()
            .status();
        assert_eq!(status, 200, "{path}");
    }
    server.shutdown().await;
}

#[tokio::test]
async fn a_weak_token_stops_the_server_from_starting() {
    let config = ServeConfig {
        auth_token: Some("short".into()),
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        ..ServeConfig::default()
    };
    let err = rowguard::service::start(config)
        .await
        .err()
        .expect("refused");
    assert!(err.to_string().contains("bearer token"), "{err}");
}
