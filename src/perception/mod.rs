//! Perception: from the tracked objects of a frame (an upstream object list, or our own
//! fusion's tracks) to the POMDP observation.

mod objects;

pub use objects::{ObjectPerception, PerceptionSettings, SeenTracks};
