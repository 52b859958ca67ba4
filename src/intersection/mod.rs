//! The junction's vocabulary, which every other floor speaks: approaches and routes, the
//! layout and the paths through it, which paths conflict, the map that places a point on
//! it, the zones along a path, the rules of the road, and the intents of road users.
//!
//! Nothing here knows about sensors, beliefs, planners or the simulator; they all read the
//! junction from here.

mod approach;
mod figure;
mod intent;
mod layout;
mod map;
mod markings;
mod paths;
mod rules;
pub mod zones;

pub use approach::{Approach, Route};
pub use figure::junction_svg;
pub use intent::Intent;
pub use layout::{
    Arm, ArmControl, ArmSpec, CLEAR_MARGIN, EXIT_MARGIN, JunctionSpec, Layout, LayoutError,
    MapFrame, TrafficSide,
};
pub use map::{IntersectionMap, Location};
pub use markings::ArmMarkings;
pub use paths::{CONFLICT_DISTANCE, ConflictPoint, ConflictTable, Path, STEP, conflict};
pub use rules::{
    Claim, Control, OrderClock, PATIENCE_S, Precedence, TIE_WINDOW, WireName, tie_break,
    tie_break_on,
};
pub use zones::{ARRIVAL_ZONE, STOPPED_SPEED, zone_of};
