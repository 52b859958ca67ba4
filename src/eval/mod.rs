//! Evaluation harnesses.
//!
//! * [`validate`]: every planner on the reference problems (Tiger, RockSample), compared
//!   with published values.
//! * [`suite`]: the paper's scenario suite in closed loop; [`metrics`] scores its records,
//!   [`report`] writes the table, JSON and CSV, and [`figures`] draws the paper's figures.
//! * [`fusion_report`]: fusion (RQ1) and interpretation (RQ2) on the synthetic sensors.

pub mod closed_loop;
pub mod figures;
pub mod fusion_report;
pub mod metrics;
pub mod report;
pub mod suite;
pub mod validate;
