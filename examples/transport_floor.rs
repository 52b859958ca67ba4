//! The transport floor: a server that speaks rowguard's gRPC and REST APIs on the same
//! stacks (tonic and axum over hyper, the same message limits, TCP_NODELAY) but decides
//! nothing. Each frame is decoded and answered with the same canned decision, about the
//! size of a real one, so `rowguard-load` against it measures what the transports alone
//! cost per message on this machine.
//!
//! ```sh
//! cargo build --release --example transport_floor -p rowguard -p rowguard-load
//! taskset -c 0 target/release/examples/transport_floor 127.0.0.1:50071 127.0.0.1:8091 &
//! taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:50071 --sessions 16 --duration 10
//! ```
//!
//! Sessions are not kept: any id is accepted, creation echoes the chosen id (or makes one),
//! and closing reports no frames. docs/PERFORMANCE.md, "The transport floor", gives the
//! figures and the ratio of rowguard's own throughput to them.

use axum::Json;
use axum::extract::Path;
use axum::routing::{delete, post};
use rowguard::pipeline::{DecisionRule, Explanation};
use rowguard::service::grpc::decision_to;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_server::{DecisionService, DecisionServiceServer};
use rowguard::service::{ActionValueOut, DecisionOut, RoadUserIntent, StageTimings};
use rowguard::{Approach, Frame, RowAction};
use std::sync::atomic::{AtomicU64, Ordering};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

/// The answer to every frame: three action values, two intents and a reason, as an FSM
/// decision with two vehicles in view carries.
fn canned() -> DecisionOut {
    let intent = |approach| RoadUserIntent {
        approach,
        presence: 0.93,
        yield_: 0.61,
        proceed: 0.27,
        turn_across: 0.12,
        track_id: Some(7),
    };
    DecisionOut {
        frame_index: 0,
        action: RowAction::Yield,
        confidence: 0.87,
        action_values: RowAction::ALL
            .iter()
            .map(|a| ActionValueOut {
                action: *a,
                value: Some(-3.25),
                visits: 0,
            })
            .collect(),
        intents: vec![intent(Approach::East), intent(Approach::North)],
        reason: "FSM recommends YIELD with confidence 0.87: vehicle 7 from the east arrived \
                 first; time gap -0.8 s"
            .into(),
        degraded: false,
        timings: StageTimings::default(),
        simulations: 1,
        safety_override: false,
        safety: None,
        frames_skipped: 0,
        explanation: Some(Explanation {
            rule: DecisionRule::EarlierArrival,
            track_id: Some(7),
            approach: Some(Approach::East),
            time_gap_s: Some(-0.8),
            probability: None,
            text: "vehicle 7 from the east arrived first; time gap -0.8 s".into(),
        }),
    }
}

/// Counts ids for sessions whose creator chose none.
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

fn session_id(chosen: &str) -> String {
    if chosen.is_empty() {
        format!("{:032x}", NEXT_ID.fetch_add(1, Ordering::Relaxed))
    } else {
        chosen.to_string()
    }
}

/// The gRPC side: decodes and answers, nothing else.
struct Floor {
    decision: pb::Decision,
}

type DriveStream =
    std::pin::Pin<Box<dyn tokio_stream::Stream<Item = Result<pb::DriveResponse, Status>> + Send>>;

#[tonic::async_trait]
impl DecisionService for Floor {
    async fn create_session(
        &self,
        request: Request<pb::CreateSessionRequest>,
    ) -> Result<Response<pb::CreateSessionResponse>, Status> {
        let r = request.into_inner();
        Ok(Response::new(pb::CreateSessionResponse {
            session: Some(pb::Session {
                session_id: session_id(&r.session_id),
                planner: r.planner,
                ..pb::Session::default()
            }),
        }))
    }

    async fn get_session(
        &self,
        _request: Request<pb::GetSessionRequest>,
    ) -> Result<Response<pb::GetSessionResponse>, Status> {
        Err(Status::unimplemented("the floor keeps no sessions"))
    }

    async fn close_session(
        &self,
        _request: Request<pb::CloseSessionRequest>,
    ) -> Result<Response<pb::CloseSessionResponse>, Status> {
        Ok(Response::new(pb::CloseSessionResponse { frames: 0 }))
    }

    async fn list_sessions(
        &self,
        _request: Request<pb::ListSessionsRequest>,
    ) -> Result<Response<pb::ListSessionsResponse>, Status> {
        Ok(Response::new(pb::ListSessionsResponse::default()))
    }

    type DriveStream = DriveStream;

    async fn drive(
        &self,
        request: Request<Streaming<pb::DriveRequest>>,
    ) -> Result<Response<Self::DriveStream>, Status> {
        let mut inbound = request.into_inner();
        let (tx, rx) = tokio::sync::mpsc::channel(16);
        let mut decision = self.decision.clone();
        tokio::spawn(async move {
            while let Some(Ok(message)) = inbound.next().await {
                decision.frame_index += u64::from(message.frame.is_some());
                let reply = pb::DriveResponse {
                    decision: Some(decision.clone()),
                };
                if tx.send(Ok(reply)).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn decide(
        &self,
        request: Request<pb::DecideRequest>,
    ) -> Result<Response<pb::DecideResponse>, Status> {
        let _frame = request.into_inner().frame;
        Ok(Response::new(pb::DecideResponse {
            decision: Some(self.decision.clone()),
        }))
    }

    async fn list_planners(
        &self,
        _request: Request<pb::ListPlannersRequest>,
    ) -> Result<Response<pb::ListPlannersResponse>, Status> {
        Ok(Response::new(pb::ListPlannersResponse::default()))
    }
}

/// The REST side: the three routes a session's client uses.
fn rest() -> axum::Router {
    axum::Router::new()
        .route(
            "/v1/sessions",
            post(|Json(body): Json<serde_json::Value>| async move {
                let chosen = body["session_id"].as_str().unwrap_or_default();
                Json(serde_json::json!({ "session_id": session_id(chosen), "frames": 0 }))
            }),
        )
        .route(
            "/v1/sessions/{id}/frames",
            post(
                |Path(_id): Path<String>, Json(_frame): Json<Frame>| async move { Json(canned()) },
            ),
        )
        .route(
            "/v1/sessions/{id}",
            delete(
                |Path(_id): Path<String>| async move { Json(serde_json::json!({ "frames": 0 })) },
            ),
        )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let grpc: std::net::SocketAddr = args.next().unwrap_or("127.0.0.1:50071".into()).parse()?;
    let http: std::net::SocketAddr = args.next().unwrap_or("127.0.0.1:8091".into()).parse()?;
    let threads: usize = args.next().map_or(Ok(1), |t| t.parse())?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(threads.max(1))
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let limit = rowguard::service::ServeConfig::default().max_message_bytes;
        let service = DecisionServiceServer::new(Floor {
            decision: decision_to(&canned()),
        })
        .max_decoding_message_size(limit)
        .max_encoding_message_size(limit);
        let listener = tokio::net::TcpListener::bind(http).await?;
        tokio::spawn(async move { axum::serve(listener, rest()).await });
        eprintln!("transport floor: gRPC {grpc}, REST {http}, {threads} thread(s)");
        tonic::transport::Server::builder()
            .tcp_nodelay(true)
            .add_service(service)
            .serve(grpc)
            .await?;
        Ok(())
    })
}
