//! Traces reach a real OTLP receiver, over gRPC and over HTTP/protobuf: one `frame` span
//! per frame carrying the session id, planner and action, with `perception`, `belief` and
//! `plan` children. `OTEL_TRACES_EXPORTER=console` prints the same spans to stdout. The
//! logs name each session opened and closed, and (at debug) each decision and rejection,
//! with the session id and the trace id the spans carry.

use super::common::{self, FREE_PORTS, Spawned, spawn_binary, spawn_binary_capturing, terminate};
use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};
use opentelemetry_proto::tonic::common::v1::any_value::Value;
use opentelemetry_proto::tonic::trace::v1::Span;
use prost::Message as _;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::{action_from, create_session_to, frame_to};
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, SuiteSeed};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;
use tokio_stream::wrappers::{ReceiverStream, TcpListenerStream};

/// An OTLP trace receiver that keeps every span it is sent.
#[derive(Clone, Default)]
struct Receiver {
    spans: Arc<Mutex<Vec<Span>>>,
}

impl Receiver {
    fn keep(&self, request: ExportTraceServiceRequest) {
        let mut spans = self.spans.lock().unwrap();
        for r in request.resource_spans {
            for s in r.scope_spans {
                spans.extend(s.spans);
            }
        }
    }
}

#[tonic::async_trait]
impl TraceService for Receiver {
    async fn export(
        &self,
        request: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        self.keep(request.into_inner());
        Ok(tonic::Response::new(ExportTraceServiceResponse {
            partial_success: None,
        }))
    }
}

fn attribute(span: &Span, key: &str) -> Option<String> {
    let v = span
        .attributes
        .iter()
        .find(|a| a.key == key)?
        .value
        .as_ref()?;
    Some(match v.value.as_ref()? {
        Value::StringValue(s) => s.clone(),
        Value::IntValue(i) => i.to_string(),
        Value::BoolValue(b) => b.to_string(),
        Value::DoubleValue(d) => d.to_string(),
        _ => return None,
    })
}

/// An OTLP/gRPC receiver on a free port, keeping what it is sent in `receiver`.
async fn otlp_grpc_receiver(receiver: Receiver) -> String {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let otlp = listener.local_addr().unwrap();
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(receiver))
            .serve_with_incoming(TcpListenerStream::new(listener))
            .await
    });
    format!("http://{otlp}")
}

/// An OTLP/HTTP receiver (`POST /v1/traces`, protobuf bodies) on a free port.
async fn otlp_http_receiver(receiver: Receiver) -> String {
    use axum::body::Bytes;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let otlp = listener.local_addr().unwrap();
    let app = axum::Router::new().route(
        "/v1/traces",
        axum::routing::post(move |headers: axum::http::HeaderMap, body: Bytes| {
            let receiver = receiver.clone();
            async move {
                assert_eq!(
                    headers["content-type"], "application/x-protobuf",
                    "OTLP/HTTP protobuf"
                );
                let request = ExportTraceServiceRequest::decode(body).expect("a protobuf body");
                receiver.keep(request);
                (
                    [("content-type", "application/x-protobuf")],
                    ExportTraceServiceResponse {
                        partial_success: None,
                    }
                    .encode_to_vec(),
                )
            }
        }),
    );
    tokio::spawn(async move { axum::serve(listener, app).await });
    format!("http://{otlp}")
}

/// Drives one adversarial scenario of the suite in closed loop through the server at
/// `grpc`, closes its session, stops the server; returns the session id and the actions.
async fn drive_one_scenario(Spawned { child, grpc, .. }: &mut Spawned) -> (String, Vec<String>) {
    let scenario = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60).remove(0);
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let mut c = DecisionServiceClient::connect(format!("http://{grpc}"))
        .await
        .unwrap();
    let id = common::open_with(
        &mut c,
        create_session_to(&ClosedLoop::session_request(&scenario, PlannerKind::Qmdp)),
    )
    .await;
    let (tx, rx) = mpsc::channel(1);
    let mut replies = c.drive(ReceiverStream::new(rx)).await.unwrap().into_inner();
    let mut world = ClosedLoop::new(&scenario, &config);
    let mut actions = Vec::new();
    while world.next_decision() {
        tx.send(pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame_to(&world.frame())),
        })
        .await
        .unwrap();
        let d = replies.message().await.unwrap().unwrap().decision.unwrap();
        let action = action_from(d.action).unwrap();
        actions.push(action.label().to_string());
        world.apply(DecisionRecord::acted(action), &|_| None);
    }
    drop(tx);
    // A frame for a session that is not there: rejected, and logged at debug.
    let missing = c
        .decide(pb::DecideRequest {
            session_id: "no-such-session".into(),
            frame: Some(frame_to(&world.frame())),
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), tonic::Code::NotFound);
    c.close_session(pb::CloseSessionRequest {
        session_id: id.clone(),
    })
    .await
    .unwrap();
    // Shutdown flushes the spans still batched.
    terminate(child);
    assert!(child.wait().unwrap().success());
    (id, actions)
}

/// The spans of one driven scenario: one `frame` per frame with its session, planner and
/// action, each with `perception`, `belief` and `plan` children inside it.
fn check_spans(spans: &[Span], id: &str, actions: &[String]) {
    let frames: Vec<&Span> = spans
        .iter()
        .filter(|s| s.name == "frame" && attribute(s, "session_id").as_deref() == Some(id))
        .collect();
    assert_eq!(frames.len(), actions.len(), "one frame span per frame");
    let mut by_index: HashMap<String, &Span> = HashMap::new();
    for f in &frames {
        assert_eq!(attribute(f, "planner").as_deref(), Some("qmdp"));
        by_index.insert(attribute(f, "frame_index").unwrap(), f);
    }
    for (i, action) in actions.iter().enumerate() {
        let f = by_index[&i.to_string()];
        assert_eq!(
            attribute(f, "action").as_deref(),
            Some(action.as_str()),
            "frame {i}"
        );
    }
    for stage in ["perception", "belief", "plan"] {
        let children: Vec<&Span> = spans.iter().filter(|s| s.name == stage).collect();
        assert_eq!(children.len(), frames.len(), "{stage}");
        for child in children {
            let parent = frames
                .iter()
                .find(|f| f.span_id == child.parent_span_id)
                .unwrap_or_else(|| panic!("{stage} span without a frame parent"));
            assert_eq!(parent.trace_id, child.trace_id);
            assert!(child.start_time_unix_nano >= parent.start_time_unix_nano);
            assert!(child.end_time_unix_nano <= parent.end_time_unix_nano);
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The value of `field=` in a text log line.
fn log_field<'a>(line: &'a str, field: &str) -> Option<&'a str> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{field}=")))
        .map(|v| v.trim_matches('"'))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frame_and_stage_spans_reach_an_otlp_receiver() {
    let receiver = Receiver::default();
    let endpoint = otlp_grpc_receiver(receiver.clone()).await;
    let mut server = spawn_binary(
        &FREE_PORTS,
        &[
            ("OTEL_EXPORTER_OTLP_ENDPOINT", endpoint.as_str()),
            ("OTEL_BSP_SCHEDULE_DELAY", "200"),
            ("OTEL_SERVICE_NAME", "rowguard-test"),
            ("RUST_LOG", "info,rowguard=debug"),
        ],
    );
    let (id, actions) = drive_one_scenario(&mut server).await;
    let spans = receiver.spans.lock().unwrap().clone();
    check_spans(&spans, &id, &actions);

    // The logs: the session opened and closed at info, each decision and the rejection at
    // debug, with the trace ids the exported spans carry.
    let log = server.log.join().unwrap();
    let of = |message: &str| -> Vec<&String> {
        log.iter()
            .filter(|l| {
                l.contains(&format!(": {message} ")) || l.ends_with(&format!(": {message}"))
            })
            .collect()
    };
    let opened = of("session opened");
    assert_eq!(opened.len(), 1, "{log:#?}");
    assert!(opened[0].contains(" INFO "));
    assert_eq!(log_field(opened[0], "session_id"), Some(id.as_str()));
    let traced: std::collections::HashSet<String> =
        spans.iter().map(|s| hex(&s.trace_id)).collect();
    assert!(traced.contains(log_field(opened[0], "trace_id").unwrap()));
    let decisions = of("decision");
    assert_eq!(decisions.len(), actions.len());
    for (line, action) in decisions.iter().zip(&actions) {
        assert!(line.contains(" DEBUG "));
        assert_eq!(log_field(line, "session_id"), Some(id.as_str()));
        assert_eq!(log_field(line, "action"), Some(action.as_str()));
        let trace = log_field(line, "trace_id").unwrap();
        assert!(
            traced.contains(trace),
            "the decision's trace {trace} was exported"
        );
    }
    let rejected = of("frame rejected");
    assert_eq!(rejected.len(), 1, "{log:#?}");
    assert_eq!(
        log_field(rejected[0], "session_id"),
        Some("no-such-session")
    );
    assert_eq!(log_field(rejected[0], "code"), Some("not_found"));
    let closed = of("session closed");
    assert_eq!(closed.len(), 1);
    assert!(closed[0].contains(" INFO "));
    assert_eq!(log_field(closed[0], "session_id"), Some(id.as_str()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spans_reach_an_otlp_http_receiver_as_protobuf() {
    let receiver = Receiver::default();
    let endpoint = otlp_http_receiver(receiver.clone()).await;
    let mut server = spawn_binary(
        &FREE_PORTS,
        &[
            ("OTEL_TRACES_EXPORTER", "otlp"),
            ("OTEL_EXPORTER_OTLP_PROTOCOL", "http/protobuf"),
            ("OTEL_EXPORTER_OTLP_ENDPOINT", endpoint.as_str()),
            ("OTEL_BSP_SCHEDULE_DELAY", "200"),
        ],
    );
    let (id, actions) = drive_one_scenario(&mut server).await;
    let spans = receiver.spans.lock().unwrap().clone();
    check_spans(&spans, &id, &actions);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_exporter_prints_frame_spans_with_their_children() {
    let mut server = spawn_binary_capturing(&FREE_PORTS, &[("OTEL_TRACES_EXPORTER", "console")]);
    let (_, actions) = drive_one_scenario(&mut server).await;
    let out = server.stdout.join().unwrap();
    // The console exporter prints each span as a block of `\tKey : value` lines.
    let spans: Vec<HashMap<&str, &str>> = out
        .split("Span #")
        .skip(1)
        .map(|block| {
            block
                .lines()
                .filter_map(|l| l.strip_prefix('\t')?.split_once(':'))
                .map(|(k, v)| (k.trim(), v.trim()))
                .collect()
        })
        .collect();
    let frames: Vec<&HashMap<&str, &str>> = spans
        .iter()
        .filter(|s| s.get("Name") == Some(&"frame"))
        .collect();
    // The frames decided, and the rejected one.
    assert_eq!(frames.len(), actions.len() + 1, "{out}");
    for stage in ["perception", "belief", "plan"] {
        let children: Vec<_> = spans
            .iter()
            .filter(|s| s.get("Name") == Some(&stage))
            .collect();
        assert_eq!(children.len(), actions.len(), "{stage}");
        for child in children {
            assert!(
                frames
                    .iter()
                    .any(|f| f["SpanId"] == child["ParentSpanId"]
                        && f["TraceId"] == child["TraceId"]),
                "{stage} span without a frame parent: {child:?}"
            );
        }
    }
}
