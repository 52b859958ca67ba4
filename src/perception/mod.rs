//! Perception: from what the sensors (or the simulator) report to the POMDP observation.
//!
//! * [`ideal`]: the noise-model path, straight from the simulator's true state with the
//!   paper's noise (`--perception ideal`).

pub mod ideal;
pub mod objects;
