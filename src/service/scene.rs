//! A session's scene as Foxglove draws it: `foxglove.SceneUpdate` messages in the junction
//! frame (x east, y north, metres, frame id `junction`).
//!
//! One update per decision: the ego and every listed road user as a box labelled with its
//! track id (and, for a vehicle the belief tracks, its predicted intent), and the
//! decision with its confidence and reason as text. The junction itself (road edges, lane
//! centre lines, stop lines, crosswalks, the box) is a fourth entity, sent with the first
//! update of a file or a live connection. The recorder and the live WebSocket server
//! build the same messages here.

use crate::intersection::{Layout, WireName};
use crate::sensors::{EgoState, EgoVehicle, Frame, ObjectClass, TrackedObject};
use crate::service::api::DecisionOut;
use foxglove::messages::{
    Color, CubePrimitive, Duration, LinePrimitive, Point3, Pose, Quaternion, SceneEntity,
    SceneUpdate, TextPrimitive, Timestamp, Vector3, line_primitive,
};
use std::fmt::Write as _;

/// The frame id every entity is in.
pub const FRAME_ID: &str = "junction";
/// How far out along each arm the roads are drawn, metres.
const ROAD_LENGTH: f64 = 40.0;

/// What a scene update shows of a frame: the ego and the road users listed.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneFrame {
    /// The frame's timestamp, seconds.
    pub timestamp_s: f64,
    /// The ego's odometry.
    pub ego: EgoState,
    /// The road users the frame lists (upstream objects; none for raw sensors alone).
    pub objects: Vec<TrackedObject>,
}

impl SceneFrame {
    /// What `frame` shows (the frame in the junction frame).
    pub fn of(frame: &Frame) -> Self {
        SceneFrame {
            timestamp_s: frame.timestamp_s,
            ego: frame.ego,
            objects: frame
                .objects
                .as_ref()
                .map(|l| l.objects.clone())
                .unwrap_or_default(),
        }
    }
}

/// Builds one session's scene updates.
#[derive(Clone, Debug)]
pub struct SceneBuilder {
    junction: Vec<LinePrimitive>,
    ego: EgoVehicle,
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn timestamp(s: f64) -> Timestamp {
    let s = if s.is_finite() { s.max(0.0) } else { 0.0 };
    let sec = s.floor().min(u32::MAX as f64) as u32;
    Timestamp::new_checked(sec, ((s - s.floor()) * 1e9) as u32).unwrap_or(Timestamp::MIN)
}

fn pose(x: f64, y: f64, z: f64, heading: f64) -> Pose {
    let h = if heading.is_finite() { heading } else { 0.0 };
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (h / 2.0).sin(),
            w: (h / 2.0).cos(),
        }),
    }
}

fn line(points: &[(f64, f64)], thickness: f64, color: Color, closed: bool) -> LinePrimitive {
    let kind = if closed {
        line_primitive::Type::LineLoop
    } else {
        line_primitive::Type::LineStrip
    };
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose(0.0, 0.0, 0.0, 0.0)),
        thickness,
        scale_invariant: false,
        points: points
            .iter()
            .map(|&(x, y)| Point3 { x, y, z: 0.0 })
            .collect(),
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn text(x: f64, y: f64, size: f64, words: String) -> TextPrimitive {
    TextPrimitive {
        pose: Some(pose(x, y, 2.5, 0.0)),
        billboard: true,
        font_size: size,
        scale_invariant: false,
        color: Some(rgba(0.1, 0.1, 0.1, 1.0)),
        text: words,
    }
}

fn cube(x: f64, y: f64, heading: f64, (length, width): (f64, f64), color: Color) -> CubePrimitive {
    CubePrimitive {
        pose: Some(pose(x, y, 0.75, heading)),
        size: Some(Vector3 {
            x: length,
            y: width,
            z: 1.5,
        }),
        color: Some(color),
    }
}

fn entity(id: &str, t: f64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(t)),
        frame_id: FRAME_ID.into(),
        id: id.into(),
        lifetime: Some(Duration::default()),
        frame_locked: false,
        ..SceneEntity::default()
    }
}

fn class_color(class: ObjectClass) -> Color {
    match class {
        ObjectClass::Pedestrian => rgba(0.95, 0.55, 0.1, 0.9),
        ObjectClass::Bicycle | ObjectClass::Motorcycle => rgba(0.6, 0.3, 0.8, 0.9),
        _ => rgba(0.2, 0.45, 0.85, 0.9),
    }
}

impl SceneBuilder {
    /// The scene of a session at the junction `layout` with the ego's body `ego`.
    pub fn new(layout: &Layout, ego: EgoVehicle) -> Self {
        let edge = rgba(0.35, 0.35, 0.35, 1.0);
        let mut junction = vec![line(layout.box_polygon(), 0.1, edge, true)];
        for m in layout.markings(ROAD_LENGTH) {
            for kerb in &m.kerbs {
                junction.push(line(kerb, 0.15, edge, false));
            }
            junction.push(line(&m.centre, 0.1, rgba(0.9, 0.75, 0.1, 1.0), false));
            for lane in &m.lane_lines {
                junction.push(line(lane, 0.05, rgba(0.6, 0.6, 0.6, 1.0), false));
            }
            if let Some(outline) = &m.crosswalk {
                junction.push(line(outline, 0.1, rgba(0.3, 0.65, 0.3, 1.0), true));
            }
            junction.push(line(&m.stop_line, 0.3, rgba(0.8, 0.2, 0.2, 1.0), false));
        }
        SceneBuilder { junction, ego }
    }

    /// The junction's entity at time `t`.
    pub fn junction(&self, t: f64) -> SceneEntity {
        SceneEntity {
            lines: self.junction.clone(),
            ..entity("junction", t)
        }
    }

    /// The update for `decision` on `frame`, with the junction when `with_junction`.
    pub fn update(
        &self,
        frame: &SceneFrame,
        decision: &DecisionOut,
        with_junction: bool,
    ) -> SceneUpdate {
        let t = frame.timestamp_s;
        let e = &frame.ego;
        // The body's centre from the reference point the odometry gives.
        let ahead = (self.ego.front_offset() - self.ego.rear_offset()) / 2.0;
        let (cx, cy) = (e.x + ahead * e.heading.cos(), e.y + ahead * e.heading.sin());
        let ego_color = match decision.action {
            crate::pomdp::right_of_way::RowAction::Go => rgba(0.2, 0.7, 0.3, 0.95),
            crate::pomdp::right_of_way::RowAction::Yield => rgba(0.95, 0.75, 0.1, 0.95),
            crate::pomdp::right_of_way::RowAction::Stop => rgba(0.85, 0.15, 0.15, 0.95),
        };
        let ego = SceneEntity {
            cubes: vec![cube(
                cx,
                cy,
                e.heading,
                (self.ego.length, self.ego.width),
                ego_color,
            )],
            texts: vec![text(cx, cy, 1.2, "ego".into())],
            ..entity("ego", t)
        };
        let mut users = entity("road_users", t);
        for o in &frame.objects {
            users
                .cubes
                .push(cube(o.x, o.y, o.heading, o.size(), class_color(o.class)));
            // One string written in place (the writer thread builds one per road user
            // per answer).
            let mut label = String::with_capacity(64);
            let _ = write!(label, "{} {:?}", o.id, o.class);
            label.make_ascii_lowercase();
            if let Some(i) = decision.intents.iter().find(|i| i.track_id == Some(o.id)) {
                let _ = write!(
                    label,
                    "\nyield {:.2} proceed {:.2} turn {:.2}",
                    i.yield_, i.proceed, i.turn_across
                );
            }
            users.texts.push(text(o.x, o.y, 1.0, label));
        }
        // The action and confidence, then what decided it (the reason less its opening,
        // which says the action and confidence again).
        let why = decision
            .explanation
            .as_ref()
            .map_or(decision.reason.as_str(), |x| x.text.as_str());
        let words = format!(
            "{} {:.2}\n{why}",
            decision.action.label(),
            decision.confidence
        );
        let said = SceneEntity {
            texts: vec![text(cx, cy - 6.0, 1.4, words)],
            metadata: decision
                .explanation
                .iter()
                .map(|x| foxglove::messages::KeyValuePair {
                    key: "rule".into(),
                    value: x.rule.wire_name(),
                })
                .collect(),
            ..entity("decision", t)
        };
        let mut entities = Vec::with_capacity(4);
        if with_junction {
            entities.push(self.junction(t));
        }
        entities.extend([ego, users, said]);
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}
