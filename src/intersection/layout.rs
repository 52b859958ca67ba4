//! The junction as data: a session's description of its junction ([`JunctionSpec`]: its
//! arms at any angles, their lanes, stop lines, crosswalks and signs, the side traffic
//! keeps to, and where it lies in a map frame), validated into the [`Layout`] every other
//! floor reads.
//!
//! The junction frame has its origin at the centre of the junction, `x` east and `y`
//! north. An arm is named by the approach slot it fills (`north`, `east`, `south`, `west`,
//! clockwise), and its heading says where it really points; the slots must keep their
//! clockwise order, so that "left", "right" and "straight" keep their meaning. Three arms
//! make a T or Y junction; the missing slot has no traffic and no routes into it.
//!
//! The box is where the roads overlap: along each arm it reaches as far as the arm's road
//! still meets a neighbour's (for two 1-lane roads at right angles, the other road's
//! half-width). The crosswalk lies just outside it and the stop line just outside that,
//! unless the description places them.

use super::Approach;
use serde::{Deserialize, Serialize};
use std::fmt;
use utoipa::ToSchema;

/// How far past the exit crosswalk a path runs, metres: the front of a 4.5 m car whose rear
/// has cleared ([`CLEAR_MARGIN`]) is there.
pub const EXIT_MARGIN: f64 = 6.0;

/// A road user whose rear is this far past the exit crosswalk has cleared the junction,
/// metres.
pub const CLEAR_MARGIN: f64 = 1.5;

/// A kerb margin each side of a road that a crosswalk runs onto, metres.
const KERB_MARGIN: f64 = 1.0;

/// Default lane width, metres.
const LANE_WIDTH: f64 = 3.5;
/// Default crosswalk width, metres.
const CROSSWALK_WIDTH: f64 = 3.0;
/// Default gap between the crosswalk and the stop line, metres.
const STOP_LINE_GAP: f64 = 1.0;
/// Adjacent arms closer than this, degrees, are refused: their roads would overlap for
/// tens of metres.
const MIN_ARM_GAP_DEG: f64 = 30.0;

/// Which side of the road traffic keeps to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrafficSide {
    /// Keep right (the Americas, continental Europe, China): a left turn crosses oncoming
    /// traffic, and on a tie the vehicle on the right goes first.
    #[default]
    Right,
    /// Keep left (the UK, Japan, India, Australia): a right turn crosses oncoming traffic,
    /// and on a tie the vehicle on the left goes first (Japan's Road Traffic Act art. 36).
    Left,
}

/// The sign an arm carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ArmControl {
    /// No sign (uncontrolled and right-before-left junctions).
    None,
    /// A stop sign: stop at the line, then yield.
    Stop,
    /// A yield (give way) sign: slow, and yield without having to stop.
    Yield,
    /// The priority road.
    Priority,
}

/// One arm of a junction as a session describes it; every field but `approach` may be
/// left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    /// The approach slot the arm fills (`north`, `east`, `south`, `west`, clockwise).
    pub approach: Approach,
    /// Direction from the centre out along the arm, degrees counter-clockwise from the
    /// junction frame's `x` axis (east). Default: the slot's compass direction (north 90).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// Lanes into the junction (1 to 4). Default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lanes_in: Option<u32>,
    /// Lanes out of the junction (1 to 4). Default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lanes_out: Option<u32>,
    /// Width of each inbound lane, metres (2.5 to 5). Default 3.5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lane_width_in_m: Option<f64>,
    /// Width of each outbound lane, metres (2.5 to 5). Default 3.5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lane_width_out_m: Option<f64>,
    /// The crosswalk band `[near, far]`, metres from the centre along the arm. Default: from
    /// the box's edge, 3 m wide.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crosswalk_m: Option<[f64; 2]>,
    /// Whether the arm has a crosswalk at all. Default true.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crosswalk: Option<bool>,
    /// The stop line's distance from the centre, metres. Default: 1 m outside the
    /// crosswalk (outside the box's edge where there is none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_line_m: Option<f64>,
    /// The arm's sign. Default: what the session's rule set implies (a stop sign on
    /// every arm of an all-way stop, the priority road's arms and stop signs on the
    /// others under a priority road, none otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control: Option<ArmControl>,
}

impl ArmSpec {
    /// An arm in `approach`'s slot with every default.
    pub fn new(approach: Approach) -> Self {
        ArmSpec {
            approach,
            heading_deg: None,
            lanes_in: None,
            lanes_out: None,
            lane_width_in_m: None,
            lane_width_out_m: None,
            crosswalk_m: None,
            crosswalk: None,
            stop_line_m: None,
            control: None,
        }
    }
}

/// Where the junction lies in a map frame (Autoware's `map`, Apollo's world frame): once
/// given, every position and heading a frame carries is read in that frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MapFrame {
    /// The junction's centre in the map frame, metres.
    pub x: f64,
    /// The junction's centre in the map frame, metres.
    pub y: f64,
    /// The direction of the junction frame's `x` axis in the map frame, degrees
    /// counter-clockwise from the map's `x` axis. Default 0.
    #[serde(default)]
    pub yaw_deg: f64,
}

impl MapFrame {
    /// A map-frame point in the junction frame.
    pub fn to_junction(&self, p: (f64, f64)) -> (f64, f64) {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        let (dx, dy) = (p.0 - self.x, p.1 - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// A map-frame vector (a velocity) in the junction frame.
    pub fn vector_to_junction(&self, v: (f64, f64)) -> (f64, f64) {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        (c * v.0 + s * v.1, -s * v.0 + c * v.1)
    }

    /// A map-frame heading (radians) in the junction frame.
    pub fn heading_to_junction(&self, heading: f64) -> f64 {
        heading - self.yaw_deg.to_radians()
    }
}

/// A session's description of its junction; every field may be left out, and an empty
/// one is the built-in junction (four 1-lane arms at the compass points, right-hand
/// traffic).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JunctionSpec {
    /// The side traffic keeps to. Default `right`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub traffic: Option<TrafficSide>,
    /// Three or four arms, each in its own slot. Default: the four compass arms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arms: Option<Vec<ArmSpec>>,
    /// Where the junction lies in the map frame the frames' positions are in. Default:
    /// positions are in the junction frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_frame: Option<MapFrame>,
}

/// Why a junction description was refused; the field is named as a JSON path below the
/// description (`arms[1].stop_line_m`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// A number out of its range, or not finite.
    #[error("{field}: {value} is out of range ({range})")]
    OutOfRange {
        /// The field.
        field: String,
        /// Its value.
        value: f64,
        /// The range allowed.
        range: &'static str,
    },
    /// Not 3 or 4 arms.
    #[error("arms: a junction has 3 or 4 arms, not {0}")]
    ArmCount(usize),
    /// Two arms in one slot.
    #[error("arms[{index}].approach: {approach:?} is given twice")]
    DuplicateArm {
        /// The second arm's index.
        index: usize,
        /// The slot.
        approach: Approach,
    },
    /// The arms are not in clockwise order, or too close.
    #[error(
        "arms[{index}].heading_deg: {approach:?} at {heading}° must lie clockwise of the arm before it by at least {MIN_ARM_GAP_DEG}° (slots go north, east, south, west clockwise), and {gap:.1}° was found"
    )]
    ArmOrder {
        /// The arm's index.
        index: usize,
        /// Its slot.
        approach: Approach,
        /// Its heading.
        heading: f64,
        /// The clockwise gap to the arm before it.
        gap: f64,
    },
    /// A crosswalk or stop line inside the box, or a stop line inside the crosswalk.
    #[error("arms[{index}].{field}: {what}")]
    Placement {
        /// The arm's index.
        index: usize,
        /// The field.
        field: &'static str,
        /// What is wrong.
        what: String,
    },
}

/// One arm of a validated junction, with its geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct Arm {
    /// The slot it fills.
    pub approach: Approach,
    /// Whether the junction has it (a T junction lacks one slot; the missing arm keeps a
    /// nominal geometry so that every lookup stays total, and nothing uses it).
    pub present: bool,
    /// Unit vector from the centre out along the arm.
    pub out: (f64, f64),
    /// Unit vector across the arm towards its inbound lanes.
    pub inbound_side: (f64, f64),
    /// Inbound lanes and their width.
    pub lanes_in: u32,
    /// Width of an inbound lane, metres.
    pub lane_width_in: f64,
    /// Outbound lanes.
    pub lanes_out: u32,
    /// Width of an outbound lane, metres.
    pub lane_width_out: f64,
    /// How far from the centre along the arm the box reaches, metres.
    pub box_edge: f64,
    /// The crosswalk band `[near, far]` from the centre, if there is a crosswalk.
    pub crosswalk: Option<(f64, f64)>,
    /// The stop line's distance from the centre, metres.
    pub stop_line: f64,
    /// The sign the description gives (the rule set's default where `None`).
    pub control: Option<ArmControl>,
}

impl Arm {
    /// How far a point lies along the arm from the centre.
    pub fn along(&self, p: (f64, f64)) -> f64 {
        p.0 * self.out.0 + p.1 * self.out.1
    }

    /// How far a point lies across the arm, positive towards its inbound lanes.
    pub fn across(&self, p: (f64, f64)) -> f64 {
        p.0 * self.inbound_side.0 + p.1 * self.inbound_side.1
    }

    /// The point `along` the arm and `across` it.
    pub fn point(&self, along: f64, across: f64) -> (f64, f64) {
        (
            self.out.0 * along + self.inbound_side.0 * across,
            self.out.1 * along + self.inbound_side.1 * across,
        )
    }

    /// Width of the inbound carriageway, metres.
    pub fn inbound_width(&self) -> f64 {
        self.lanes_in as f64 * self.lane_width_in
    }

    /// Width of the outbound carriageway, metres.
    pub fn outbound_width(&self) -> f64 {
        self.lanes_out as f64 * self.lane_width_out
    }

    /// The centre of inbound lane `k` (0 next to the centre line), across the arm.
    pub fn inbound_lane(&self, k: u32) -> f64 {
        (k.min(self.lanes_in - 1) as f64 + 0.5) * self.lane_width_in
    }

    /// The centre of outbound lane `k` (0 next to the centre line), across the arm.
    pub fn outbound_lane(&self, k: u32) -> f64 {
        -((k.min(self.lanes_out - 1) as f64 + 0.5) * self.lane_width_out)
    }

    /// The `[from, to]` span across the arm a crosswalk covers: the road and a kerb
    /// margin each side.
    pub fn crossing_span(&self) -> (f64, f64) {
        (
            -(self.outbound_width() + KERB_MARGIN),
            self.inbound_width() + KERB_MARGIN,
        )
    }

    /// Length of the crosswalk across the road, kerb to kerb margin.
    pub fn crossing_length(&self) -> f64 {
        let (a, b) = self.crossing_span();
        b - a
    }

    /// The crosswalk band, or an empty band at the box's edge where there is none.
    pub fn crosswalk_band(&self) -> (f64, f64) {
        self.crosswalk.unwrap_or((self.box_edge, self.box_edge))
    }

    /// Distance from the centre, along an outbound lane, where a path ends:
    /// [`EXIT_MARGIN`] beyond the far edge of the exit crosswalk.
    pub fn path_end_distance(&self) -> f64 {
        self.crosswalk_band().1 + EXIT_MARGIN
    }

    /// Distance from the centre past which a road user's rear has cleared the junction:
    /// [`CLEAR_MARGIN`] beyond the far edge of the exit crosswalk.
    pub fn cleared_distance(&self) -> f64 {
        self.crosswalk_band().1 + CLEAR_MARGIN
    }
}

/// A validated junction: its arms with their geometry, the box, the side traffic keeps to
/// and the map frame. [`Layout::default`] is the built-in junction.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    spec: JunctionSpec,
    traffic: TrafficSide,
    arms: [Arm; 4],
    /// The box's corners, counter-clockwise.
    box_polygon: Vec<(f64, f64)>,
    map_frame: Option<MapFrame>,
}

impl Default for Layout {
    fn default() -> Self {
        builtin().clone()
    }
}

/// The built-in junction, validated once.
fn builtin() -> &'static Layout {
    static BUILTIN: std::sync::OnceLock<Layout> = std::sync::OnceLock::new();
    // The default description always validates.
    BUILTIN.get_or_init(|| {
        Layout::new(&JunctionSpec::default()).unwrap_or_else(|e| unreachable!("{e}"))
    })
}

/// The compass heading of a slot, degrees.
fn compass(a: Approach) -> f64 {
    match a {
        Approach::North => 90.0,
        Approach::East => 0.0,
        Approach::South => 270.0,
        Approach::West => 180.0,
    }
}

/// The unit vector at `deg` degrees, exact at multiples of 90° (so that the compass
/// junction's geometry is exact).
fn unit(deg: f64) -> (f64, f64) {
    let d = deg.rem_euclid(360.0);
    if d == 0.0 {
        (1.0, 0.0)
    } else if d == 90.0 {
        (0.0, 1.0)
    } else if d == 180.0 {
        (-1.0, 0.0)
    } else if d == 270.0 {
        (0.0, -1.0)
    } else {
        let r = d.to_radians();
        (r.cos(), r.sin())
    }
}

fn check(
    field: String,
    value: f64,
    lo: f64,
    hi: f64,
    range: &'static str,
) -> Result<f64, LayoutError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(LayoutError::OutOfRange {
            field,
            value,
            range,
        })
    }
}

/// How far along arm `a` its edge facing `b` (at `theta_deg` counter-clockwise from `a`,
/// with `a`'s half-width `ha` on that side and `b`'s `hb` on its side facing `a`) meets
/// `b`'s road; `None` where they do not meet on this side (`theta_deg` ≥ ~180°).
fn edge_meeting(theta_deg: f64, ha: f64, hb: f64) -> Option<f64> {
    let (c, s) = unit(theta_deg);
    (s > 0.02).then(|| (hb + ha * c) / s)
}

/// Each slot's heading, degrees in [0, 360): the given one (or the compass direction),
/// checked for clockwise order; a missing slot takes the middle of its gap.
fn headings_of(given: &[ArmSpec], index_of: &[Option<usize>; 4]) -> Result<[f64; 4], LayoutError> {
    let mut headings = [0.0; 4];
    for a in Approach::ALL {
        if let Some(i) = index_of[a.index()] {
            let h = given[i].heading_deg.unwrap_or(compass(a));
            headings[a.index()] = check(
                format!("arms[{i}].heading_deg"),
                h,
                -360.0,
                360.0,
                "-360 to 360",
            )?
            .rem_euclid(360.0);
        }
    }
    let present: Vec<Approach> = Approach::ALL
        .into_iter()
        .filter(|a| index_of[a.index()].is_some())
        .collect();
    // Clockwise order: each present arm lies clockwise of the one before it, and the
    // gaps go round once.
    let gaps: Vec<(Approach, f64)> = present
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let before = present[(k + present.len() - 1) % present.len()];
            (
                a,
                (headings[before.index()] - headings[a.index()]).rem_euclid(360.0),
            )
        })
        .collect();
    let once = (gaps.iter().map(|(_, g)| g).sum::<f64>() - 360.0).abs() < 1e-6;
    let worst = gaps
        .iter()
        .copied()
        .find(|(_, g)| *g < MIN_ARM_GAP_DEG)
        .or_else(|| {
            (!once)
                .then(|| gaps.iter().copied().max_by(|x, y| x.1.total_cmp(&y.1)))
                .flatten()
        });
    if let Some((a, gap)) = worst {
        return Err(LayoutError::ArmOrder {
            index: index_of[a.index()].unwrap_or(0),
            approach: a,
            heading: headings[a.index()],
            gap,
        });
    }
    for a in Approach::ALL {
        if index_of[a.index()].is_none() {
            let before = a.rotated(3);
            let after = a.rotated(1);
            let gap = (headings[before.index()] - headings[after.index()]).rem_euclid(360.0);
            headings[a.index()] = (headings[before.index()] - gap / 2.0).rem_euclid(360.0);
        }
    }
    Ok(headings)
}

/// The arm in slot `a` as `spec` (its index and description; `None` for a missing slot)
/// gives it, pointing at `heading`: its lanes, checked, and its directions. The box's edge,
/// crosswalk and stop line are placed afterwards.
fn arm_of(
    a: Approach,
    spec: Option<(usize, &ArmSpec)>,
    heading: f64,
    traffic: TrafficSide,
) -> Result<Arm, LayoutError> {
    let field = |i: usize, name: &str| format!("arms[{i}].{name}");
    let (lanes_in, lanes_out, w_in, w_out) = match spec {
        Some((i, s)) => (
            check(
                field(i, "lanes_in"),
                s.lanes_in.unwrap_or(1) as f64,
                1.0,
                4.0,
                "1 to 4",
            )? as u32,
            check(
                field(i, "lanes_out"),
                s.lanes_out.unwrap_or(1) as f64,
                1.0,
                4.0,
                "1 to 4",
            )? as u32,
            check(
                field(i, "lane_width_in_m"),
                s.lane_width_in_m.unwrap_or(LANE_WIDTH),
                2.5,
                5.0,
                "2.5 to 5 m",
            )?,
            check(
                field(i, "lane_width_out_m"),
                s.lane_width_out_m.unwrap_or(LANE_WIDTH),
                2.5,
                5.0,
                "2.5 to 5 m",
            )?,
        ),
        None => (1, 1, LANE_WIDTH, LANE_WIDTH),
    };
    let out = unit(heading);
    // Inbound lanes lie to the right of inbound traffic under right-hand traffic:
    // counter-clockwise of the outward direction.
    let ccw = (-out.1, out.0);
    let inbound_side = match traffic {
        TrafficSide::Right => ccw,
        TrafficSide::Left => (-ccw.0, -ccw.1),
    };
    Ok(Arm {
        approach: a,
        present: spec.is_some(),
        out,
        inbound_side,
        lanes_in,
        lane_width_in: w_in,
        lanes_out,
        lane_width_out: w_out,
        box_edge: 0.0,
        crosswalk: None,
        stop_line: 0.0,
        control: spec.and_then(|(_, s)| s.control),
    })
}

/// The box's edge along each present arm: where its road stops meeting its neighbours'.
fn set_box_edges(
    arms: &mut [Arm],
    present: &[Approach],
    headings: &[f64; 4],
    traffic: TrafficSide,
) {
    for a in Approach::ALL {
        let me = &arms[a.index()];
        if !me.present {
            continue;
        }
        let mut edge: f64 = 1.0;
        for &b in present {
            if b == a {
                continue;
            }
            let other = &arms[b.index()];
            let theta = (headings[b.index()] - headings[a.index()]).rem_euclid(360.0);
            // My half-width on the side facing `b` (counter-clockwise of me), and
            // `b`'s on its side facing me (clockwise of it).
            let (mine, theirs) = match traffic {
                TrafficSide::Right => (me.inbound_width(), other.outbound_width()),
                TrafficSide::Left => (me.outbound_width(), other.inbound_width()),
            };
            // Only where the edges meet on `b`'s own half of the road (its arm runs
            // out from the centre, not through it).
            let ccw = (-me.out.1, me.out.0);
            let on_b = |d: f64, side: f64| {
                let p = (d * me.out.0 + side * ccw.0, d * me.out.1 + side * ccw.1);
                other.along(p) > 0.0
            };
            if let Some(d) = edge_meeting(theta, mine, theirs).filter(|d| on_b(*d, mine)) {
                edge = edge.max(d);
            }
            // And `b` clockwise of me.
            let theta_cw = 360.0 - theta;
            let (mine, theirs) = match traffic {
                TrafficSide::Right => (me.outbound_width(), other.inbound_width()),
                TrafficSide::Left => (me.inbound_width(), other.outbound_width()),
            };
            if let Some(d) = edge_meeting(theta_cw, mine, theirs).filter(|d| on_b(*d, -mine)) {
                edge = edge.max(d);
            }
        }
        arms[a.index()].box_edge = edge;
    }
}

/// Places `arm`'s crosswalk and stop line outside its box's edge, as `spec` (its index
/// and description; `None` for a missing slot) gives them, checked.
fn place_lines(arm: &mut Arm, spec: Option<(usize, &ArmSpec)>) -> Result<(), LayoutError> {
    let Some((i, s)) = spec else {
        // The missing arm: a nominal box edge, so its (unused) paths exist.
        arm.box_edge = LANE_WIDTH;
        arm.crosswalk = Some((LANE_WIDTH, LANE_WIDTH + CROSSWALK_WIDTH));
        arm.stop_line = LANE_WIDTH + CROSSWALK_WIDTH + STOP_LINE_GAP;
        return Ok(());
    };
    let edge = arm.box_edge;
    arm.crosswalk = match (s.crosswalk.unwrap_or(true), s.crosswalk_m) {
        (false, _) => None,
        (true, None) => Some((edge, edge + CROSSWALK_WIDTH)),
        (true, Some([near, far])) => {
            let near = check(
                format!("arms[{i}].crosswalk_m[0]"),
                near,
                0.0,
                100.0,
                "0 to 100 m",
            )?;
            let far = check(
                format!("arms[{i}].crosswalk_m[1]"),
                far,
                0.0,
                100.0,
                "0 to 100 m",
            )?;
            if far - near < 1.0 || far - near > 10.0 {
                return Err(LayoutError::Placement {
                    index: i,
                    field: "crosswalk_m",
                    what: format!("a crosswalk {near}–{far} m is not 1 to 10 m wide"),
                });
            }
            if near < edge - 1e-9 {
                return Err(LayoutError::Placement {
                    index: i,
                    field: "crosswalk_m",
                    what: format!(
                        "the crosswalk begins at {near} m, inside the box, which reaches {edge:.2} m along this arm"
                    ),
                });
            }
            Some((near, far))
        }
    };
    let outer = arm.crosswalk.map_or(edge, |(_, far)| far);
    arm.stop_line = match s.stop_line_m {
        None => outer + STOP_LINE_GAP,
        Some(d) => {
            let d = check(format!("arms[{i}].stop_line_m"), d, 1.0, 60.0, "1 to 60 m")?;
            if d < outer - 1e-9 {
                return Err(LayoutError::Placement {
                    index: i,
                    field: "stop_line_m",
                    what: format!(
                        "the stop line at {d} m lies inside the {} (it must be at least {outer:.2} m from the centre)",
                        if arm.crosswalk.is_some() {
                            "box or crosswalk"
                        } else {
                            "box"
                        }
                    ),
                });
            }
            d
        }
    };
    Ok(())
}

impl Layout {
    /// Validates `spec` into a layout; the error names the field.
    pub fn new(spec: &JunctionSpec) -> Result<Layout, LayoutError> {
        let traffic = spec.traffic.unwrap_or_default();
        let given: Vec<ArmSpec> = match &spec.arms {
            Some(arms) => arms.clone(),
            None => Approach::ALL.iter().map(|&a| ArmSpec::new(a)).collect(),
        };
        if !(3..=4).contains(&given.len()) {
            return Err(LayoutError::ArmCount(given.len()));
        }
        let mut index_of: [Option<usize>; 4] = [None; 4];
        for (i, arm) in given.iter().enumerate() {
            if index_of[arm.approach.index()].is_some() {
                return Err(LayoutError::DuplicateArm {
                    index: i,
                    approach: arm.approach,
                });
            }
            index_of[arm.approach.index()] = Some(i);
        }
        let headings = headings_of(&given, &index_of)?;
        let present: Vec<Approach> = Approach::ALL
            .into_iter()
            .filter(|a| index_of[a.index()].is_some())
            .collect();
        let mut arms: Vec<Arm> = Vec::with_capacity(4);
        for a in Approach::ALL {
            let spec = index_of[a.index()].map(|i| (i, &given[i]));
            arms.push(arm_of(a, spec, headings[a.index()], traffic)?);
        }
        set_box_edges(&mut arms, &present, &headings, traffic);
        for a in Approach::ALL {
            place_lines(
                &mut arms[a.index()],
                index_of[a.index()].map(|i| (i, &given[i])),
            )?;
        }
        if let Some(m) = &spec.map_frame {
            check("map_frame.x".into(), m.x, -1e8, 1e8, "±1e8 m")?;
            check("map_frame.y".into(), m.y, -1e8, 1e8, "±1e8 m")?;
            check(
                "map_frame.yaw_deg".into(),
                m.yaw_deg,
                -360.0,
                360.0,
                "-360 to 360",
            )?;
        }
        let arms: [Arm; 4] = arms
            .try_into()
            .unwrap_or_else(|_| unreachable!("one arm per slot"));
        // The box: the corners of each present arm's mouth, in angular order.
        let mut corners: Vec<(f64, f64)> = Vec::new();
        for a in &present {
            let arm = &arms[a.index()];
            let (lo, hi) = (-arm.outbound_width(), arm.inbound_width());
            corners.push(arm.point(arm.box_edge, lo));
            corners.push(arm.point(arm.box_edge, hi));
        }
        corners.sort_by(|p, q| p.1.atan2(p.0).total_cmp(&q.1.atan2(q.0)));
        Ok(Layout {
            spec: spec.clone(),
            traffic,
            arms,
            box_polygon: corners,
            map_frame: spec.map_frame,
        })
    }

    /// The description it was built from.
    pub fn spec(&self) -> &JunctionSpec {
        &self.spec
    }

    /// Whether this is the built-in junction (its description empty or equal to it).
    pub fn is_builtin(&self) -> bool {
        let b = builtin();
        b.traffic == self.traffic && b.arms == self.arms && self.map_frame.is_none()
    }

    /// The side traffic keeps to.
    pub fn traffic(&self) -> TrafficSide {
        self.traffic
    }

    /// The arm in `approach`'s slot (present or not).
    pub fn arm(&self, approach: Approach) -> &Arm {
        &self.arms[approach.index()]
    }

    /// The arms the junction has, clockwise from north.
    pub fn arms(&self) -> impl Iterator<Item = &Arm> {
        self.arms.iter().filter(|a| a.present)
    }

    /// Whether the junction has an arm in `approach`'s slot.
    pub fn has(&self, approach: Approach) -> bool {
        self.arms[approach.index()].present
    }

    /// Whether a vehicle can go from `from` along `route` (both arms exist).
    pub fn has_route(&self, from: Approach, route: super::Route) -> bool {
        self.has(from) && self.has(route.exit(from))
    }

    /// The map frame positions are in, if not the junction frame.
    pub fn map_frame(&self) -> Option<&MapFrame> {
        self.map_frame.as_ref()
    }

    /// Whether `p` lies inside the box (or on its edge).
    pub fn in_box(&self, p: (f64, f64)) -> bool {
        let poly = &self.box_polygon;
        let n = poly.len();
        let mut inside = false;
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            // On the edge counts as inside.
            let cross = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
            let within = (p.0 - a.0) * (p.0 - b.0) <= 1e-9 && (p.1 - a.1) * (p.1 - b.1) <= 1e-9;
            if cross.abs() <= 1e-9 && within {
                return true;
            }
            if (a.1 > p.1) != (b.1 > p.1) && p.0 < a.0 + (p.1 - a.1) * (b.0 - a.0) / (b.1 - a.1) {
                inside = !inside;
            }
        }
        inside
    }

    /// The box's corners, counter-clockwise.
    pub fn box_polygon(&self) -> &[(f64, f64)] {
        &self.box_polygon
    }

    /// How far from the centre the junction reaches: the farthest stop line.
    pub fn extent(&self) -> f64 {
        self.arms().map(|a| a.stop_line).fold(0.0, f64::max)
    }
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let arms: Vec<String> = self.arms().map(|a| format!("{:?}", a.approach)).collect();
        write!(
            f,
            "{}-arm junction ({}), {:?}-hand traffic",
            arms.len(),
            arms.join(", "),
            self.traffic
        )
    }
}

impl Serialize for Layout {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.spec.serialize(s)
    }
}

impl<'de> Deserialize<'de> for Layout {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let spec = JunctionSpec::deserialize(d)?;
        Layout::new(&spec).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builtin_junction_is_the_papers() {
        let l = Layout::default();
        assert!(l.is_builtin());
        for a in Approach::ALL {
            let arm = l.arm(a);
            assert!(arm.present);
            assert_eq!(arm.box_edge, 3.5, "{a:?}");
            assert_eq!(arm.crosswalk, Some((3.5, 6.5)));
            assert_eq!(arm.stop_line, 7.5);
            assert_eq!(arm.crossing_length(), 9.0);
        }
        assert_eq!(l.arm(Approach::North).out, (0.0, 1.0));
        // Traffic heading south keeps right: its lane is west of the axis.
        assert_eq!(l.arm(Approach::North).inbound_side, (-1.0, 0.0));
        assert!(l.in_box((3.4, -3.4)) && !l.in_box((3.6, 0.0)));
    }

    fn arm(a: Approach, heading: f64) -> ArmSpec {
        ArmSpec {
            heading_deg: Some(heading),
            ..ArmSpec::new(a)
        }
    }

    #[test]
    fn a_t_junction_has_no_routes_into_its_missing_arm() {
        let spec = JunctionSpec {
            arms: Some(vec![
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::East),
                ArmSpec::new(Approach::South),
            ]),
            ..Default::default()
        };
        let l = Layout::new(&spec).unwrap();
        assert!(!l.has(Approach::West) && !l.is_builtin());
        use super::super::Route::*;
        assert!(l.has_route(Approach::South, Straight));
        assert!(
            !l.has_route(Approach::South, Left),
            "left from the south is west"
        );
        assert!(!l.has_route(Approach::East, Straight));
        assert!(!l.has_route(Approach::West, Right));
        // The stem's mouth is the through road's half-width away.
        assert_eq!(l.arm(Approach::East).box_edge, 3.5);
        assert_eq!(l.arm(Approach::North).box_edge, 3.5);
    }

    #[test]
    fn a_skewed_arm_pushes_the_box_out() {
        let spec = JunctionSpec {
            arms: Some(vec![
                arm(Approach::North, 90.0),
                arm(Approach::East, 30.0),
                arm(Approach::South, 270.0),
                arm(Approach::West, 180.0),
            ]),
            ..Default::default()
        };
        let l = Layout::new(&spec).unwrap();
        // Roads 60° apart meet (3.5 + 3.5 cos 60°) / sin 60° ≈ 6.06 m out.
        let e = l.arm(Approach::North).box_edge;
        assert!((e - 5.25 / 60f64.to_radians().sin()).abs() < 1e-9, "{e}");
        assert!(l.arm(Approach::North).stop_line > e + 3.0);
        assert!(l.in_box((1.0, 1.0)));
    }

    #[test]
    fn bad_descriptions_name_the_field() {
        let bad = |spec: JunctionSpec, needle: &str| {
            let e = Layout::new(&spec).unwrap_err().to_string();
            assert!(e.contains(needle), "{e} lacks {needle}");
        };
        let with = |arms: Vec<ArmSpec>| JunctionSpec {
            arms: Some(arms),
            ..Default::default()
        };
        bad(
            with(vec![
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::South),
            ]),
            "3 or 4 arms",
        );
        bad(
            with(vec![
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::South),
            ]),
            "arms[1].approach",
        );
        bad(
            with(vec![
                arm(Approach::North, 90.0),
                arm(Approach::East, 100.0),
                ArmSpec::new(Approach::South),
            ]),
            "arms[1].heading_deg",
        );
        bad(
            with(vec![
                arm(Approach::North, f64::NAN),
                ArmSpec::new(Approach::East),
                ArmSpec::new(Approach::South),
            ]),
            "arms[0].heading_deg",
        );
        let mut lanes = ArmSpec::new(Approach::East);
        lanes.lanes_in = Some(9);
        bad(
            with(vec![
                ArmSpec::new(Approach::North),
                lanes,
                ArmSpec::new(Approach::South),
            ]),
            "arms[1].lanes_in",
        );
        let mut line = ArmSpec::new(Approach::South);
        line.stop_line_m = Some(4.0);
        bad(
            with(vec![
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::East),
                line,
            ]),
            "arms[2].stop_line_m",
        );
        let mut walk = ArmSpec::new(Approach::South);
        walk.crosswalk_m = Some([2.0, 5.0]);
        bad(
            with(vec![
                ArmSpec::new(Approach::North),
                ArmSpec::new(Approach::East),
                walk,
            ]),
            "inside the box",
        );
        bad(
            JunctionSpec {
                map_frame: Some(MapFrame {
                    x: f64::INFINITY,
                    y: 0.0,
                    yaw_deg: 0.0,
                }),
                ..Default::default()
            },
            "map_frame.x",
        );
    }

    #[test]
    fn a_map_frame_point_comes_into_the_junction_frame() {
        let m = MapFrame {
            x: 100.0,
            y: 50.0,
            yaw_deg: 90.0,
        };
        // The junction's x axis points along the map's y: a point 10 m map-north of the
        // centre is 10 m junction-east.
        let (x, y) = m.to_junction((100.0, 60.0));
        assert!((x - 10.0).abs() < 1e-9 && y.abs() < 1e-9);
        let (vx, vy) = m.vector_to_junction((0.0, 5.0));
        assert!((vx - 5.0).abs() < 1e-9 && vy.abs() < 1e-9);
    }

    #[test]
    fn left_hand_traffic_puts_the_inbound_lanes_on_the_left() {
        let l = Layout::new(&JunctionSpec {
            traffic: Some(TrafficSide::Left),
            ..Default::default()
        })
        .unwrap();
        // Traffic heading south keeps left: its lane is east of the axis.
        assert_eq!(l.arm(Approach::North).inbound_side, (1.0, 0.0));
        assert_eq!(l.arm(Approach::North).box_edge, 3.5);
    }
}
