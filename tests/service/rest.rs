//! The REST facade: lifecycle, OpenAPI, health and the metrics exposition.

use super::common;
use rowguard::pipeline::PlannerKind;
use rowguard::service::{ClosedSession, CoreConfig, DecisionOut, SessionInfo};
use serde_json::{Value, json};

fn frame(t: f64) -> Value {
    json!({
        "timestamp_s": t,
        "ego": {"x": 1.75, "y": -30.0 + 2.0 * t, "speed": 4.0},
        "objects": {"objects": [
            {"id": 7, "class": "vehicle", "x": 25.0 - 2.0 * t, "y": 1.75, "vx": -4.0, "vy": 0.0,
             "turn_signal": "off"}
        ], "road_surface": "dry"}
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_lives_over_rest() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let planners: Value = http
        .get(format!("{base}/v1/planners"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(planners.as_array().unwrap().len(), 4);

    let r = http
        .post(format!("{base}/v1/sessions"))
        .json(&common::create(PlannerKind::Despot))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let info: SessionInfo = r.json().await.unwrap();
    assert_eq!(info.settings.scenarios, Some(32), "defaults are filled in");
    let id = info.session_id;
    for t in 0..4 {
        let r = http
            .post(format!("{base}/v1/sessions/{id}/frames"))
            .json(&frame(t as f64))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let d: DecisionOut = r.json().await.unwrap();
        assert_eq!(d.frame_index, t);
        assert!(d.timings.total_ms >= d.timings.plan_ms);
        assert!(d.simulations > 0);
    }
    let info: SessionInfo = http
        .get(format!("{base}/v1/sessions/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(info.frames, 4);
    assert!(info.belief.is_some());
    let listed: Vec<SessionInfo> = http
        .get(format!("{base}/v1/sessions"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(listed.len(), 1);
    let closed: ClosedSession = http
        .delete(format!("{base}/v1/sessions/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(closed.frames, 4);
    let r = http
        .get(format!("{base}/v1/sessions/{id}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_documents_every_route_and_health_answers() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let doc: Value = reqwest::get(format!("{base}/openapi.json"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let paths = doc["paths"].as_object().unwrap();
    for p in [
        "/v1/planners",
        "/v1/sessions",
        "/v1/sessions/{session_id}",
        "/v1/sessions/{session_id}/frames",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(paths.contains_key(p), "{p} missing from {:?}", paths.keys());
    }
    for schema in [
        "Frame",
        "DecisionOut",
        "CreateSession",
        "ErrorBody",
        "JunctionSpec",
        "ArmSpec",
        "MapFrame",
    ] {
        assert!(doc["components"]["schemas"][schema].is_object(), "{schema}");
    }
    assert_eq!(
        reqwest::get(format!("{base}/healthz"))
            .await
            .unwrap()
            .status(),
        200
    );
    assert_eq!(
        reqwest::get(format!("{base}/readyz"))
            .await
            .unwrap()
            .status(),
        200
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_count_decisions_stages_sessions_and_errors() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let info: SessionInfo = common::post_json(
        &http,
        format!("{base}/v1/sessions"),
        &common::create(PlannerKind::Fsm),
    )
    .await;
    for t in 0..5 {
        let r = http
            .post(format!("{}/v1/sessions/{}/frames", base, info.session_id))
            .json(&frame(t as f64))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let r = http
        .post(format!("{base}/v1/sessions/nope/frames"))
        .json(&frame(0.0))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    let metrics = common::Exposition::scrape(&base).await;
    let text = &metrics.text;
    assert_eq!(
        metrics.sum("rowguard_decisions_total", &["planner=\"fsm\""]),
        Some(5.0),
        "{text}"
    );
    for stage in ["validate", "perception", "belief", "plan", "total"] {
        let count = metrics.sum(
            "rowguard_stage_seconds_count",
            &[&format!("stage=\"{stage}\"")],
        );
        assert_eq!(count, Some(5.0), "{stage}");
    }
    assert_eq!(metrics.sum("rowguard_sessions", &[]), Some(1.0), "{text}");
    assert_eq!(
        metrics.sum("rowguard_errors_total", &["code=\"not_found\""]),
        Some(1.0)
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missed_deadline_gives_a_flagged_conservative_fallback() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let mut create = serde_json::to_value(common::create(PlannerKind::Pomcp)).unwrap();
    create["settings"] = json!({"simulations": 100000, "max_depth": 30, "deadline_ms": 1.0});
    let info: SessionInfo = common::post_json(&http, format!("{base}/v1/sessions"), &create).await;
    for t in 0..3 {
        let d: DecisionOut = common::post_json(
            &http,
            format!("{}/v1/sessions/{}/frames", base, info.session_id),
            &frame(t as f64),
        )
        .await;
        assert_eq!(
            d.frame_index, t,
            "frames keep their order through fallbacks"
        );
        assert!(d.degraded, "{}", d.reason);
        assert!(d.reason.contains("deadline"), "{}", d.reason);
        assert_ne!(d.action, rowguard::pomdp::right_of_way::RowAction::Go);
        assert_eq!(d.confidence, 0.0);
    }
    let metrics = common::Exposition::scrape(&base).await;
    let text = &metrics.text;
    assert_eq!(
        metrics.sum("rowguard_deadline_misses_total", &["planner=\"pomcp\""]),
        Some(3.0),
        "{text}"
    );
    assert_eq!(
        metrics.sum("rowguard_decisions_total", &["degraded=\"true\""]),
        Some(3.0)
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn seeds_are_strings_in_json_and_read_from_either() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let mut request = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
    // The recorded seed of paper60's scenario 0: above 2^53, so a JavaScript number
    // would round it.
    let big = "10834399201619998531";
    assert_eq!(
        request["settings"]["seed"],
        json!("0"),
        "written as a string"
    );
    for seed in [json!(big), json!(10834399201619998531u64)] {
        request["settings"]["seed"] = seed;
        let info: Value = common::post_json(&http, format!("{base}/v1/sessions"), &request).await;
        assert_eq!(info["settings"]["seed"], json!(big), "{info}");
    }
    for bad in [
        json!("-1"),
        json!("1e3"),
        json!(""),
        json!(-1),
        json!(1.5),
        json!("18446744073709551616"),
    ] {
        request["settings"]["seed"] = bad.clone();
        let answer = http
            .post(format!("{base}/v1/sessions"))
            .json(&request)
            .send()
            .await
            .unwrap();
        assert_eq!(answer.status(), 400, "{bad}");
        let body: Value = answer.json().await.unwrap();
        assert!(
            body["error"]["message"]
                .as_str()
                .unwrap()
                .contains("settings.seed"),
            "{body}"
        );
    }
    let openapi = common::get_json(&http, format!("{base}/openapi.json")).await;
    let seed = &openapi["components"]["schemas"]["SessionSettings"]["properties"]["seed"];
    assert_eq!(seed["type"], "string", "{seed}");
    let planners = common::get_json(&http, format!("{base}/v1/planners")).await;
    assert_eq!(planners[0]["defaults"]["seed"], json!("0"));
    server.shutdown().await;
}
