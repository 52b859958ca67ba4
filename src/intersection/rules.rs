//! The rules of the road every party shares: how the intersection is controlled, and who
//! goes first when two vehicles arrive together.
//!
//! The simulator's drivers, the oracle, the FSM and the model's compliant drivers all break
//! ties with [`tie_break`], so that they agree on what the law says.

use super::{Approach, Route};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// How the intersection is controlled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// No signs: first come, first served; yield to the right on a tie.
    Uncontrolled,
    /// Stop signs on every approach: stop, then go in order of arrival.
    AllWayStop,
}

/// Arrivals at the line closer than this (seconds) count as simultaneous, and go to
/// [`tie_break`].
pub const TIE_WINDOW: f64 = 1.0;

/// Tie-break between two vehicles that arrived together: `Less` if `a` goes first.
///
/// The vehicle on the right goes first; between opposite approaches, a left turn yields to
/// traffic going straight or turning right; a remaining tie goes to the approach that comes
/// first clockwise from north.
///
/// ```
/// use rowguard::intersection::{Approach, Route, tie_break};
/// use std::cmp::Ordering;
///
/// // Arriving from the south, the vehicle from the east is on the right: it goes first.
/// let ego_first = tie_break(Approach::South, Route::Straight, Approach::East, Route::Straight);
/// assert_eq!(ego_first, Ordering::Greater);
/// // Between opposite approaches the left turn waits for the one going straight.
/// let left_first = tie_break(Approach::South, Route::Left, Approach::North, Route::Straight);
/// assert_eq!(left_first, Ordering::Greater);
/// ```
pub fn tie_break(a: Approach, ra: Route, b: Approach, rb: Route) -> Ordering {
    if b == a.right_hand() {
        return Ordering::Greater;
    }
    if a == b.right_hand() {
        return Ordering::Less;
    }
    if b == a.opposite() {
        match (ra == Route::Left, rb == Route::Left) {
            (true, false) => return Ordering::Greater,
            (false, true) => return Ordering::Less,
            _ => {}
        }
    }
    a.index().cmp(&b.index())
}

#[cfg(test)]
mod tests {
    use super::*;
    use Approach::*;
    use Route::*;

    #[test]
    fn the_vehicle_on_the_right_goes_first() {
        // From the south, the east is on the right.
        assert_eq!(
            tie_break(South, Straight, East, Straight),
            Ordering::Greater
        );
        assert_eq!(tie_break(East, Straight, South, Straight), Ordering::Less);
    }

    #[test]
    fn between_opposite_approaches_the_left_turn_waits() {
        assert_eq!(tie_break(South, Left, North, Straight), Ordering::Greater);
        assert_eq!(tie_break(North, Right, South, Left), Ordering::Less);
        // Two straights from opposite roads: the lower index, deterministically.
        assert_eq!(tie_break(North, Straight, South, Straight), Ordering::Less);
    }
}
