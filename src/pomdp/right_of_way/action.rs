//! The three recommendations the service gives a driver.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A recommendation to the driver: the action space `A` of the right-of-way POMDP.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum RowAction {
    /// Come to a full stop now (at the line if still before it).
    Stop,
    /// Let others go first: roll up to the line and wait there, ready to go.
    Yield,
    /// Proceed through the intersection.
    Go,
}

impl RowAction {
    /// All three, in the order planners report them.
    pub const ALL: [RowAction; 3] = [RowAction::Stop, RowAction::Yield, RowAction::Go];

    /// `STOP`, `YIELD` or `GO`.
    pub fn label(self) -> &'static str {
        match self {
            RowAction::Stop => "STOP",
            RowAction::Yield => "YIELD",
            RowAction::Go => "GO",
        }
    }

    /// Position in [`RowAction::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}
