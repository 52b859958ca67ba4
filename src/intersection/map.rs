//! The intersection's map: where a point lies (an approach's inbound lane, the box, a
//! road's outbound lane), its zone there, and whether it is on a crosswalk.

use super::zones::{CLEARED, EXITING, IN_BOX, approach_zone};
use super::{Approach, Layout};

/// Where a point lies on the intersection's map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Location {
    /// On the inbound lane of an approach, `s` metres past its stop line (negative before
    /// it; up to the box edge).
    Inbound {
        /// Which approach.
        approach: Approach,
        /// Arc length from the stop line.
        s: f64,
    },
    /// Inside the box.
    Box,
    /// On the outbound lane of a road, `d` metres from the centre.
    Outbound {
        /// Which road.
        road: Approach,
        /// Distance from the centre.
        d: f64,
    },
    /// Nowhere on the map.
    Off,
}

/// The map of one intersection layout.
#[derive(Clone, Debug)]
pub struct IntersectionMap {
    layout: Layout,
}

impl IntersectionMap {
    /// The map of `layout`.
    pub fn new(layout: &Layout) -> Self {
        IntersectionMap {
            layout: layout.clone(),
        }
    }

    /// The layout it maps.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Where `p` lies: in the box; else on the first arm (clockwise from north) whose
    /// road it is on past the box's edge, inbound or outbound by its side of the arm; else
    /// off the map.
    pub fn locate(&self, p: (f64, f64)) -> Location {
        if self.layout.in_box(p) {
            return Location::Box;
        }
        for arm in self.layout.arms() {
            let d = arm.along(p);
            let across = arm.across(p);
            if d <= arm.box_edge
                || across > arm.inbound_width() + 1.0
                || across < -(arm.outbound_width() + 1.0)
            {
                continue;
            }
            return if across >= 0.0 {
                Location::Inbound {
                    approach: arm.approach,
                    s: arm.stop_line - d,
                }
            } else {
                Location::Outbound {
                    road: arm.approach,
                    d,
                }
            };
        }
        Location::Off
    }

    /// Where the front of a body lies whose point `at` (its centre, say) is `ahead` metres
    /// behind its front: along its lane on an approach or an outbound lane, so that a
    /// heading is not needed there, and along `heading` (radians counter-clockwise from
    /// east) inside the box.
    pub fn front_of(&self, at: (f64, f64), heading: f64, ahead: f64) -> Location {
        match self.locate(at) {
            Location::Inbound { approach, s } => Location::Inbound {
                approach,
                s: s + ahead,
            },
            Location::Outbound { road, d } => Location::Outbound { road, d: d + ahead },
            Location::Box => {
                let front = (at.0 + ahead * heading.cos(), at.1 + ahead * heading.sin());
                match self.locate(front) {
                    out @ Location::Outbound { .. } => out,
                    _ => Location::Box,
                }
            }
            Location::Off => Location::Off,
        }
    }

    /// The zone of a body whose front lies at `front` and whose rear is `behind` metres
    /// back from the point at `at`: the front's zone (at the line, in the box, leaving), and
    /// cleared once the rear is [`crate::intersection::CLEAR_MARGIN`] past the exit
    /// crosswalk.
    pub fn body_zone(&self, front: Location, at: Location, behind: f64) -> Option<i8> {
        Some(match (front, at) {
            (Location::Inbound { s, .. }, _) => approach_zone(s),
            (Location::Box, _) => IN_BOX,
            (Location::Outbound { .. }, Location::Outbound { d, road })
                if d - behind >= self.layout.arm(road).cleared_distance() =>
            {
                CLEARED
            }
            (Location::Outbound { .. }, _) => EXITING,
            (Location::Off, _) => return None,
        })
    }

    /// Whether a pedestrian at `p` is on the crosswalk of `road`.
    pub fn on_crosswalk(&self, p: (f64, f64), road: Approach) -> bool {
        let arm = self.layout.arm(road);
        let Some((near, far)) = arm.crosswalk.filter(|_| arm.present) else {
            return false;
        };
        let (lo, hi) = arm.crossing_span();
        let across = arm.across(p);
        (near..=far).contains(&arm.along(p)) && across > lo + 0.05 && across < hi - 0.05
    }
}
