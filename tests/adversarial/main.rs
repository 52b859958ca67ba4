//! The adversarial suite, short form (CI): scripted attacks on a real server over real
//! sockets, each beside a victim client whose experience is asserted. The longer form,
//! with the figures docs/RELIABILITY.md records, is `scripts/attack.py`.
//!
//! The attacks run one at a time (they share the machine's two cores with nothing else
//! of theirs): each test holds [`ONE_AT_A_TIME`].

#[allow(dead_code)]
#[path = "../service/common.rs"]
mod common;

mod capacity;
mod clients;
mod connections;
mod cpu;
mod memory;
mod messages;
mod retries;

/// Serialises the attacks.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// `message` as a gRPC request carrying `token` as its bearer token.
pub fn signed<T>(message: T, token: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    r.metadata_mut().insert(
        "authorization",
        format!("Bearer {token}").parse().expect("ascii"),
    );
    r
}
