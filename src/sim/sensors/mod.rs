//! Synthetic sensors rendered from the simulated world, one per perception path of the
//! suite:
//!
//! * [`rig`]: camera boxes and lidar returns from the default rig (`--perception
//!   sensors`), which go through fusion, tracking and perception as the service runs them;
//! * [`objects`]: an upstream object-list stack with the paper's noise (`--perception
//!   objects`);
//! * [`ideal`]: the paper's noise model applied straight to the true state
//!   (`--perception ideal`), skipping perception.

pub mod ideal;
pub mod objects;
pub mod rig;
