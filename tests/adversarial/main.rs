//! The adversarial suite, short form (CI): scripted attacks on a real server over real
//! sockets, each beside a victim client whose experience is asserted. The longer form,
//! with the figures docs/RELIABILITY.md records, is `scripts/attack.py`.
//!
//! The attacks run one at a time (they share the machine's two cores with nothing else
//! of theirs): each test holds [`ONE_AT_A_TIME`].

#[allow(dead_code)]
#[path = "../service/common.rs"]
mod common;

mod clients;
mod connections;
mod cpu;
mod memory;
mod messages;
mod retries;

/// Serialises the attacks.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
