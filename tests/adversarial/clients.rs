//! One client cannot read, change or close another's session, over either transport: every
//! attempt is NOT_FOUND / 404 (ids leak nothing), and an operator token lists them all.

use super::common;
use super::signed;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{ServeConfig, parse_clients};
use tonic::Code;
use tonic::transport::Channel;

const OWNER: &str = "owner-token-aaaaaaaaaaaa";
const STRANGER: &str = "stranger-token-bbbbbbbbb";
const OPERATOR: &str = "operator-token-ccccccccc";

async fn grpc_session(c: &mut DecisionServiceClient<Channel>, token: &str) -> String {
    c.create_session(signed(
        create_session_to(&common::create(PlannerKind::Fsm)),
        token,
    ))
    .await
    .unwrap()
    .into_inner()
    .session
    .unwrap()
    .session_id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_client_reaches_another_clients_session() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let clients = parse_clients(&format!(
        "owner:{OWNER}\nstranger:{STRANGER}\nops:{OPERATOR} admin\n"
    ))
    .unwrap();
    let server = common::start_with(ServeConfig {
        clients,
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let grpc_id = grpc_session(&mut c, OWNER).await;
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let rest_id =
        common::open_rest_as(&http, &base, Some(OWNER), &common::create(PlannerKind::Fsm)).await;
    let mut successes = 0;
    for id in [&grpc_id, &rest_id] {
        for token in [STRANGER, OPERATOR] {
            // gRPC: get, decide, drive, close.
            let get = c
                .get_session(signed(
                    pb::GetSessionRequest {
                        session_id: id.clone(),
                    },
                    token,
                ))
                .await;
            let decide = c
                .decide(signed(
                    pb::DecideRequest {
                        session_id: id.clone(),
                        frame: Some(common::frame(1e9)),
                    },
                    token,
                ))
                .await;
            let close = c
                .close_session(signed(
                    pb::CloseSessionRequest {
                        session_id: id.clone(),
                    },
                    token,
                ))
                .await;
            for (what, r) in [
                ("get", get.map(|_| ())),
                ("decide", decide.map(|_| ())),
                ("close", close.map(|_| ())),
            ] {
                match r {
                    Ok(()) => successes += 1,
                    Err(e) => assert_eq!(e.code(), Code::NotFound, "{what}: {e:?}"),
                }
            }
            let drive = c
                .drive(signed(
                    tokio_stream::iter([pb::DriveRequest {
                        session_id: id.clone(),
                        frame: Some(common::frame(1e9)),
                    }]),
                    token,
                ))
                .await
                .unwrap()
                .into_inner()
                .message()
                .await;
            match drive {
                Err(e) => assert_eq!(e.code(), Code::NotFound, "drive: {e:?}"),
                Ok(_) => successes += 1,
            }
            // REST: get, frame, close.
            let url = format!("{base}/v1/sessions/{id}");
            for request in [
                http.get(&url),
                http.post(format!("{url}/frames")).json(&serde_json::json!({
                    "timestamp_s": 1e9, "ego": {"x": 1.75, "y": -30.0, "speed": 4.0}})),
                http.delete(&url),
            ] {
                let status = request.bearer_auth(token).send().await.unwrap().status();
                if status.is_success() {
                    successes += 1;
                } else {
                    assert_eq!(status, 404);
                }
            }
        }
    }
    assert_eq!(successes, 0, "another client reached a session");
    // The stranger lists nothing; the operator lists both; the owner's sessions are as
    // they were (no frame, no close, no poisoned timestamp).
    let listed = |token: &'static str| {
        let (http, base) = (http.clone(), base.clone());
        async move {
            http.get(format!("{base}/v1/sessions"))
                .bearer_auth(token)
                .send()
                .await
                .unwrap()
                .json::<Vec<serde_json::Value>>()
                .await
                .unwrap()
        }
    };
    assert!(listed(STRANGER).await.is_empty());
    assert_eq!(listed(OPERATOR).await.len(), 2);
    let own = listed(OWNER).await;
    assert_eq!(own.len(), 2);
    assert!(own.iter().all(|s| s["frames"] == 0));
    let mut owner = c.clone();
    let d = owner
        .decide(signed(
            pb::DecideRequest {
                session_id: grpc_id.clone(),
                frame: Some(common::frame(1.0)),
            },
            OWNER,
        ))
        .await
        .expect("the owner's frames still go in")
        .into_inner();
    assert_eq!(d.decision.unwrap().frame_index, 0);
    // Per-client accounting: the frame is the owner's.
    let metrics = http
        .get(format!("{base}/metrics"))
        .bearer_auth(OPERATOR)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        metrics.contains("rowguard_client_frames_total{client=\"owner\"} 1"),
        "{metrics}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_client_cannot_take_every_session() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let clients = parse_clients(&format!("owner:{OWNER}\nstranger:{STRANGER}\n")).unwrap();
    let mut config = ServeConfig {
        clients,
        ..ServeConfig::default()
    };
    config.core.max_sessions = 6;
    config.core.client_max_sessions = 3;
    let server = common::start_with(config).await;
    let mut c = common::grpc(&server).await;
    for _ in 0..3 {
        grpc_session(&mut c, STRANGER).await;
    }
    let e = c
        .create_session(signed(
            create_session_to(&common::create(PlannerKind::Fsm)),
            STRANGER,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert!(
        e.message().contains("limit of 3 sessions"),
        "{}",
        e.message()
    );
    // Over REST the refusal says when to come back.
    let refused = reqwest::Client::new()
        .post(format!("{}/v1/sessions", common::rest(&server)))
        .bearer_auth(STRANGER)
        .json(&common::create(PlannerKind::Fsm))
        .send()
        .await
        .unwrap();
    assert_eq!(refused.status(), 429);
    assert!(refused.headers().contains_key("retry-after"));
    // The other client still opens its own.
    grpc_session(&mut c, OWNER).await;
    server.shutdown().await;
}
