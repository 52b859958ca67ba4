//! Evaluation harnesses.
//!
//! * [`validate`]: every planner on the reference problems (Tiger, RockSample), compared
//!   with published values.
//! * [`suite`]: the paper's scenario suite in closed loop ([`ClosedLoop`], shared with the
//!   clients that drive the service); [`PlannerMetrics`] scores its records, [`report`]
//!   writes the table, JSON and CSV, and [`figures`] draws the paper's figures.
//! * [`fusion_report`]: fusion (RQ1) and interpretation (RQ2) on the synthetic sensors.

mod closed_loop;
pub mod figures;
pub mod fusion_report;
mod metrics;
pub mod report;
pub mod safety_report;
pub mod suite;
pub mod validate;

pub use closed_loop::{ClosedLoop, DecisionRecord, ego_vehicle, truth_scene};
pub use metrics::{CALIBRATION_BINS, CalibrationBin, FLOW_TOLERANCE_S, PlannerMetrics};
