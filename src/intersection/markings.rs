//! What a drawing of a junction shows, as geometry in the junction frame: each arm's road,
//! kerbs, centre and lane lines, crosswalk and stop line. The SVG of `rowguard junction`,
//! the suite's trajectory figure and the recorded Foxglove scene all draw these, each in
//! its own style, so the three agree on where things are.

use super::Layout;

/// A point in the junction frame, metres.
pub type Point = (f64, f64);

/// The painted geometry of one arm, from the box's edge out to a drawing's chosen length.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmMarkings {
    /// The carriageway, outbound and inbound lanes together: four corners.
    pub road: [Point; 4],
    /// The road's two edges (outbound side first).
    pub kerbs: [[Point; 2]; 2],
    /// The line between inbound and outbound traffic, from the stop line out.
    pub centre: [Point; 2],
    /// The dashed lines between lanes of the same direction.
    pub lane_lines: Vec<[Point; 2]>,
    /// The crosswalk's outline, where the arm has one.
    pub crosswalk: Option<[Point; 4]>,
    /// The stop line, across the inbound lanes.
    pub stop_line: [Point; 2],
}

impl Layout {
    /// Each arm's markings, its roads drawn out to `length` metres from the centre.
    pub fn markings(&self, length: f64) -> Vec<ArmMarkings> {
        self.arms()
            .map(|arm| {
                let (lo, hi) = (-arm.outbound_width(), arm.inbound_width());
                let edge =
                    |across: f64| [arm.point(arm.box_edge, across), arm.point(length, across)];
                let inbound = (1..arm.lanes_in).map(|k| {
                    let a = k as f64 * arm.lane_width_in;
                    [arm.point(arm.stop_line, a), arm.point(length, a)]
                });
                let outbound = (1..arm.lanes_out).map(|k| edge(-(k as f64) * arm.lane_width_out));
                ArmMarkings {
                    road: [
                        arm.point(arm.box_edge, lo),
                        arm.point(length, lo),
                        arm.point(length, hi),
                        arm.point(arm.box_edge, hi),
                    ],
                    kerbs: [edge(lo), edge(hi)],
                    centre: [arm.point(arm.stop_line, 0.0), arm.point(length, 0.0)],
                    lane_lines: inbound.chain(outbound).collect(),
                    crosswalk: arm.crosswalk.map(|(near, far)| {
                        let (a, b) = arm.crossing_span();
                        [
                            arm.point(near, a),
                            arm.point(far, a),
                            arm.point(far, b),
                            arm.point(near, b),
                        ]
                    }),
                    stop_line: [
                        arm.point(arm.stop_line, 0.0),
                        arm.point(arm.stop_line, arm.inbound_width()),
                    ],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::JunctionSpec;

    #[test]
    fn the_built_in_junctions_markings_lie_where_its_geometry_says() {
        let layout = Layout::new(&JunctionSpec::default()).unwrap();
        let marks = layout.markings(40.0);
        assert_eq!(marks.len(), layout.arms().count());
        for (m, arm) in marks.iter().zip(layout.arms()) {
            // The stop line crosses the inbound lanes at the arm's stop-line distance.
            let (a, b) = (m.stop_line[0], m.stop_line[1]);
            let width = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
            assert!((width - arm.inbound_width()).abs() < 1e-9);
            assert!(((a.0.powi(2) + a.1.powi(2)).sqrt() - arm.stop_line).abs() < 1e-9);
            // The road reaches out to the length asked for, and one lane each way has no
            // lane lines.
            let far = m.road[1];
            assert!((far.0.powi(2) + far.1.powi(2)).sqrt() > 39.0);
            assert!(m.lane_lines.is_empty());
            assert_eq!(m.crosswalk.is_some(), arm.crosswalk.is_some());
        }
    }
}
