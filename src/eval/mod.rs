//! Evaluation harnesses.
//!
//! * [`validate`]: every planner on the reference problems (Tiger, RockSample), compared
//!   with published values.

pub mod validate;
