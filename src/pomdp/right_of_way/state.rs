//! The state space `S` of the right-of-way POMDP.
//!
//! Positions are *zones* along each vehicle's path, coarse enough that a vehicle at cruise
//! speed moves about one zone per one-second decision step:
//!
//! | zone | name | where |
//! |---|---|---|
//! | 3 | far | 16 m or more before the stop line |
//! | 2 | mid | 8–16 m before it |
//! | 1 | near | 1.5–8 m before it |
//! | 0 | line | within 1.5 m of the line (arrived) |
//! | −1 | box | past the line, not yet out of the box |
//! | −2 | exit | leaving, on the exit crosswalk |
//! | −3 | cleared | gone |

use crate::sim::geometry::{Path, Route};
use serde::Serialize;

/// Far from the line.
pub const FAR: i8 = 3;
/// Approaching.
pub const MID: i8 = 2;
/// Close to the line.
pub const NEAR: i8 = 1;
/// At the line.
pub const LINE: i8 = 0;
/// In the box.
pub const IN_BOX: i8 = -1;
/// Leaving across the exit crosswalk.
pub const EXITING: i8 = -2;
/// Gone.
pub const CLEARED: i8 = -3;

/// The zone of a vehicle at arc length `s` on `path`.
pub fn zone_of(s: f64, path: &Path) -> i8 {
    let d = -s;
    if s >= path.end {
        CLEARED
    } else if s >= path.box_exit {
        EXITING
    } else if s >= 0.0 {
        IN_BOX
    } else if d < 1.5 {
        LINE
    } else if d < 8.0 {
        NEAR
    } else if d < 16.0 {
        MID
    } else {
        FAR
    }
}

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
    pub others: [Option<Other>; 3],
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::geometry::{Approach, Layout};

    #[test]
    fn zones_follow_the_path() {
        let p = Path::new(&Layout::default(), Approach::South, Route::Straight);
        assert_eq!(zone_of(-30.0, &p), FAR);
        assert_eq!(zone_of(-10.0, &p), MID);
        assert_eq!(zone_of(-3.0, &p), NEAR);
        assert_eq!(zone_of(-1.0, &p), LINE);
        assert_eq!(zone_of(2.0, &p), IN_BOX);
        assert_eq!(zone_of(p.box_exit + 1.0, &p), EXITING);
        assert_eq!(zone_of(p.end + 0.1, &p), CLEARED);
    }
}
