//! Tests of the decision service against a real server over real loopback sockets.

mod auth;
mod backlog;
mod bodies;
mod common;
mod equivalence;
mod errors;
mod explanations;
mod faults;
mod grpc;
mod junctions;
mod limits;
mod observability;
mod plausibility;
mod recording;
mod rest;
mod routing;
mod rules;
mod safety;
mod shutdown;
mod tls;
mod tracing;
