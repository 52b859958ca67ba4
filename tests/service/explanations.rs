//! Decisions explain themselves over both transports: the reason names the road user by
//! the caller's track id, the rule and the time gap, and the intents carry the track ids;
//! the OpenAPI document describes the explanation.

use super::common;
use rowguard::intersection::Control;
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use serde_json::{Value, json};
use std::f64::consts::{FRAC_PI_2, PI};

/// A track id no part of the service makes up (the caller's, passed through).
const CALLERS_ID: u64 = 4_000_000_017;

/// The FSM under right before left, ego stopped at the south line, a car stopped at the
/// east line (on its right).
fn right_before_left() -> rowguard::service::CreateSession {
    let mut create = common::create(PlannerKind::Fsm);
    create.context.control = Control::RightBeforeLeft;
    create
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_reason_names_the_callers_track_the_rule_and_the_gap_over_both_transports() {
    let server = common::start(CoreConfig::default()).await;
    // REST.
    let http = reqwest::Client::new();
    let base = common::rest(&server);
    let id = common::open_rest_as(&http, &base, None, &right_before_left()).await;
    let url = format!("{base}/v1/sessions/{id}/frames");
    let mut d = Value::Null;
    for t in 0..3 {
        let frame = json!({"timestamp_s": t as f64,
            "ego": {"x": 1.75, "y": -10.25, "speed": 0.0, "heading": FRAC_PI_2},
            "objects": {"objects": [{"id": CALLERS_ID, "class": "car", "x": 10.25, "y": 1.75,
                                     "heading": PI}]}});
        d = common::post_json(&http, &url, &frame).await;
    }
    assert_eq!(d["action"], "YIELD", "{d}");
    let e = &d["explanation"];
    assert_eq!(e["rule"], "precedence_to_the_right", "{d}");
    assert_eq!(e["track_id"], CALLERS_ID, "{d}");
    assert_eq!(e["approach"], "east", "{d}");
    assert!(e["time_gap_s"].as_f64().is_some_and(f64::is_finite), "{d}");
    let reason = d["reason"].as_str().unwrap();
    assert!(
        reason.contains(&format!(
            "vehicle {CALLERS_ID} from the east is on the right"
        )),
        "{reason}"
    );
    assert!(reason.contains("time gap"), "{reason}");
    let intents = d["intents"].as_array().unwrap();
    assert!(
        intents
            .iter()
            .any(|i| i["approach"] == "east" && i["track_id"] == CALLERS_ID),
        "{d}"
    );
    // The session's belief summary keys its road users the same way.
    let info = common::get_json(&http, format!("{base}/v1/sessions/{id}")).await;
    let users = info["belief"]["road_users"].as_array().unwrap();
    assert!(users.iter().any(|u| u["track_id"] == CALLERS_ID), "{info}");

    // gRPC, with a pedestrian on the ego's crosswalk besides: the pedestrian decides.
    let mut c = common::grpc(&server).await;
    let request = rowguard::service::grpc::create_session_to(&right_before_left());
    let sid = common::open_with(&mut c, request).await;
    let mut decision = None;
    for t in 0..3 {
        let mut f = common::frame(t as f64);
        f.ego = Some(pb::EgoState {
            x: 1.75,
            y: -10.25,
            speed: 0.0,
            heading: FRAC_PI_2,
        });
        let objects = &mut f.objects.as_mut().unwrap().objects;
        let o = &mut objects[0];
        (o.id, o.x, o.y, o.heading, o.vx, o.vy) = (CALLERS_ID, 10.25, 1.75, PI, 0.0, 0.0);
        let mut walker = o.clone();
        (walker.id, walker.x, walker.y, walker.heading, walker.vx) = (55, 0.0, -5.0, 0.0, 1.2);
        walker.object_class = pb::ObjectClass::Pedestrian as i32;
        objects.push(walker);
        decision = Some(common::decide(&mut c, &sid, f).await.unwrap());
    }
    let d = decision.unwrap();
    assert_eq!(d.action, pb::Action::Stop as i32, "{d:?}");
    let e = d.explanation.as_ref().expect("an explanation");
    assert_eq!(
        e.rule,
        pb::DecisionRule::PedestrianOnCrosswalk as i32,
        "{d:?}"
    );
    assert_eq!(e.track_id, Some(55));
    assert_eq!(e.approach, pb::Approach::South as i32);
    assert!(
        d.reason.contains("pedestrian 55 is on the south crosswalk"),
        "{}",
        d.reason
    );
    assert!(
        d.intents
            .iter()
            .any(|i| i.approach == pb::Approach::East as i32 && i.track_id == Some(CALLERS_ID)),
        "{d:?}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_describes_the_explanation() {
    let server = common::start(CoreConfig::default()).await;
    let http = reqwest::Client::new();
    let doc = common::get_json(&http, format!("{}/openapi.json", common::rest(&server))).await;
    let schemas = &doc["components"]["schemas"];
    let rules = schemas["DecisionRule"]["enum"]
        .as_array()
        .expect("the rules");
    for rule in [
        "precedence_to_the_right",
        "earlier_arrival",
        "pedestrian_on_crosswalk",
        "occlusion",
        "stop_sign",
    ] {
        assert!(rules.iter().any(|r| r == rule), "{rule}: {rules:?}");
    }
    let props = &schemas["Explanation"]["properties"];
    for field in ["rule", "track_id", "approach", "time_gap_s", "text"] {
        assert!(props.get(field).is_some(), "{field}: {props}");
    }
    assert!(
        schemas["RoadUserIntent"]["properties"]
            .get("track_id")
            .is_some()
    );
    server.shutdown().await;
}
