//! The decision service: one transport-free core ([`DecisionService`], in `core.rs`) used
//! by both the gRPC layer ([`grpc`]) and the REST facade (`rest.rs`), which only translate
//! types and errors; [`start`] runs both with health, metrics, tracing and graceful
//! shutdown. The core's request and response types are in `api.rs`, its errors in
//! `error.rs`, its settings and their limits in `settings.rs`. Around them: `auth.rs`
//! (bearer tokens), `clients.rs` (named clients: whose a session is), `scheduler.rs` (the
//! planning threads, shared fairly between clients), `tls.rs` (rustls on both ports), `limits.rs` (the per-session frame
//! rate), `codec.rs` (prost, with malformed messages answered as the caller's error),
//! `routing.rs` (the `x-rowguard-session` header a proxy routes by),
//! `metrics.rs` (Prometheus), `telemetry.rs` (logs and OTLP traces) and [`recording`]
//! (live sessions to MCAP, and their replay).

mod admission;
mod api;
mod auth;
mod clients;
mod codec;
mod connections;
mod core;
mod error;
pub mod grpc;
mod limits;
pub mod live_scene;
mod metrics;
pub mod proto;
pub mod recording;
mod request_metrics;
mod rest;
mod routing;
pub mod scene;
mod scheduler;
mod server;
mod settings;
mod telemetry;
mod tls;

pub use api::{
    ActionValueOut, Backlog, BeliefSummary, ClosedSession, CreateSession, DecisionOut,
    IntersectionContext, PlannerInfo, RoadUserIntent, SessionInfo, SessionSettings, StageTimings,
};
pub use auth::token_from;
pub use clients::{ANONYMOUS, Caller, ClientToken, ClientsError, parse_clients};
pub use connections::ConnectionLimits;
pub use core::{DecisionService, UNMEASURED_SESSIONS};
pub use error::ServiceError;
pub use metrics::ServiceMetrics;
pub use routing::SESSION_HEADER;
pub use server::{LogFormat, RunningServer, ServeConfig, ServerError, start, termination};
pub use settings::CoreConfig;
pub use telemetry::{Telemetry, TelemetryError, init as init_telemetry};
pub use tls::{TlsError, TlsSettings, install_crypto_provider};
