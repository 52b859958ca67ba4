//! CPU starvation: one client's heavy sessions hold at most its share of the planning
//! threads and stop at their deadlines, so a victim client's default session meets every
//! deadline it meets alone, and health and session reads answer at once meanwhile.

use super::common;
use super::signed;
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::create_session_to;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{
    CoreConfig, ServeConfig, SessionSettings, UNMEASURED_SESSIONS, parse_clients,
};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

const ATTACKER: &str = "attacker-token-aaaaaaaaa";
const VICTIM: &str = "victim-token-bbbbbbbbbbbb";

async fn open(
    c: &mut DecisionServiceClient<Channel>,
    token: &str,
    settings: SessionSettings,
) -> String {
    let mut create = common::create(PlannerKind::Pomcp);
    create.settings = settings;
    c.create_session(signed(create_session_to(&create), token))
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id
}

/// The victim's frames at 5 Hz: how many were answered with the deadline fallback, and
/// the latencies.
async fn victim_run(c: &mut DecisionServiceClient<Channel>, frames: u32) -> (u32, Vec<f64>) {
    let id = open(c, VICTIM, SessionSettings::default()).await;
    let (mut missed, mut latencies) = (0, Vec::new());
    for k in 0..frames {
        let t0 = Instant::now();
        let d = c
            .decide(signed(
                pb::DecideRequest {
                    session_id: id.clone(),
                    frame: Some(common::frame(f64::from(k) * 0.2)),
                },
                VICTIM,
            ))
            .await
            .expect("the victim is answered")
            .into_inner()
            .decision
            .unwrap();
        latencies.push(t0.elapsed().as_secs_f64() * 1e3);
        missed += u32::from(d.degraded);
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    (missed, latencies)
}

fn p99(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * 0.99).ceil() as usize).clamp(1, v.len()) - 1]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heavy_sessions_of_one_client_do_not_starve_another() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let clients = parse_clients(&format!("attacker:{ATTACKER}\nvictim:{VICTIM}\n")).unwrap();
    let server = common::start_with(ServeConfig {
        clients,
        core: CoreConfig {
            compute_threads: 2,
            frame_rate_hz: 0.0,
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await;
    let mut victim = common::grpc(&server).await;
    let (missed_alone, alone) = victim_run(&mut victim, 10).await;

    // Sessions at the worst settings allowed, each sending frame after frame.
    let attacker = common::grpc(&server).await;
    let heavy = SessionSettings {
        simulations: Some(100_000),
        max_depth: Some(100),
        particles: Some(20_000),
        deadline_ms: Some(1_000.0),
        ..SessionSettings::default()
    };
    // As many as it may open before any frame (UNMEASURED_SESSIONS): the next is refused
    // until one is answered, and once its frames take most of their deadline, every new
    // one is (core.admit_below; docs/API.md "At capacity").
    let mut ids = Vec::new();
    for _ in 0..UNMEASURED_SESSIONS {
        let mut a = attacker.clone();
        ids.push(open(&mut a, ATTACKER, heavy).await);
    }
    let mut create = common::create(PlannerKind::Pomcp);
    create.settings = heavy;
    let e = attacker
        .clone()
        .create_session(signed(create_session_to(&create), ATTACKER))
        .await
        .expect_err("no more unanswered sessions");
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("none has been answered"),
        "{}",
        e.message()
    );
    let mut attack = Vec::new();
    for id in ids {
        let mut a = attacker.clone();
        attack.push(tokio::spawn(async move {
            for k in 0..1000 {
                let r = a
                    .decide(signed(
                        pb::DecideRequest {
                            session_id: id.clone(),
                            frame: Some(common::frame(f64::from(k))),
                        },
                        ATTACKER,
                    ))
                    .await;
                if r.is_err() {
                    break;
                }
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Meanwhile health and the victim's session list answer at once.
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let probes = tokio::spawn(async move {
        let mut worst: f64 = 0.0;
        for _ in 0..20 {
            for url in [format!("{base}/healthz"), format!("{base}/v1/sessions")] {
                let t0 = Instant::now();
                let status = http
                    .get(url)
                    .bearer_auth(VICTIM)
                    .send()
                    .await
                    .unwrap()
                    .status();
                assert_eq!(status, 200);
                worst = worst.max(t0.elapsed().as_secs_f64() * 1e3);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        worst
    });
    let (missed_attacked, attacked) = victim_run(&mut victim, 10).await;
    let worst_probe = probes.await.unwrap();
    for a in &attack {
        a.abort();
    }
    eprintln!(
        "victim p99 alone {:.1} ms, under attack {:.1} ms; missed {missed_alone} / {missed_attacked}; slowest probe {worst_probe:.1} ms",
        p99(alone.clone()),
        p99(attacked.clone()),
    );
    assert!(
        missed_attacked <= missed_alone,
        "the victim missed {missed_attacked} deadlines under attack, {missed_alone} alone"
    );
    // Before the fair pool and the snapshots, reads waited seconds for a search.
    assert!(worst_probe < 1_000.0, "a probe took {worst_probe} ms");
    server.shutdown().await;
}
