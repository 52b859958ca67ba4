//! Traces reach a real OTLP/gRPC receiver: one `frame` span per frame carrying the session
//! id, planner and action, with `perception`, `belief` and `plan` children.

use super::common::{FREE_PORTS, Spawned, spawn_binary, terminate};
use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};
use opentelemetry_proto::tonic::common::v1::any_value::Value;
use opentelemetry_proto::tonic::trace::v1::Span;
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

#[tonic::async_trait]
impl TraceService for Receiver {
    async fn export(
        &self,
        request: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        let mut spans = self.spans.lock().unwrap();
        for r in request.into_inner().resource_spans {
            for s in r.scope_spans {
                spans.extend(s.spans);
            }
        }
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frame_and_stage_spans_reach_an_otlp_receiver() {
    let receiver = Receiver::default();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let otlp = listener.local_addr().unwrap();
    let service = receiver.clone();
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(service))
            .serve_with_incoming(TcpListenerStream::new(listener))
            .await
    });

    let endpoint = format!("http://{otlp}");
    let Spawned {
        mut child, grpc, ..
    } = spawn_binary(
        &FREE_PORTS,
        &[
            ("OTEL_EXPORTER_OTLP_ENDPOINT", endpoint.as_str()),
            ("OTEL_BSP_SCHEDULE_DELAY", "200"),
            ("OTEL_SERVICE_NAME", "rowguard-test"),
        ],
    );

    // Stream one adversarial scenario of the suite in closed loop.
    let scenario = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60).remove(0);
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let mut c = DecisionServiceClient::connect(format!("http://{grpc}"))
        .await
        .unwrap();
    let id = c
        .create_session(create_session_to(&ClosedLoop::session_request(
            &scenario,
            PlannerKind::Qmdp,
        )))
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id;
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
    // Shutdown flushes the spans still batched.
    terminate(&child);
    let exit = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    assert!(exit.success());

    let spans = receiver.spans.lock().unwrap().clone();
    let frames: Vec<&Span> = spans.iter().filter(|s| s.name == "frame").collect();
    assert_eq!(frames.len(), actions.len(), "one frame span per frame");
    let mut by_index: HashMap<String, &Span> = HashMap::new();
    for f in &frames {
        assert_eq!(attribute(f, "session_id").as_deref(), Some(id.as_str()));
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
