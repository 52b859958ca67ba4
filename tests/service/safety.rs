//! The safety check through both transports: scenarios whose planners the check overrides,
//! streamed over gRPC and posted over REST, answer exactly as the in-process suite does,
//! overrides and their reasons included; and no answer is GO while a vehicle in the frame
//! that cannot stop is in a conflict area of the ego's path when the ego would be.

use super::common;
use rowguard::eval::suite::{self, Column, PerceptionPath, SuiteConfig};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::intersection::ConflictTable;
use rowguard::pipeline::PlannerKind;
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::safety::EgoCorridor;
use rowguard::sensors::Frame;
use rowguard::service::grpc::{create_session_to, decision_from, frame_to};
use rowguard::service::proto as pb;
use rowguard::service::{CoreConfig, DecisionOut};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};

/// Whether a vehicle of `frame` that cannot stop (4 m/s²) before a conflict area of
/// `corridor`, or is in it, will be there at its speed while the ego, stopped at its
/// line, would be on GO (2 m/s² after a 0.5 s reaction).
fn reachable(frame: &Frame, corridor: &EgoCorridor) -> bool {
    let Some(list) = &frame.objects else {
        return false;
    };
    if frame.ego.speed > 0.3 {
        return false;
    }
    let (ego_s, _, _) = corridor.path.project((frame.ego.x, frame.ego.y));
    let front_e = ego_s + 2.25;
    if !(-1.0..=0.0).contains(&front_e) {
        return false;
    }
    list.objects
        .iter()
        .filter(|o| o.class.is_vehicle())
        .any(|o| {
            let speed = o.speed();
            corridor.others.iter().any(|path| {
                let (s, offset, t) = path.project((o.x, o.y));
                if offset > 1.0 || (o.vx * t.0 + o.vy * t.1) < 0.9 * speed {
                    return false;
                }
                let (front, rear) = (s + o.size().0 / 2.0, s - o.size().0 / 2.0);
                corridor
                    .areas
                    .iter()
                    .filter(|a| a.approach == path.from && a.route == path.route)
                    .any(|a| {
                        let inside = front >= a.other.0 && rear <= a.other.1;
                        let d = (a.other.0 - front).max(0.0);
                        let cannot_stop = inside || (speed * speed / 8.0 >= d && rear <= a.other.1);
                        let (enters, leaves) = if speed > 0.5 {
                            (d / speed, (a.other.1 - rear) / speed)
                        } else {
                            (if inside { 0.0 } else { f64::INFINITY }, f64::INFINITY)
                        };
                        let ego_in = (a.ego.0 - front_e).max(0.0).sqrt();
                        let ego_out = 0.5 + (a.ego.1 + 4.5 - front_e).sqrt();
                        cannot_stop && enters < ego_out && leaves > ego_in
                    })
            })
        })
}

/// What is compared of an answer: the action, whether the check overrode it, and why.
type Answer = (RowAction, bool, Option<String>);

fn answer(d: &DecisionOut) -> Answer {
    let why = d.safety_override.then(|| d.reason.clone());
    (d.action, d.safety_override, why)
}

/// One scenario through a transport: `decide` answers a frame.
async fn drive<F, Fut>(scenario: &Scenario, config: &SuiteConfig, mut decide: F) -> Vec<Answer>
where
    F: FnMut(Frame) -> Fut,
    Fut: std::future::Future<Output = DecisionOut>,
{
    let layout = scenario.layout(&config.sim.layout);
    let corridor = EgoCorridor::new(
        &ConflictTable::new(&layout),
        scenario.ego_approach,
        scenario.ego_route,
        1.8,
        0.3,
    );
    let mut world = ClosedLoop::new(scenario, config);
    let mut answers = Vec::new();
    while world.next_decision() {
        let frame = world.frame();
        let d = decide(frame.clone()).await;
        assert!(
            !(d.action == RowAction::Go && reachable(&frame, &corridor)),
            "GO at {} s of scenario {} while a vehicle can reach the ego's path: {frame:?}",
            frame.timestamp_s,
            scenario.index
        );
        if let Some(s) = &d.safety {
            assert!(
                d.safety_override && d.reason.contains("vetoed"),
                "{}",
                d.reason
            );
            assert_ne!(d.action, RowAction::Go);
            if let Some(id) = s.track_id {
                assert!(d.reason.contains(&id.to_string()), "{}", d.reason);
            }
        }
        answers.push(answer(&d));
        world.apply(DecisionRecord::acted(d.action), &|_| None);
    }
    answers
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overrides_are_the_suites_through_both_transports() {
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let chosen: Vec<Scenario> = [3usize, 7, 19, 26, 35]
        .iter()
        .map(|&i| all[i].clone())
        .collect();
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let planners = [
        Column::Planner(PlannerKind::Fsm),
        Column::Planner(PlannerKind::Qmdp),
    ];
    let run = suite::run_suite("paper60", chosen.clone(), &planners, &config, 2, &|| {}).unwrap();
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let mut overrides = 0;
    for record in &run.records {
        let scenario = chosen.iter().find(|s| s.index == record.scenario).unwrap();
        let kind = record.planner.planner().unwrap();
        let mut request = ClosedLoop::session_request(scenario, kind);
        request.settings.deadline_ms = Some(1_000.0);
        // In-process: the suite's record.
        let expected: Vec<(RowAction, bool)> = record
            .steps
            .iter()
            .map(|s| (s.chosen_action, s.safety_override.is_some()))
            .collect();
        overrides += expected.iter().filter(|(_, o)| *o).count();
        // gRPC.
        let mut c = common::grpc(&server).await;
        let id = common::open_with(&mut c, create_session_to(&request)).await;
        let grpc = drive(scenario, &config, |frame| {
            let mut c = c.clone();
            let id = id.clone();
            async move {
                let d = c
                    .decide(pb::DecideRequest {
                        session_id: id,
                        frame: Some(frame_to(&frame)),
                    })
                    .await
                    .unwrap()
                    .into_inner()
                    .decision
                    .unwrap();
                decision_from(&d).unwrap()
            }
        })
        .await;
        // REST.
        let info: serde_json::Value =
            common::post_json(&http, format!("{base}/v1/sessions"), &request).await;
        let rid = info["session_id"].as_str().unwrap().to_string();
        let rest = drive(scenario, &config, |frame| {
            let http = http.clone();
            let url = format!("{base}/v1/sessions/{rid}/frames");
            async move { common::post_json(&http, url, &frame).await }
        })
        .await;
        let got = |a: &[Answer]| a.iter().map(|(x, o, _)| (*x, *o)).collect::<Vec<_>>();
        assert_eq!(got(&grpc), expected, "gRPC, scenario {}", record.scenario);
        assert_eq!(got(&rest), expected, "REST, scenario {}", record.scenario);
        assert_eq!(grpc, rest, "the same reasons, scenario {}", record.scenario);
        for ((_, _, why), step) in grpc.iter().zip(&record.steps) {
            if let (Some(why), Some(want)) = (why, &step.safety_override) {
                assert!(why.ends_with(want.as_str()), "{why} / {want}");
            }
        }
    }
    assert!(overrides > 0, "the check overrode some decision");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sessions_safety_settings_are_checked_at_the_edge() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let mut request = ClosedLoop::session_request(&all[0], PlannerKind::Fsm);
    // Margins of its own, in range: accepted and reported back.
    request.settings.safety = Some(rowguard::safety::SafetySettings {
        exit_margin_s: Some(2.0),
        ..Default::default()
    });
    let ok = http
        .post(format!("{base}/v1/sessions"))
        .json(&request)
        .send()
        .await
        .unwrap();
    assert_eq!(ok.status(), 201);
    let info: serde_json::Value = ok.json().await.unwrap();
    assert_eq!(info["settings"]["safety"]["exit_margin_s"], 2.0, "{info}");
    // Out of range, or not a number: refused, naming the field, over both transports.
    for bad in [-1.0, 1e9, f64::NAN] {
        let mut r = request.clone();
        r.settings.safety = Some(rowguard::safety::SafetySettings {
            exit_margin_s: Some(bad),
            ..Default::default()
        });
        let mut c = common::grpc(&server).await;
        let status = c.create_session(create_session_to(&r)).await.unwrap_err();
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(
            status.message().contains("settings.safety.exit_margin_s"),
            "{}",
            status.message()
        );
        if bad.is_finite() {
            let resp = http
                .post(format!("{base}/v1/sessions"))
                .json(&r)
                .send()
                .await
                .unwrap();
            assert_eq!(resp.status(), 400);
            let body = resp.text().await.unwrap();
            assert!(body.contains("settings.safety.exit_margin_s"), "{body}");
        }
    }
    server.shutdown().await;
}
