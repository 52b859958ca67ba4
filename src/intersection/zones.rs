//! Zones: where a vehicle is along its path, coarse enough that a vehicle at cruise speed
//! moves about one zone per one-second decision step. The POMDP's state, the perception
//! stage and the simulator's ideal sensor all place vehicles in them.
//!
//! | zone | name | where |
//! |---|---|---|
//! | 3 | far | [`MID_ZONE_M`] (16 m) or more before the stop line |
//! | 2 | mid | [`NEAR_ZONE_M`]–[`MID_ZONE_M`] (8–16 m) before it |
//! | 1 | near | [`ARRIVAL_ZONE`]–[`NEAR_ZONE_M`] (1.5–8 m) before it |
//! | 0 | line | within [`ARRIVAL_ZONE`] (1.5 m) of the line (arrived) |
//! | −1 | box | past the line, not yet out of the box |
//! | −2 | exit | leaving, on the exit crosswalk |
//! | −3 | cleared | gone |

use super::Path;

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

/// A vehicle within this distance of its stop line, nearly stopped, has arrived; it is
/// also where the line zone begins, metres.
pub const ARRIVAL_ZONE: f64 = 1.5;
/// Where the near zone begins, metres before the line.
pub const NEAR_ZONE_M: f64 = 8.0;
/// Where the mid zone begins, metres before the line.
pub const MID_ZONE_M: f64 = 16.0;
/// Below this speed a vehicle counts as stopped, m/s.
pub const STOPPED_SPEED: f64 = 0.3;

/// The zone of a vehicle on its inbound lane at arc length `s` from its stop line
/// (negative before it): [`IN_BOX`] once past the line.
pub fn approach_zone(s: f64) -> i8 {
    let d = -s;
    if s >= 0.0 {
        IN_BOX
    } else if d < ARRIVAL_ZONE {
        LINE
    } else if d < NEAR_ZONE_M {
        NEAR
    } else if d < MID_ZONE_M {
        MID
    } else {
        FAR
    }
}

/// Whether arc length `s` lies in the stretch where a moving vehicle is still approaching
/// its line (the near and mid zones), so that braking there is for the line.
pub fn approaching(s: f64) -> bool {
    (-MID_ZONE_M..-ARRIVAL_ZONE).contains(&s)
}

/// The zone of a vehicle at arc length `s` on `path`.
pub fn zone_of(s: f64, path: &Path) -> i8 {
    if s >= path.end {
        CLEARED
    } else if s >= path.box_exit {
        EXITING
    } else {
        approach_zone(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Layout, Route};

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

    #[test]
    fn the_approach_stretch_is_the_near_and_mid_zones() {
        for s in [-15.9, -8.0, -1.6] {
            assert!(approaching(s), "{s}");
            assert!(matches!(approach_zone(s), NEAR | MID), "{s}");
        }
        for s in [-16.1, -1.5, 0.0] {
            assert!(!approaching(s), "{s}");
        }
    }
}
