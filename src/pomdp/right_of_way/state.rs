//! The state space `S` of the right-of-way POMDP.
//!
//! Positions are the zones of [`crate::intersection::zones`] along each vehicle's path,
//! coarse enough that a vehicle at cruise speed moves about one zone per one-second
//! decision step.

use crate::intersection::Route;
use crate::intersection::zones::{CLEARED, IN_BOX};
use serde::Serialize;

/// Other vehicles a state holds: one slot per approach other than the ego's.
pub const VEHICLE_SLOTS: usize = 3;

/// The part of a vehicle's state every vehicle has, the ego included.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Agent {
    /// Zone along its path.
    pub zone: i8,
    /// Whether it is moving.
    pub moving: bool,
    /// Whether it has come to a full stop at the line.
    pub stopped_once: bool,
    /// Decision step at which it reached the line.
    pub arrival: Option<u8>,
}

impl Agent {
    /// Whether it is past its line (committed).
    pub fn entered(&self) -> bool {
        self.zone <= IN_BOX
    }

    /// Whether it has gone.
    pub fn cleared(&self) -> bool {
        self.zone <= CLEARED
    }
}

/// Another vehicle: its hidden intent (route) and compliance, and its agent state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Other {
    /// Position and motion.
    pub agent: Agent,
    /// Where it is going (hidden; turn signals hint at it).
    pub route: Route,
    /// Whether it ignores signs and right of way (hidden).
    pub runner: bool,
}

/// One full state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct RowState {
    /// Decision steps since the start.
    pub t: u8,
    /// The ego.
    pub ego: Agent,
    /// The vehicle on each other approach: slot `k` is the ego's approach rotated `k + 1`
    /// quarter turns clockwise (left, opposite, right).
    pub others: [Option<Other>; VEHICLE_SLOTS],
    /// Steps a pedestrian still needs on the ego's entry (0) and exit (1) crosswalks; 0
    /// means the crosswalk is clear.
    pub crosswalks: [u8; 2],
    /// Whether the road is slippery (hidden; a sensor hint).
    pub slippery: bool,
    /// Whether the ego has collided (terminal).
    pub crashed: bool,
}

impl RowState {
    /// The other vehicles still in the scene, with their slots.
    pub fn active_others(&self) -> impl Iterator<Item = (usize, &Other)> {
        self.others
            .iter()
            .enumerate()
            .filter_map(|(k, o)| o.as_ref().filter(|o| !o.agent.cleared()).map(|o| (k, o)))
    }
}
