//! A scenario streamed through gRPC, and the same scenario posted through REST, give
//! exactly the decisions the in-process suite gives for the same seed.

use super::common;
use rowguard::eval::suite::{self, Column, PerceptionPath, SuiteConfig};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::pipeline::PlannerKind;
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::service::grpc::{action_from, create_session_to, frame_to};
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, DecisionOut};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// What is compared: the action, the confidence and the action values, bit for bit.
type Step = (RowAction, u64, Vec<Option<u64>>);

/// The planner of a suite record (these runs have no oracle column).
fn planner_of(record: &suite::ScenarioRecord) -> PlannerKind {
    record.planner.planner().expect("a planner column")
}

fn request(scenario: &Scenario, planner: PlannerKind) -> rowguard::service::CreateSession {
    let mut r = ClosedLoop::session_request(scenario, planner);
    // A generous deadline: a loaded CI machine must not turn a decision into a fallback.
    r.settings.deadline_ms = Some(1_000.0);
    r
}

async fn over_grpc(
    server: &rowguard::service::RunningServer,
    scenario: &Scenario,
    planner: PlannerKind,
    config: &SuiteConfig,
) -> Vec<Step> {
    let mut c = common::grpc(server).await;
    let id = common::open_with(&mut c, create_session_to(&request(scenario, planner))).await;
    let (tx, rx) = mpsc::channel(1);
    let mut replies = c.drive(ReceiverStream::new(rx)).await.unwrap().into_inner();
    let mut world = ClosedLoop::new(scenario, config);
    let mut steps = Vec::new();
    while world.next_decision() {
        let frame = world.frame();
        tx.send(pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame_to(&frame)),
        })
        .await
        .unwrap();
        let d = replies.message().await.unwrap().unwrap().decision.unwrap();
        assert!(
            !d.degraded || d.reason.contains("perception"),
            "{}",
            d.reason
        );
        let action = action_from(d.action).unwrap();
        steps.push((
            action,
            d.confidence.to_bits(),
            if d.action_values.is_empty() {
                vec![None; 3]
            } else {
                d.action_values
                    .iter()
                    .map(|v| v.value.map(f64::to_bits))
                    .collect()
            },
        ));
        world.apply(DecisionRecord::acted(action), &|_| None);
    }
    drop(tx);
    assert!(
        replies.message().await.unwrap().is_none(),
        "the stream ends cleanly"
    );
    steps
}

async fn over_rest(
    server: &rowguard::service::RunningServer,
    scenario: &Scenario,
    planner: PlannerKind,
    config: &SuiteConfig,
) -> Vec<Step> {
    let base = common::rest(server);
    let http = reqwest::Client::new();
    let info: serde_json::Value = common::post_json(
        &http,
        format!("{base}/v1/sessions"),
        &request(scenario, planner),
    )
    .await;
    let id = info["session_id"].as_str().unwrap().to_string();
    let mut world = ClosedLoop::new(scenario, config);
    let mut steps = Vec::new();
    while world.next_decision() {
        let frame = world.frame();
        let d: DecisionOut =
            common::post_json(&http, format!("{base}/v1/sessions/{id}/frames"), &frame).await;
        steps.push((
            d.action,
            d.confidence.to_bits(),
            if d.action_values.is_empty() {
                vec![None; 3]
            } else {
                d.action_values
                    .iter()
                    .map(|v| v.value.map(f64::to_bits))
                    .collect()
            },
        ));
        world.apply(DecisionRecord::acted(d.action), &|_| None);
    }
    steps
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_decides_as_the_suite_does() {
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    // Adversarial ones (first) and normal ones, both controls.
    let chosen: Vec<Scenario> = [0usize, 1, 2, 25, 40, 59]
        .iter()
        .map(|&i| all[i].clone())
        .collect();
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let run = suite::run_suite(
        "paper60",
        chosen.clone(),
        &Column::PLANNERS,
        &config,
        2,
        &|| {},
    )
    .unwrap();
    let server = common::start(CoreConfig::default()).await;
    let mut compared = 0;
    for record in &run.records {
        let scenario = chosen.iter().find(|s| s.index == record.scenario).unwrap();
        let expected = expected_steps(record);
        assert!(!expected.is_empty());
        let grpc = over_grpc(&server, scenario, planner_of(record), &config).await;
        assert_eq!(
            grpc, expected,
            "gRPC, scenario {} {:?}",
            record.scenario, record.planner
        );
        let rest = over_rest(&server, scenario, planner_of(record), &config).await;
        assert_eq!(
            rest, expected,
            "REST, scenario {} {:?}",
            record.scenario, record.planner
        );
        compared += expected.len();
    }
    assert!(compared > 100, "{compared} decisions compared");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_and_lidar_frames_are_decided_as_the_suite_does() {
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let chosen: Vec<Scenario> = [3usize, 20, 45].iter().map(|&i| all[i].clone()).collect();
    let config = SuiteConfig {
        perception_path: PerceptionPath::Sensors,
        ..SuiteConfig::default()
    };
    let planners = [PlannerKind::Qmdp.into(), PlannerKind::Despot.into()];
    let run = suite::run_suite("paper60", chosen.clone(), &planners, &config, 2, &|| {}).unwrap();
    let server = common::start(CoreConfig::default()).await;
    let mut compared = 0;
    for record in &run.records {
        let scenario = chosen.iter().find(|s| s.index == record.scenario).unwrap();
        let expected = expected_steps(record);
        // The frames really carry sensors, not an object list.
        let mut world = ClosedLoop::new(scenario, &config);
        assert!(world.next_decision());
        let frame = world.frame();
        assert!(frame.objects.is_none() && !frame.lidar.is_empty() && !frame.cameras.is_empty());
        let grpc = over_grpc(&server, scenario, planner_of(record), &config).await;
        assert_eq!(
            grpc, expected,
            "gRPC, scenario {} {:?}",
            record.scenario, record.planner
        );
        let rest = over_rest(&server, scenario, planner_of(record), &config).await;
        assert_eq!(
            rest, expected,
            "REST, scenario {} {:?}",
            record.scenario, record.planner
        );
        compared += expected.len();
    }
    assert!(compared > 30, "{compared} decisions compared");
    server.shutdown().await;
}

/// The steps a suite record chose, as the service's decisions are compared.
fn expected_steps(record: &suite::ScenarioRecord) -> Vec<Step> {
    record
        .steps
        .iter()
        .map(|s| {
            (
                s.chosen_action,
                s.confidence.to_bits(),
                s.action_values
                    .iter()
                    .map(|v| v.map(f64::to_bits))
                    .collect(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn varied_junctions_are_decided_as_the_suite_does() {
    use rowguard::sim::varied::varied_suite;
    // One scenario of each family: a 3-arm and a 4-arm junction, each under right- and
    // left-hand traffic, at their own frame rates; the junction travels in CreateSession.
    let all = varied_suite(&GeneratorConfig::default(), SuiteSeed::Number(2026), 60);
    let mut chosen: Vec<Scenario> = Vec::new();
    for f in ["3-arm", "3-arm, left-hand", "4-arm", "4-arm, left-hand"] {
        chosen.push(
            all.iter()
                .find(|s| s.family() == f)
                .expect("every family")
                .clone(),
        );
    }
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let planners = [PlannerKind::Fsm.into(), PlannerKind::Qmdp.into()];
    let run = suite::run_suite("2026", chosen.clone(), &planners, &config, 2, &|| {}).unwrap();
    let server = common::start(CoreConfig::default()).await;
    for record in &run.records {
        let scenario = chosen.iter().find(|s| s.index == record.scenario).unwrap();
        let expected = expected_steps(record);
        assert!(!expected.is_empty());
        let grpc = over_grpc(&server, scenario, planner_of(record), &config).await;
        assert_eq!(grpc, expected, "gRPC, {}", scenario.family());
        let rest = over_rest(&server, scenario, planner_of(record), &config).await;
        assert_eq!(rest, expected, "REST, {}", scenario.family());
    }
    server.shutdown().await;
}

/// `rowguard decide`, the in-process run of a recording's frames without a server, answers
/// what a server answers over REST for the same frames, bit for bit (timings aside), and a
/// line it cannot read is refused by its number.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rowguard_decide_answers_as_the_server_does() {
    let scenario = &scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 2)[1];
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let mut req = request(scenario, PlannerKind::Qmdp);
    req.settings.backlog = rowguard::service::Backlog::Queue;
    let frames = ClosedLoop::oracle_frames(scenario, &config);
    let dir = std::env::temp_dir().join(format!("rowguard-decide-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lines: Vec<String> = std::iter::once(serde_json::to_string(&req).unwrap())
        .chain(frames.iter().map(|f| serde_json::to_string(f).unwrap()))
        .collect();
    let input = dir.join("frames.jsonl");
    std::fs::write(&input, lines.join("\n")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["decide", &input.to_string_lossy()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let without_timings = |mut v: serde_json::Value| {
        v.as_object_mut().unwrap().remove("timings");
        v
    };
    let in_process: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| without_timings(serde_json::from_str(l).unwrap()))
        .collect();
    assert_eq!(in_process.len(), frames.len());

    let server = common::start(CoreConfig::default()).await;
    let (http, base) = (reqwest::Client::new(), common::rest(&server));
    let id = common::open_rest_as(&http, &base, None, &req).await;
    let mut served = Vec::new();
    for f in &frames {
        let url = format!("{base}/v1/sessions/{id}/frames");
        served.push(without_timings(common::post_json(&http, url, f).await));
    }
    server.shutdown().await;
    assert_eq!(in_process, served);
    assert!(
        in_process
            .iter()
            .any(|d| d["action"] != in_process[0]["action"])
    );

    // A frame that is not one: exit 2, naming its line.
    std::fs::write(
        &input,
        format!("{}\n{}\n{{\"timestamp_s\": 1", lines[0], lines[1]),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["decide", &input.to_string_lossy()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("line 3: not a frame"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
