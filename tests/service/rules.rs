//! The session's rule set decides precedence, over both transports: the same frames give
//! GO under first come, first served and YIELD under right before left; on a priority road
//! the ego on the major road goes while the ego on a stop-controlled arm waits.

use super::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use serde_json::{Value, json};
use std::f64::consts::{FRAC_PI_2, PI};

/// The FSM's recommendations, over REST, for an ego stopped at the south line with a car
/// from the east (on its right) 20 m from its own line at 0 s, coming at 5 m/s; one frame a
/// second. Where the safety check overrode a GO (the car keeps its speed: it is not seen
/// yielding), the planner's recommendation is the one its answer names.
async fn actions_over_rest(base: &str, control: &str) -> Vec<String> {
    let http = reqwest::Client::new();
    let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
    create["context"]["control"] = json!(control);
    let r = http
        .post(format!("{base}/v1/sessions"))
        .json(&create)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{control}");
    let info: Value = r.json().await.unwrap();
    assert_eq!(info["context"]["control"], control);
    let url = format!(
        "{base}/v1/sessions/{}/frames",
        info["session_id"].as_str().unwrap()
    );
    let mut actions = Vec::new();
    for t in 0..4 {
        let t = t as f64;
        let frame = json!({"timestamp_s": t,
            "ego": {"x": 1.75, "y": -10.25, "speed": 0.0, "heading": FRAC_PI_2},
            "objects": {"objects": [{"id": 4, "class": "car", "x": 29.75 - 5.0 * t, "y": 1.75,
                                     "vx": -5.0, "heading": PI}]}});
        let d: Value = common::post_json(&http, &url, &frame).await;
        let planner = if d["safety_override"] == json!(true) {
            assert_eq!(d["safety"]["track_id"], 4, "{d}");
            assert_ne!(d["action"], "GO");
            &d["safety"]["planner_action"]
        } else {
            &d["action"]
        };
        actions.push(planner.as_str().expect("an action").to_string());
    }
    actions
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn right_before_left_yields_to_the_right_whoever_came_first() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    // The ego has arrived; the car from the right has not: first come, first served.
    let fcfs = actions_over_rest(&base, "uncontrolled").await;
    assert!(fcfs.iter().all(|a| a == "GO"), "{fcfs:?}");
    // Right before left: the car from the right goes first, though it comes later.
    let rbl = actions_over_rest(&base, "right_before_left").await;
    assert!(rbl.iter().all(|a| a == "YIELD"), "{rbl:?}");
    // An unknown rule set is refused by name.
    let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
    create["context"]["control"] = json!("roundabout");
    let r = reqwest::Client::new()
        .post(format!("{base}/v1/sessions"))
        .json(&create)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let text = r.text().await.unwrap();
    assert!(text.contains("roundabout"), "{text}");
    server.shutdown().await;
}

/// The FSM's action over gRPC for an ego stopped at its line on `ego_approach` under
/// `control`, with a car stopped at the line of `other` since the same moment.
async fn action_over_grpc(
    server: &rowguard::service::RunningServer,
    control: pb::Control,
    ego_approach: pb::Approach,
    other: (f64, f64, f64),
) -> pb::Action {
    let mut c = common::grpc(server).await;
    let mut request = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Fsm));
    let context = request.context.as_mut().unwrap();
    context.control = control as i32;
    context.ego_approach = ego_approach as i32;
    let id = common::open_with(&mut c, request).await;
    // Stopped bodies, fronts 0.5 m short of their lines (7.5 m out; cars 4.5 m long).
    let ego = match ego_approach {
        pb::Approach::South => (1.75, -10.25, FRAC_PI_2),
        _ => (10.25, 1.75, PI),
    };
    let mut action = pb::Action::Unspecified;
    for t in 0..3 {
        let mut f = common::frame(t as f64);
        f.ego = Some(pb::EgoState {
            x: ego.0,
            y: ego.1,
            speed: 0.0,
            heading: ego.2,
        });
        let o = &mut f.objects.as_mut().unwrap().objects[0];
        (o.x, o.y, o.heading, o.vx, o.vy) = (other.0, other.1, other.2, 0.0, 0.0);
        let d = common::decide(&mut c, &id, f).await.unwrap();
        action = pb::Action::try_from(d.action).unwrap();
    }
    action
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_priority_road_goes_before_the_stop_controlled_arms() {
    let server = common::start(CoreConfig::default()).await;
    let east_at_line = (10.25, 1.75, PI);
    let south_at_line = (1.75, -10.25, FRAC_PI_2);
    let cases = [
        // Both stopped together, the car on the ego's right: at an all-way stop it goes.
        (
            "all-way stop",
            pb::Control::AllWayStop,
            pb::Approach::South,
            east_at_line,
            pb::Action::Yield,
        ),
        // The ego on the priority road goes first.
        (
            "ego on the priority road",
            pb::Control::PriorityNorthSouth,
            pb::Approach::South,
            east_at_line,
            pb::Action::Go,
        ),
        // The ego on the stop-controlled arm waits for the priority road.
        (
            "ego on a minor arm",
            pb::Control::PriorityEastWest,
            pb::Approach::South,
            east_at_line,
            pb::Action::Yield,
        ),
        (
            "ego from the east, minor",
            pb::Control::PriorityNorthSouth,
            pb::Approach::East,
            south_at_line,
            pb::Action::Yield,
        ),
        (
            "ego from the east, major",
            pb::Control::PriorityEastWest,
            pb::Approach::East,
            south_at_line,
            pb::Action::Go,
        ),
    ];
    for (name, control, ego, other, want) in cases {
        let got = action_over_grpc(&server, control, ego, other).await;
        assert_eq!(got, want, "{name}");
    }
    server.shutdown().await;
}
