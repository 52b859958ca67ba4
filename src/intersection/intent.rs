//! What another road user will do next, relative to the ego: the intents the oracle labels,
//! the planners predict and the service reports.

use super::Route;
use serde::{Deserialize, Serialize};

/// What another road user will do next, relative to the ego.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Intent {
    /// Let the ego go first.
    Yield,
    /// Go straight through before the ego.
    Proceed,
    /// Turn left or right before the ego.
    Turn,
}

impl Intent {
    /// All three.
    pub const ALL: [Intent; 3] = [Intent::Yield, Intent::Proceed, Intent::Turn];

    /// The intent of a vehicle that goes first along `route`.
    pub fn going(route: Route) -> Intent {
        if route == Route::Straight {
            Intent::Proceed
        } else {
            Intent::Turn
        }
    }
}
