//! Synthetic sensors rendered from the simulated world, one per perception path of the
//! suite:
//!
//! * [`SyntheticSensorRig`]: camera boxes and lidar returns from the default rig
//!   (`--perception sensors`), which go through fusion, tracking and perception as the
//!   service runs them;
//! * [`SyntheticObjectStack`]: an upstream object-list stack with the paper's noise
//!   (`--perception objects`);
//! * [`IdealPerception`]: the paper's noise model applied straight to the true state
//!   (`--perception ideal`), skipping perception.

mod ideal;
mod objects;
mod rig;

pub use ideal::{IdealPerception, IdealPerceptionConfig};
pub use objects::{SyntheticObjectStack, SyntheticStackConfig};
pub use rig::{RenderTruth, SensorRigConfig, SyntheticSensorRig};
