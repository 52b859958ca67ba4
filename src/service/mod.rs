//! The decision service.
pub mod proto;
