//! The gRPC API: lifecycle, streaming order, concurrency, health and reflection.

use super::common::{self, frame, open};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use tokio_stream::StreamExt;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_lives_from_create_to_close() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let planners = c
        .list_planners(pb::ListPlannersRequest {})
        .await
        .unwrap()
        .into_inner()
        .planners;
    let names: Vec<&str> = planners.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["fsm", "qmdp", "pomcp", "despot"]);

    let id = open(&mut c, PlannerKind::Qmdp).await;
    assert_eq!(id.len(), 32, "128 bits as hex: {id}");
    assert!(id.chars().all(|ch| ch.is_ascii_hexdigit()));
    let before = c
        .get_session(pb::GetSessionRequest {
            session_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!(before.frames, 0);
    assert!(before.belief.is_none());

    for t in 0..3 {
        let d = c
            .decide(pb::DecideRequest {
                session_id: id.clone(),
                frame: Some(frame(t as f64)),
            })
            .await
            .unwrap()
            .into_inner()
            .decision
            .unwrap();
        assert_eq!(d.frame_index, t);
        assert!((0.0..=1.0).contains(&d.confidence));
        assert_eq!(d.action_values.len(), 3);
        assert!(!d.degraded, "{}", d.reason);
        // The east vehicle is tracked, so its intent is reported.
        assert!(
            d.intents
                .iter()
                .any(|i| i.approach == pb::Approach::East as i32 && i.presence > 0.5),
            "{:?}",
            d.intents
        );
    }
    let after = c
        .get_session(pb::GetSessionRequest {
            session_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap();
    assert_eq!(after.frames, 3);
    assert_eq!(after.last_timestamp_s, 2.0);
    let belief = after.belief.expect("a belief after frames");
    assert_eq!(belief.particles, 500);
    assert_eq!(belief.road_users.len(), 3);

    let listed = c
        .list_sessions(pb::ListSessionsRequest {})
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].session_id, id);

    let closed = c
        .close_session(pb::CloseSessionRequest {
            session_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(closed.frames, 3);
    let gone = c
        .get_session(pb::GetSessionRequest { session_id: id })
        .await
        .unwrap_err();
    assert_eq!(gone.code(), tonic::Code::NotFound);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_answers_every_frame_in_order() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let id = open(&mut c, PlannerKind::Pomcp).await;
    let n = 40;
    let frames: Vec<pb::DriveRequest> = (0..n)
        .map(|t| pb::DriveRequest {
            session_id: if t == 0 { id.clone() } else { String::new() },
            frame: Some(frame(t as f64 * 0.5)),
        })
        .collect();
    let mut out = c
        .drive(tokio_stream::iter(frames))
        .await
        .unwrap()
        .into_inner();
    let mut seen = Vec::new();
    while let Some(r) = out.next().await {
        seen.push(r.unwrap().decision.unwrap().frame_index);
    }
    assert_eq!(seen, (0..n).collect::<Vec<u64>>());
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hundred_and_twenty_sessions_stream_at_once() {
    // What is tested is 120 streams at once, not admission: a client that opens 120
    // sessions together is refused part-way by default (docs/API.md "At capacity";
    // tests/adversarial/capacity.rs).
    let server = common::start(CoreConfig {
        admit_below: 0.0,
        ..CoreConfig::default()
    })
    .await;
    let c = common::grpc(&server).await;
    let planners = [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
    ];
    let tasks: Vec<_> = (0..120)
        .map(|i| {
            let mut c = c.clone();
            let planner = planners[i % 4];
            tokio::spawn(async move {
                let id = open(&mut c, planner).await;
                let frames: Vec<pb::DriveRequest> = (0..10)
                    .map(|t| pb::DriveRequest {
                        session_id: id.clone(),
                        frame: Some(frame(t as f64)),
                    })
                    .collect();
                let mut out = c
                    .drive(tokio_stream::iter(frames))
                    .await
                    .unwrap()
                    .into_inner();
                let mut n = 0u64;
                while let Some(r) = out.next().await {
                    assert_eq!(r.unwrap().decision.unwrap().frame_index, n);
                    n += 1;
                }
                (id, n)
            })
        })
        .collect();
    let mut ids = std::collections::HashSet::new();
    for t in tasks {
        let (id, n) = t.await.unwrap();
        assert_eq!(n, 10);
        ids.insert(id);
    }
    assert_eq!(ids.len(), 120, "session ids are distinct");
    // 128 random bits from the OS-seeded CSPRNG, as 32 hex digits: no counter, no clock.
    for id in &ids {
        assert!(
            id.len() == 32 && id.bytes().all(|b| b.is_ascii_hexdigit()),
            "{id}"
        );
    }
    let ones: u32 = ids
        .iter()
        .map(|id| u128::from_str_radix(id, 16).unwrap().count_ones())
        .sum();
    let share = f64::from(ones) / (120.0 * 128.0);
    assert!((0.45..0.55).contains(&share), "bits set: {share}");
    let mut c = c;
    let listed = c
        .list_sessions(pb::ListSessionsRequest {})
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(listed.len(), 120);
    assert!(listed.iter().all(|s| s.frames == 10));
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_serves_and_reflection_lists_the_service() {
    let server = common::start(CoreConfig::default()).await;
    let url = format!("http://{}", server.grpc_addr);
    let channel = tonic::transport::Channel::from_shared(url)
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = HealthClient::new(channel.clone());
    for service in ["", "rowguard.v1.DecisionService"] {
        let status = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner()
            .status;
        assert_eq!(status, ServingStatus::Serving as i32, "{service:?}");
    }
    // Both reflection versions list the services: v1, and v1alpha for the tools (grpcurl
    // before 1.9, many IDEs) that only speak it.
    macro_rules! list_services {
        ($version:ident) => {{
            use tonic_reflection::pb::$version::ServerReflectionRequest;
            use tonic_reflection::pb::$version::server_reflection_client::ServerReflectionClient;
            use tonic_reflection::pb::$version::server_reflection_request::MessageRequest;
            use tonic_reflection::pb::$version::server_reflection_response::MessageResponse;
            let request = ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::ListServices(String::new())),
            };
            let mut replies = ServerReflectionClient::new(channel.clone())
                .server_reflection_info(tokio_stream::iter(vec![request]))
                .await
                .unwrap()
                .into_inner();
            let reply = replies.next().await.unwrap().unwrap();
            let Some(MessageResponse::ListServicesResponse(list)) = reply.message_response else {
                panic!("not a service list: {reply:?}");
            };
            list.service
                .into_iter()
                .map(|s| s.name)
                .collect::<Vec<String>>()
        }};
    }
    for names in [list_services!(v1), list_services!(v1alpha)] {
        assert!(
            names.contains(&"rowguard.v1.DecisionService".to_string()),
            "{names:?}"
        );
        assert!(
            names.contains(&"grpc.health.v1.Health".to_string()),
            "{names:?}"
        );
    }

    // Health turns NOT_SERVING on shutdown; a watcher sees it before the stream ends.
    let mut watch = health
        .watch(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    let first = watch.next().await.unwrap().unwrap();
    assert_eq!(first.status, ServingStatus::Serving as i32);
    let stopping = tokio::spawn(server.shutdown());
    let mut saw_not_serving = false;
    while let Some(Ok(m)) = watch.next().await {
        if m.status == ServingStatus::NotServing as i32 {
            saw_not_serving = true;
            break;
        }
    }
    assert!(saw_not_serving);
    stopping.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gzip_works_both_ways() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server)
        .await
        .send_compressed(tonic::codec::CompressionEncoding::Gzip)
        .accept_compressed(tonic::codec::CompressionEncoding::Gzip);
    let id = open(&mut c, PlannerKind::Fsm).await;
    let response = c
        .decide(pb::DecideRequest {
            session_id: id,
            frame: Some(frame(0.0)),
        })
        .await
        .unwrap();
    assert_eq!(
        response
            .metadata()
            .get("grpc-encoding")
            .and_then(|v| v.to_str().ok()),
        Some("gzip"),
        "the reply is compressed"
    );
    assert_eq!(response.into_inner().decision.unwrap().frame_index, 0);
    server.shutdown().await;
}
