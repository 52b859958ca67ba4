//! The decision service: one transport-free core ([`core::DecisionService`]) used by both
//! the gRPC layer ([`grpc`]) and the REST facade ([`rest`]), which only translate types
//! and errors; [`server`] runs both with health, metrics, tracing and graceful shutdown.
//! Around them: [`auth`] (bearer tokens), [`tls`] (rustls on both ports), [`limits`] (the
//! per-session frame rate) and [`codec`] (prost, with malformed messages answered as the
//! caller's error).

pub mod api;
pub mod auth;
pub mod codec;
pub mod core;
pub mod error;
pub mod grpc;
pub mod limits;
pub mod metrics;
pub mod proto;
pub mod rest;
pub mod server;
pub mod settings;
pub mod telemetry;
pub mod tls;
