//! At capacity (docs/API.md "At capacity"): while a client's recent frames take more than
//! `core.admit_below` of their deadline, its new sessions are refused, over both
//! transports; its open sessions go on, another client still opens sessions, and the
//! door opens again once the load is gone.

use super::common;
use super::signed;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, ServeConfig, SessionSettings, parse_clients};
use std::time::Duration;
use tonic::Code;

const BUSY: &str = "busy-token-aaaaaaaaaaaaaaa";
const OTHER: &str = "other-token-bbbbbbbbbbbbbb";

fn create(settings: SessionSettings) -> pb::CreateSessionRequest {
    let mut c = common::create(PlannerKind::Pomcp);
    c.settings = settings;
    create_session_to(&c)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_at_capacity_opens_no_new_sessions_until_its_load_is_gone() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let clients = parse_clients(&format!("busy:{BUSY}\nother:{OTHER}\n")).unwrap();
    let server = common::start_with(ServeConfig {
        clients,
        core: CoreConfig {
            frame_rate_hz: 0.0,
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    // Frames that take their whole 20 ms deadline (POMCP at 100 000 simulations).
    let heavy = SessionSettings {
        simulations: Some(100_000),
        deadline_ms: Some(20.0),
        ..SessionSettings::default()
    };
    let id = c
        .create_session(signed(create(heavy), BUSY))
        .await
        .expect("admitted while idle")
        .into_inner()
        .session
        .unwrap()
        .session_id;
    let decide = |t: f64| {
        signed(
            pb::DecideRequest {
                session_id: id.clone(),
                frame: Some(common::frame(t)),
            },
            BUSY,
        )
    };
    let mut missed = 0;
    for k in 0..20 {
        // Four frames a second: the ego stays short of the junction.
        let d = c
            .decide(decide(f64::from(k) * 0.25))
            .await
            .unwrap()
            .into_inner();
        missed += u32::from(d.decision.unwrap().degraded);
    }
    assert!(
        missed >= 15,
        "the frames miss their deadline: {missed} of 20"
    );
    // gRPC and REST refuse the busy client's new sessions, naming why.
    let e = c
        .create_session(signed(create(SessionSettings::default()), BUSY))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("at capacity"), "{}", e.message());
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let r = http
        .post(format!("{base}/v1/sessions"))
        .bearer_auth(BUSY)
        .json(&common::create(PlannerKind::Fsm))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429);
    assert!(r.headers().contains_key("retry-after"));
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "resource_exhausted", "{body}");
    // Its open session is still answered, and another client is not shut out.
    assert!(c.decide(decide(5.0)).await.is_ok());
    c.create_session(signed(create(SessionSettings::default()), OTHER))
        .await
        .expect("another client's session is admitted");
    // Without frames the load fades (it halves every second): the door opens again.
    tokio::time::sleep(Duration::from_secs(4)).await;
    c.create_session(signed(create(SessionSettings::default()), BUSY))
        .await
        .expect("admitted once the load is gone");
    server.shutdown().await;
}
