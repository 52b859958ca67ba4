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
    /// How far from the centre the rear of a road user on an outbound lane must be for it
    /// to have cleared.
    cleared_at: f64,
    /// Length of a crosswalk across its road.
    crossing_length: f64,
}

impl IntersectionMap {
    /// The map of `layout`.
    pub fn new(layout: &Layout) -> Self {
        IntersectionMap {
            layout: layout.clone(),
            cleared_at: layout.cleared_distance(),
            crossing_length: layout.crossing_length(),
        }
    }

    fn along_and_across(p: (f64, f64), road: Approach) -> (f64, f64) {
        let (ox, oy) = road.outward();
        // Across: positive on the inbound lane (right of inbound traffic).
        (p.0 * ox + p.1 * oy, p.0 * -oy + p.1 * ox)
    }

    /// Where `p` lies.
    pub fn locate(&self, p: (f64, f64)) -> Location {
        let h = self.layout.half_box();
        let w = self.layout.lane_width;
        if p.0.abs() <= h && p.1.abs() <= h {
            return Location::Box;
        }
        for road in Approach::ALL {
            let (d, across) = Self::along_and_across(p, road);
            if d <= h || across.abs() > w + 1.0 {
                continue;
            }
            return if across >= 0.0 {
                Location::Inbound {
                    approach: road,
                    s: self.layout.stop_line() - d,
                }
            } else {
                Location::Outbound { road, d }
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
            (Location::Outbound { .. }, Location::Outbound { d, .. })
                if d - behind >= self.cleared_at =>
            {
                CLEARED
            }
            (Location::Outbound { .. }, _) => EXITING,
            (Location::Off, _) => return None,
        })
    }

    /// Whether a pedestrian at `p` is on the crosswalk of `road`.
    pub fn on_crosswalk(&self, p: (f64, f64), road: Approach) -> bool {
        let (near, far) = self.layout.crosswalk_band();
        let (d, across) = Self::along_and_across(p, road);
        (near..=far).contains(&d) && across.abs() < self.crossing_length / 2.0 - 0.05
    }
}
