//! At capacity (docs/API.md "At capacity"): while a client's recent frames take more than
//! `core.admit_below` of their deadline, its new sessions are refused, over both
//! transports; its open sessions go on, another client still opens sessions, and the
//! door opens again once the load is gone. A new session is also refused where its share
//! would take the load past the bound, and a burst waits until one of its sessions has
//! been answered, so that the gauge has something to measure by.

use super::common;
use super::signed;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use rowguard::service::{
    CoreConfig, ServeConfig, SessionSettings, UNMEASURED_SESSIONS, parse_clients,
};
use std::time::Duration;
use tonic::Code;

const BUSY: &str = "busy-token-aaaaaaaaaaaaaaa";
const OTHER: &str = "other-token-bbbbbbbbbbbbbb";

fn create(settings: SessionSettings) -> pb::CreateSessionRequest {
    let mut c = common::create(PlannerKind::Pomcp);
    c.settings = settings;
    create_session_to(&c)
}

/// A server for the clients `tokens` names (`name:token` lines), without a frame-rate
/// limit, so that a client's frames come as fast as they are answered.
async fn server_for(tokens: &str) -> rowguard::service::RunningServer {
    common::start_with(ServeConfig {
        clients: parse_clients(tokens).unwrap(),
        core: CoreConfig {
            frame_rate_hz: 0.0,
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await
}

/// Opens, for the busy client, a session whose frames miss their 20 ms deadline (POMCP at
/// 100 000 simulations), and sends it `frames` frames four a second of scenario time (the
/// ego stays short of the junction): its id, and how many frames missed.
async fn overload(c: &mut common::Grpc, frames: u32) -> (String, u32) {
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
    let mut missed = 0;
    for k in 0..frames {
        let d = c
            .decide(decide(&id, f64::from(k) * 0.25))
            .await
            .unwrap()
            .into_inner();
        missed += u32::from(d.decision.unwrap().degraded);
    }
    (id, missed)
}

/// The busy client's REST refusal of a new session: 429 with `Retry-After`, and its body.
async fn rest_refusal(server: &rowguard::service::RunningServer) -> serde_json::Value {
    let r = reqwest::Client::new()
        .post(format!("{}/v1/sessions", common::rest(server)))
        .bearer_auth(BUSY)
        .json(&common::create(PlannerKind::Fsm))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429);
    assert!(r.headers().contains_key("retry-after"));
    r.json().await.unwrap()
}

/// The busy client's frame at `t` for session `id`.
fn decide(id: &str, t: f64) -> tonic::Request<pb::DecideRequest> {
    signed(
        pb::DecideRequest {
            session_id: id.to_string(),
            frame: Some(common::frame(t)),
        },
        BUSY,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_at_capacity_opens_no_new_sessions_until_its_load_is_gone() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = server_for(&format!("busy:{BUSY}\nother:{OTHER}\n")).await;
    let mut c = common::grpc(&server).await;
    // Frames that take their whole 20 ms deadline.
    let (id, missed) = overload(&mut c, 20).await;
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
    let body = rest_refusal(&server).await;
    assert_eq!(body["error"]["code"], "resource_exhausted", "{body}");
    // Its open session is still answered, and another client is not shut out.
    assert!(c.decide(decide(&id, 5.0)).await.is_ok());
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

/// Opens a default FSM session for `token` over gRPC, or gives the refusal.
async fn try_open(c: &mut common::Grpc, token: &str) -> Result<String, tonic::Status> {
    let mut create = common::create(PlannerKind::Fsm);
    create.settings = SessionSettings::default();
    Ok(c.create_session(signed(create_session_to(&create), token))
        .await?
        .into_inner()
        .session
        .unwrap()
        .session_id)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_of_new_sessions_waits_for_an_answer_to_measure_by() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = server_for(&format!("busy:{BUSY}\nother:{OTHER}\n")).await;
    let mut c = common::grpc(&server).await;
    let mut ids = Vec::new();
    for _ in 0..UNMEASURED_SESSIONS {
        ids.push(try_open(&mut c, BUSY).await.expect("admitted unmeasured"));
    }
    // None of them answered yet: the load they bring is not known, so no more, over
    // either transport; another client is not held back.
    let e = try_open(&mut c, BUSY).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("none has been answered"),
        "{}",
        e.message()
    );
    let body = rest_refusal(&server).await;
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("none has been answered"),
        "{body}"
    );
    try_open(&mut c, OTHER)
        .await
        .expect("another client is admitted");
    // One light frame answered: its share of the deadline, scaled to every session the
    // client would have, is far below the bound, so the door opens.
    c.decide(decide(&ids[0], 0.0)).await.expect("answered");
    try_open(&mut c, BUSY)
        .await
        .expect("admitted once one is answered");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_session_is_refused_when_its_share_would_pass_the_bound() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = server_for(&format!("busy:{BUSY}\n")).await;
    let mut c = common::grpc(&server).await;
    overload(&mut c, 20).await;
    // Without frames the load fades (it halves every second). On its way down it passes
    // the band where it is under the bound itself but a second session would double it
    // past the bound: refused then, as "with this one", before the door opens.
    let (mut by_level, mut by_share) = (0, 0);
    let start = std::time::Instant::now();
    loop {
        match try_open(&mut c, BUSY).await {
            Ok(_) => break,
            Err(e) => {
                assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
                if e.message().contains("and this one") {
                    by_share += 1;
                } else {
                    by_level += 1;
                }
            }
        }
        assert!(start.elapsed() < Duration::from_secs(10), "never admitted");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(by_level > 0, "refused at first by the level itself");
    assert!(
        by_share > 0,
        "refused for the share the new session would add ({by_level} by the level)"
    );
    server.shutdown().await;
}
