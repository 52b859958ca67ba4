//! The load client's tests against real servers, in one test binary so that the client,
//! the server and tokio are compiled into one test crate instead of three.
//!
//! - `capacity`: a session refused at capacity is retried after `Retry-After`;
//! - `equivalence`: the load client scores as `rowguard suite` does;
//! - `proxy_failover`: sessions survive a killed and a drained replica behind nginx;
//! - `secure`: TLS and the bearer token.
//!
//! The proxy failover runs in real time and the TLS run counts every answer, so each
//! holds [`ALONE`] for writing and runs with nothing else of this binary's beside it; the
//! two equivalence runs hold it for reading and run side by side, as they did as a binary
//! of their own.

mod capacity;
mod equivalence;
#[path = "../../../../tests/support/pki.rs"]
mod pki;
mod proxy_failover;
mod secure;

/// Keeps the real-time and the counted runs apart from the rest.
static ALONE: tokio::sync::RwLock<()> = tokio::sync::RwLock::const_new(());
