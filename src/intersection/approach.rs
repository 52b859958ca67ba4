//! The approaches (arms) of the intersection and the routes through it.
//!
//! Each approach is named by where its traffic comes from, and fills one of four slots
//! clockwise (north, east, south, west); where its arm really points is the layout's
//! ([`crate::intersection::Layout`]).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A road of the intersection, named by where it comes from.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Approach {
    /// The road to the north (traffic on it heads south into the box).
    North,
    /// The road to the east.
    East,
    /// The road to the south.
    South,
    /// The road to the west.
    West,
}

impl Approach {
    /// All four, clockwise from north.
    pub const ALL: [Approach; 4] = [
        Approach::North,
        Approach::East,
        Approach::South,
        Approach::West,
    ];

    /// Position in [`Approach::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The approach `quarter_turns` clockwise from this one.
    pub fn rotated(self, quarter_turns: usize) -> Approach {
        Approach::ALL[(self.index() + quarter_turns) % 4]
    }

    /// The road straight across.
    pub fn opposite(self) -> Approach {
        self.rotated(2)
    }

    /// The road on the right of a driver arriving from this approach.
    pub fn right_hand(self) -> Approach {
        // A driver from the north heads south; their right is the west.
        self.rotated(3)
    }

    /// The road on the left of a driver arriving from this approach.
    pub fn left_hand(self) -> Approach {
        self.rotated(1)
    }
}

/// Where a vehicle goes through the intersection.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// Straight across.
    Straight,
    /// Left turn (across oncoming traffic).
    Left,
    /// Right turn.
    Right,
}

impl Route {
    /// All three.
    pub const ALL: [Route; 3] = [Route::Straight, Route::Left, Route::Right];

    /// Position in [`Route::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The road a vehicle from `from` leaves by.
    pub fn exit(self, from: Approach) -> Approach {
        match self {
            Route::Straight => from.opposite(),
            // From the north (heading south) a left turn heads east.
            Route::Left => from.left_hand(),
            Route::Right => from.right_hand(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn approaches_rotate_like_a_compass() {
        assert_eq!(Approach::North.right_hand(), Approach::West);
        assert_eq!(Approach::North.left_hand(), Approach::East);
        assert_eq!(Approach::East.right_hand(), Approach::North);
        assert_eq!(Route::Left.exit(Approach::South), Approach::West);
        assert_eq!(Route::Right.exit(Approach::South), Approach::East);
        assert_eq!(Route::Straight.exit(Approach::West), Approach::East);
    }
}
