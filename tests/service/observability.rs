//! What operators see: every metric family docs/API.md lists is in a fresh server's
//! `/metrics` (at zero), the process and build metrics are there, the request counters
//! count what each transport answered with a bounded method label, and every metric the
//! Grafana dashboard and the Prometheus alert rules read exists.

use super::common::{Exposition, frame, grpc, rest, start};
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use std::collections::BTreeSet;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// The metric names (`rowguard_…`, `process_…`) a text mentions.
fn metric_names(text: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for prefix in ["rowguard_", "process_"] {
        let mut rest = text;
        while let Some(at) = rest.find(prefix) {
            let before = rest[..at].chars().next_back();
            let tail = &rest[at..];
            let end = tail
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(tail.len());
            if !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
                names.insert(tail[..end].to_string());
            }
            rest = &tail[end..];
        }
    }
    names
}

#[tokio::test]
async fn every_documented_family_is_present_from_the_start() {
    let server = start(CoreConfig::default()).await;
    let metrics = Exposition::scrape(&rest(&server)).await;
    let names = metrics.names();
    let api = std::fs::read_to_string(format!("{ROOT}/docs/API.md")).unwrap();
    let section = &api[api.find("## Metrics").unwrap()..];
    let section = &section[..section[3..].find("\n## ").unwrap()];
    let documented = metric_names(section);
    assert!(documented.len() >= 15, "{documented:?}");
    for family in &documented {
        // A histogram is documented by its family name; its series are _bucket/_sum/_count.
        assert!(
            names.contains(family) || names.contains(&format!("{family}_count")),
            "{family} is documented but not in a fresh server's /metrics"
        );
    }
    // The events that have not happened yet read zero, not "no data".
    for zero in [
        r#"rowguard_deadline_misses_total{planner="pomcp"}"#,
        r#"rowguard_errors_total{code="internal"}"#,
        r#"rowguard_decisions_total{planner="qmdp",action="GO",degraded="true"}"#,
        r#"rowguard_stage_seconds_count{stage="plan"}"#,
        r#"rowguard_client_frames_total{client="anonymous"}"#,
        r#"rowguard_connections_refused_total{transport="grpc"}"#,
    ] {
        assert_eq!(metrics.value(zero), Some(0.0), "{zero}");
    }
    assert_eq!(
        metrics.value(&format!(
            "rowguard_build_info{{version=\"{}\"}}",
            env!("CARGO_PKG_VERSION")
        )),
        Some(1.0)
    );
    let rss = metrics.value("process_resident_memory_bytes").unwrap();
    assert!(rss > 1e6, "resident memory {rss}");
    assert!(metrics.value("process_open_fds").unwrap() >= 3.0);
    assert!(metrics.value("process_cpu_seconds_total").is_some());
    server.shutdown().await;
}

#[tokio::test]
async fn requests_are_counted_per_method_and_outcome_with_a_bounded_label() {
    let server = start(CoreConfig::default()).await;
    let base = rest(&server);
    let mut c = grpc(&server).await;
    let missing = c
        .decide(pb::DecideRequest {
            session_id: "no-such-session".into(),
            frame: Some(frame(0.0)),
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), tonic::Code::NotFound);
    c.list_planners(pb::ListPlannersRequest {}).await.unwrap();
    // A stream whose status comes in its trailers, at its end.
    let request = pb::DriveRequest {
        session_id: "no-such-session".into(),
        frame: Some(frame(0.0)),
    };
    let mut replies = c
        .drive(tokio_stream::iter(vec![request]))
        .await
        .unwrap()
        .into_inner();
    let ended = replies.message().await.unwrap_err();
    assert_eq!(ended.code(), tonic::Code::NotFound);
    drop(replies);
    let http = reqwest::Client::new();
    for path in [
        "/v1/planners",
        "/v1/sessions/nope",
        "/no/such/route/1",
        "/no/such/route/2",
    ] {
        http.get(format!("{base}{path}")).send().await.unwrap();
    }
    // A request is counted when its response body is done with, just after the client
    // saw its end: wait for the stream's count, briefly.
    let mut metrics = Exposition::scrape(&base).await;
    for _ in 0..100 {
        if metrics
            .text
            .contains(r#"method="rowguard.v1.DecisionService/Drive",code="not_found"} 1"#)
        {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        metrics = Exposition::scrape(&base).await;
    }
    let count = |transport: &str, method: &str, code: &str| {
        metrics.value(&format!(
            "rowguard_requests_total{{transport=\"{transport}\",method=\"{method}\",code=\"{code}\"}}"
        ))
    };
    assert_eq!(
        count("grpc", "rowguard.v1.DecisionService/Decide", "not_found"),
        Some(1.0)
    );
    assert_eq!(
        count("grpc", "rowguard.v1.DecisionService/ListPlanners", "ok"),
        Some(1.0)
    );
    assert_eq!(count("rest", "GET /v1/planners", "2xx"), Some(1.0));
    assert_eq!(
        count("rest", "GET /v1/sessions/{session_id}", "4xx"),
        Some(1.0)
    );
    // Paths the service does not serve share one label, whatever they are.
    assert_eq!(count("rest", "other", "4xx"), Some(2.0));
    assert!(!metrics.text.contains("/no/such/route"));
    assert_eq!(
        metrics.value(
            r#"rowguard_request_seconds_count{transport="grpc",method="rowguard.v1.DecisionService/Decide"}"#
        ),
        Some(1.0)
    );
    server.shutdown().await;
}

#[tokio::test]
async fn the_dashboard_and_the_alerts_read_only_metrics_a_fresh_server_exposes() {
    let server = start(CoreConfig::default()).await;
    let names = Exposition::scrape(&rest(&server)).await.names();
    server.shutdown().await;

    let dashboard: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{ROOT}/deploy/grafana/rowguard.json")).unwrap(),
    )
    .expect("the dashboard is JSON");
    let panels = dashboard["panels"].as_array().expect("panels");
    let mut ids = BTreeSet::new();
    let mut used = BTreeSet::new();
    for p in panels {
        let title = p["title"].as_str().expect("a panel has a title");
        assert!(
            ids.insert(p["id"].as_u64().unwrap()),
            "panel ids are unique"
        );
        let targets = p["targets"].as_array().expect("a panel has targets");
        assert!(!targets.is_empty(), "{title} has no query");
        for t in targets {
            let expr = t["expr"].as_str().expect("each target has a PromQL expr");
            let metrics = metric_names(expr);
            assert!(!metrics.is_empty(), "{title}: {expr} reads no metric");
            used.extend(metrics);
        }
    }
    let wanted = [
        "rowguard_decisions_total",
        "rowguard_stage_seconds_bucket",
        "rowguard_deadline_misses_total",
        "rowguard_sessions",
        "rowguard_errors_total",
    ];
    for w in wanted {
        assert!(used.contains(w), "the dashboard shows {w}");
    }
    let alerts = std::fs::read_to_string(format!("{ROOT}/deploy/prometheus/alerts.yaml")).unwrap();
    let exprs: Vec<&str> = alerts
        .lines()
        .filter_map(|l| l.trim().strip_prefix("expr:"))
        .collect();
    assert!(
        exprs.len() >= 4,
        "the degraded, deadline, error and traffic alerts"
    );
    for e in exprs {
        used.extend(metric_names(e));
    }
    for name in &used {
        assert!(
            names.contains(name),
            "{name} is read by the dashboard or an alert but is not in /metrics"
        );
    }
}
