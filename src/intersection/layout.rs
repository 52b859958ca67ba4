//! The dimensions of the intersection: lanes, crosswalks and stop lines.

use serde::{Deserialize, Serialize};

/// How far past the exit crosswalk a path runs, metres: the front of a 4.5 m car whose rear
/// has cleared ([`CLEAR_MARGIN`]) is there.
pub const EXIT_MARGIN: f64 = 6.0;

/// A road user whose rear is this far past the exit crosswalk has cleared the junction,
/// metres.
pub const CLEAR_MARGIN: f64 = 1.5;

/// Dimensions of the intersection.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Width of one lane, metres. Default 3.5.
    pub lane_width: f64,
    /// Width of a crosswalk, metres. Default 3.0.
    pub crosswalk_width: f64,
    /// Gap between the stop line and the crosswalk, metres. Default 1.0.
    pub stop_line_gap: f64,
}

impl Default for Layout {
    fn default() -> Self {
        Layout {
            lane_width: 3.5,
            crosswalk_width: 3.0,
            stop_line_gap: 1.0,
        }
    }
}

impl Layout {
    /// Half the side of the box.
    pub fn half_box(&self) -> f64 {
        self.lane_width
    }

    /// Distance of the stop line from the centre.
    pub fn stop_line(&self) -> f64 {
        self.half_box() + self.crosswalk_width + self.stop_line_gap
    }

    /// The `[near, far]` distances from the centre of a crosswalk's edges, on its road.
    pub fn crosswalk_band(&self) -> (f64, f64) {
        (self.half_box(), self.half_box() + self.crosswalk_width)
    }

    /// Length of a crosswalk across its road: the road's width plus a kerb margin each
    /// side.
    pub fn crossing_length(&self) -> f64 {
        2.0 * self.lane_width + 2.0
    }

    /// Distance from the centre, along an outbound lane, where a path ends:
    /// [`EXIT_MARGIN`] beyond the far edge of the exit crosswalk.
    pub fn path_end_distance(&self) -> f64 {
        self.crosswalk_band().1 + EXIT_MARGIN
    }

    /// Distance from the centre, along an outbound lane, past which a road user's rear has
    /// cleared the junction: [`CLEAR_MARGIN`] beyond the far edge of the exit crosswalk.
    pub fn cleared_distance(&self) -> f64 {
        self.crosswalk_band().1 + CLEAR_MARGIN
    }
}
