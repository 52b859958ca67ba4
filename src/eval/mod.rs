//! Evaluation harnesses.
//!
//! * [`validate`]: every planner on the reference problems (Tiger, RockSample), compared
//!   with published values.
//! * [`suite`]: the paper's scenario suite in closed loop; [`metrics`] scores its records.

pub mod metrics;
pub mod suite;
pub mod validate;
