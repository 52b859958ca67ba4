//! The gRPC layer: `rowguard.v1.DecisionService` over the core. It translates messages and
//! errors, nothing else.

use super::api::{
    ActionValueOut, Backlog, BeliefSummary, CreateSession, DecisionOut, IntersectionContext,
    PlannerInfo, RoadUserIntent, SessionInfo, SessionSettings,
};
use super::clients::Caller;
use super::core::DecisionService;
use super::error::ServiceError;
use super::proto as pb;
use super::recording::StepRecord;
use super::routing::{self, SESSION_HEADER};
use crate::intersection::{
    Approach, ArmControl, ArmSpec, Control, JunctionSpec, MapFrame, Route, TrafficSide,
};
use crate::pipeline::{DecisionRule, Explanation, PlannerKind};
use crate::pomdp::right_of_way::RowAction;
use crate::safety::SafetySettings;
use crate::sensors::{
    CameraBox, CameraFrame, EgoReference, EgoState, EgoVehicle, Frame, LidarBatch, ObjectClass,
    ObjectList, PointField, PointFieldType, RoadSurface, TrackedObject, TurnSignal,
};
use std::pin::Pin;
use std::sync::Arc;
use tokio::sync::{mpsc, watch};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

/// The status of a core error.
pub fn status_of(e: &ServiceError) -> Status {
    match e {
        ServiceError::InvalidArgument(m) => Status::invalid_argument(m.clone()),
        ServiceError::NotFound(_) => Status::not_found(e.to_string()),
        ServiceError::AlreadyExists(_) => Status::already_exists(e.to_string()),
        ServiceError::Superseded(_) => Status::aborted(e.to_string()),
        ServiceError::ResourceExhausted(m) | ServiceError::TooLarge(m) => {
            Status::resource_exhausted(m.clone())
        }
        ServiceError::RateLimited { .. } => Status::resource_exhausted(e.to_string()),
        ServiceError::Timeout(_) => Status::deadline_exceeded(e.to_string()),
        ServiceError::Unavailable => Status::unavailable(e.to_string()),
        ServiceError::Internal(m) => Status::internal(m.clone()),
    }
}

fn invalid(field: &str, what: impl std::fmt::Display) -> Status {
    Status::invalid_argument(format!("{field}: {what}"))
}

fn planner_from(v: i32, field: &str) -> Result<PlannerKind, Status> {
    match pb::Planner::try_from(v) {
        Ok(pb::Planner::Fsm) => Ok(PlannerKind::Fsm),
        Ok(pb::Planner::Qmdp) => Ok(PlannerKind::Qmdp),
        Ok(pb::Planner::Pomcp) => Ok(PlannerKind::Pomcp),
        Ok(pb::Planner::Despot) => Ok(PlannerKind::Despot),
        Ok(pb::Planner::Unspecified) => Err(invalid(field, "unspecified planner")),
        Err(_) => Err(invalid(field, format!("unknown planner {v}"))),
    }
}

fn planner_to(k: PlannerKind) -> pb::Planner {
    match k {
        PlannerKind::Fsm => pb::Planner::Fsm,
        PlannerKind::Qmdp => pb::Planner::Qmdp,
        PlannerKind::Pomcp => pb::Planner::Pomcp,
        PlannerKind::Despot => pb::Planner::Despot,
    }
}

fn approach_from(v: i32, field: &str) -> Result<Approach, Status> {
    match pb::Approach::try_from(v) {
        Ok(pb::Approach::North) => Ok(Approach::North),
        Ok(pb::Approach::East) => Ok(Approach::East),
        Ok(pb::Approach::South) => Ok(Approach::South),
        Ok(pb::Approach::West) => Ok(Approach::West),
        Ok(pb::Approach::Unspecified) => Err(invalid(field, "unspecified approach")),
        Err(_) => Err(invalid(field, format!("unknown approach {v}"))),
    }
}

fn approach_to(a: Approach) -> i32 {
    (match a {
        Approach::North => pb::Approach::North,
        Approach::East => pb::Approach::East,
        Approach::South => pb::Approach::South,
        Approach::West => pb::Approach::West,
    }) as i32
}

fn action_to(a: RowAction) -> i32 {
    (match a {
        RowAction::Stop => pb::Action::Stop,
        RowAction::Yield => pb::Action::Yield,
        RowAction::Go => pb::Action::Go,
    }) as i32
}

fn context_from(c: Option<pb::IntersectionContext>) -> Result<IntersectionContext, Status> {
    let c = c.ok_or_else(|| invalid("context", "missing"))?;
    Ok(IntersectionContext {
        control: match pb::Control::try_from(c.control) {
            Ok(pb::Control::Uncontrolled) => Control::Uncontrolled,
            Ok(pb::Control::AllWayStop) => Control::AllWayStop,
            Ok(pb::Control::RightBeforeLeft) => Control::RightBeforeLeft,
            Ok(pb::Control::PriorityNorthSouth) => Control::PriorityNorthSouth,
            Ok(pb::Control::PriorityEastWest) => Control::PriorityEastWest,
            _ => {
                return Err(invalid(
                    "context.control",
                    format!("unknown control {}", c.control),
                ));
            }
        },
        ego_approach: approach_from(c.ego_approach, "context.ego_approach")?,
        ego_route: match pb::Route::try_from(c.ego_route) {
            Ok(pb::Route::Straight) => Route::Straight,
            Ok(pb::Route::Left) => Route::Left,
            Ok(pb::Route::Right) => Route::Right,
            _ => {
                return Err(invalid(
                    "context.ego_route",
                    format!("unknown route {}", c.ego_route),
                ));
            }
        },
        ego_vehicle: ego_vehicle_from(c.ego_vehicle)?,
        junction: junction_from(c.junction)?,
    })
}

/// The junction from the wire: unset fields take their defaults.
fn junction_from(j: Option<pb::Junction>) -> Result<JunctionSpec, Status> {
    let Some(j) = j else {
        return Ok(JunctionSpec::default());
    };
    let traffic = match pb::TrafficSide::try_from(j.traffic) {
        Ok(pb::TrafficSide::Unspecified) => None,
        Ok(pb::TrafficSide::Right) => Some(TrafficSide::Right),
        Ok(pb::TrafficSide::Left) => Some(TrafficSide::Left),
        Err(_) => {
            return Err(invalid(
                "context.junction.traffic",
                format!("unknown traffic side {}", j.traffic),
            ));
        }
    };
    let mut arms = Vec::with_capacity(j.arms.len());
    for (i, a) in j.arms.into_iter().enumerate() {
        let field = |name: &str| format!("context.junction.arms[{i}].{name}");
        let crosswalk_m = match a.crosswalk_m[..] {
            [] => None,
            [near, far] => Some([near, far]),
            _ => {
                return Err(invalid(
                    &field("crosswalk_m"),
                    format!("a band is [near, far], not {} numbers", a.crosswalk_m.len()),
                ));
            }
        };
        arms.push(ArmSpec {
            approach: approach_from(a.approach, &field("approach"))?,
            heading_deg: a.heading_deg,
            lanes_in: a.lanes_in,
            lanes_out: a.lanes_out,
            lane_width_in_m: a.lane_width_in_m,
            lane_width_out_m: a.lane_width_out_m,
            crosswalk_m,
            crosswalk: a.crosswalk,
            stop_line_m: a.stop_line_m,
            control: match pb::ArmControl::try_from(a.control) {
                Ok(pb::ArmControl::Unspecified) => None,
                Ok(pb::ArmControl::None) => Some(ArmControl::None),
                Ok(pb::ArmControl::Stop) => Some(ArmControl::Stop),
                Ok(pb::ArmControl::Yield) => Some(ArmControl::Yield),
                Ok(pb::ArmControl::Priority) => Some(ArmControl::Priority),
                Err(_) => {
                    return Err(invalid(
                        &field("control"),
                        format!("unknown arm control {}", a.control),
                    ));
                }
            },
        });
    }
    Ok(JunctionSpec {
        traffic,
        arms: (!arms.is_empty()).then_some(arms),
        map_frame: j.map_frame.map(|m| MapFrame {
            x: m.x,
            y: m.y,
            yaw_deg: m.yaw_deg,
        }),
    })
}

fn junction_to(j: &JunctionSpec) -> Option<pb::Junction> {
    if *j == JunctionSpec::default() {
        return None;
    }
    Some(pb::Junction {
        traffic: (match j.traffic {
            None => pb::TrafficSide::Unspecified,
            Some(TrafficSide::Right) => pb::TrafficSide::Right,
            Some(TrafficSide::Left) => pb::TrafficSide::Left,
        }) as i32,
        arms: j
            .arms
            .iter()
            .flatten()
            .map(|a| pb::Arm {
                approach: approach_to(a.approach),
                heading_deg: a.heading_deg,
                lanes_in: a.lanes_in,
                lanes_out: a.lanes_out,
                lane_width_in_m: a.lane_width_in_m,
                lane_width_out_m: a.lane_width_out_m,
                crosswalk_m: a.crosswalk_m.map(|b| b.to_vec()).unwrap_or_default(),
                crosswalk: a.crosswalk,
                stop_line_m: a.stop_line_m,
                control: (match a.control {
                    None => pb::ArmControl::Unspecified,
                    Some(ArmControl::None) => pb::ArmControl::None,
                    Some(ArmControl::Stop) => pb::ArmControl::Stop,
                    Some(ArmControl::Yield) => pb::ArmControl::Yield,
                    Some(ArmControl::Priority) => pb::ArmControl::Priority,
                }) as i32,
            })
            .collect(),
        map_frame: j.map_frame.map(|m| pb::MapFrame {
            x: m.x,
            y: m.y,
            yaw_deg: m.yaw_deg,
        }),
    })
}

/// The ego's body from the wire: unset, or a field at zero, takes the default.
fn ego_vehicle_from(v: Option<pb::EgoVehicle>) -> Result<EgoVehicle, Status> {
    let d = EgoVehicle::default();
    let Some(v) = v else { return Ok(d) };
    let or = |x: f64, default: f64| if x == 0.0 { default } else { x };
    Ok(EgoVehicle {
        length: or(v.length, d.length),
        width: or(v.width, d.width),
        reference: match pb::EgoReference::try_from(v.reference) {
            Ok(pb::EgoReference::Unspecified | pb::EgoReference::Centre) => EgoReference::Centre,
            Ok(pb::EgoReference::RearAxle) => EgoReference::RearAxle,
            Err(_) => {
                return Err(invalid(
                    "context.ego_vehicle.reference",
                    format!("unknown reference {}", v.reference),
                ));
            }
        },
        rear_overhang: or(v.rear_overhang, d.rear_overhang),
    })
}

fn ego_vehicle_to(v: &EgoVehicle) -> pb::EgoVehicle {
    pb::EgoVehicle {
        length: v.length,
        width: v.width,
        reference: (match v.reference {
            EgoReference::Centre => pb::EgoReference::Centre,
            EgoReference::RearAxle => pb::EgoReference::RearAxle,
        }) as i32,
        rear_overhang: v.rear_overhang,
    }
}

fn context_to(c: &IntersectionContext) -> pb::IntersectionContext {
    pb::IntersectionContext {
        control: (match c.control {
            Control::Uncontrolled => pb::Control::Uncontrolled,
            Control::AllWayStop => pb::Control::AllWayStop,
            Control::RightBeforeLeft => pb::Control::RightBeforeLeft,
            Control::PriorityNorthSouth => pb::Control::PriorityNorthSouth,
            Control::PriorityEastWest => pb::Control::PriorityEastWest,
        }) as i32,
        ego_approach: approach_to(c.ego_approach),
        ego_route: (match c.ego_route {
            Route::Straight => pb::Route::Straight,
            Route::Left => pb::Route::Left,
            Route::Right => pb::Route::Right,
        }) as i32,
        ego_vehicle: Some(ego_vehicle_to(&c.ego_vehicle)),
        junction: junction_to(&c.junction),
    }
}

/// Settings from the wire: zero means "the default".
fn settings_from(s: Option<pb::PlannerSettings>) -> SessionSettings {
    let s = s.unwrap_or_default();
    let nz = |v: u32| (v != 0).then_some(v);
    SessionSettings {
        seed: s.seed,
        particles: nz(s.particles),
        simulations: nz(s.simulations),
        max_depth: nz(s.max_depth),
        exploration: (s.exploration != 0.0).then_some(s.exploration),
        scenarios: nz(s.scenarios),
        deadline_ms: (s.deadline_ms != 0.0).then_some(s.deadline_ms),
        safety: s.safety.map(|p| SafetySettings {
            entry_margin_s: p.entry_margin_s,
            exit_margin_s: p.exit_margin_s,
            reaction_s: p.reaction_s,
            ego_accel: p.ego_accel,
            speed_limit: p.speed_limit,
            runner_threshold: p.runner_threshold,
        }),
        backlog: match pb::Backlog::try_from(s.backlog) {
            Ok(pb::Backlog::Queue) => Backlog::Queue,
            _ => Backlog::Latest,
        },
        record: s.record,
    }
}

fn settings_to(s: &SessionSettings) -> pb::PlannerSettings {
    pb::PlannerSettings {
        seed: s.seed,
        particles: s.particles.unwrap_or(0),
        simulations: s.simulations.unwrap_or(0),
        max_depth: s.max_depth.unwrap_or(0),
        exploration: s.exploration.unwrap_or(0.0),
        scenarios: s.scenarios.unwrap_or(0),
        deadline_ms: s.deadline_ms.unwrap_or(0.0),
        safety: s.safety.map(|p| pb::SafetySettings {
            entry_margin_s: p.entry_margin_s,
            exit_margin_s: p.exit_margin_s,
            reaction_s: p.reaction_s,
            ego_accel: p.ego_accel,
            speed_limit: p.speed_limit,
            runner_threshold: p.runner_threshold,
        }),
        backlog: match s.backlog {
            Backlog::Latest => pb::Backlog::Latest,
            Backlog::Queue => pb::Backlog::Queue,
        } as i32,
        record: s.record,
    }
}

fn class_from(v: i32, field: &str) -> Result<ObjectClass, Status> {
    match pb::ObjectClass::try_from(v) {
        Ok(pb::ObjectClass::Vehicle) => Ok(ObjectClass::Car),
        Ok(pb::ObjectClass::Pedestrian) => Ok(ObjectClass::Pedestrian),
        Ok(pb::ObjectClass::Cyclist) => Ok(ObjectClass::Bicycle),
        Ok(pb::ObjectClass::Truck) => Ok(ObjectClass::Truck),
        Ok(pb::ObjectClass::Bus) => Ok(ObjectClass::Bus),
        Ok(pb::ObjectClass::Motorcycle) => Ok(ObjectClass::Motorcycle),
        Ok(pb::ObjectClass::Unknown) => Ok(ObjectClass::Unknown),
        _ => Err(invalid(field, format!("unknown class {v}"))),
    }
}

fn signal_from(v: i32, field: &str) -> Result<TurnSignal, Status> {
    match pb::TurnSignal::try_from(v) {
        Ok(pb::TurnSignal::Unspecified) => Ok(TurnSignal::Unknown),
        Ok(pb::TurnSignal::Off) => Ok(TurnSignal::Off),
        Ok(pb::TurnSignal::Left) => Ok(TurnSignal::Left),
        Ok(pb::TurnSignal::Right) => Ok(TurnSignal::Right),
        Err(_) => Err(invalid(field, format!("unknown turn signal {v}"))),
    }
}

fn signal_to(s: TurnSignal) -> i32 {
    (match s {
        TurnSignal::Unknown => pb::TurnSignal::Unspecified,
        TurnSignal::Off => pb::TurnSignal::Off,
        TurnSignal::Left => pb::TurnSignal::Left,
        TurnSignal::Right => pb::TurnSignal::Right,
    }) as i32
}

fn surface_from(v: i32, field: &str) -> Result<RoadSurface, Status> {
    match pb::RoadSurface::try_from(v) {
        Ok(pb::RoadSurface::Unspecified) => Ok(RoadSurface::Unknown),
        Ok(pb::RoadSurface::Dry) => Ok(RoadSurface::Dry),
        Ok(pb::RoadSurface::Slippery) => Ok(RoadSurface::Slippery),
        Err(_) => Err(invalid(field, format!("unknown road surface {v}"))),
    }
}

fn surface_to(s: RoadSurface) -> i32 {
    (match s {
        RoadSurface::Unknown => pb::RoadSurface::Unspecified,
        RoadSurface::Dry => pb::RoadSurface::Dry,
        RoadSurface::Slippery => pb::RoadSurface::Slippery,
    }) as i32
}

/// An upstream object list from the wire.
fn object_list_from(list: pb::ObjectList) -> Result<ObjectList, Status> {
    let approaches = |values: &[i32], name: &str| {
        values
            .iter()
            .enumerate()
            .map(|(i, a)| approach_from(*a, &format!("frame.objects.{name}[{i}]")))
            .collect::<Result<Vec<_>, _>>()
    };
    Ok(ObjectList {
        objects: list
            .objects
            .into_iter()
            .enumerate()
            .map(|(i, o)| {
                let field = |n: &str| format!("frame.objects.objects[{i}].{n}");
                Ok(TrackedObject {
                    id: o.id,
                    class: class_from(o.object_class, &field("object_class"))?,
                    x: o.x,
                    y: o.y,
                    vx: o.vx,
                    vy: o.vy,
                    heading: o.heading,
                    covariance: o.covariance,
                    turn_signal: signal_from(o.turn_signal, &field("turn_signal"))?,
                    length: o.length,
                    width: o.width,
                    existence_probability: o.existence_probability,
                })
            })
            .collect::<Result<_, Status>>()?,
        occluded_approaches: approaches(&list.occluded_approaches, "occluded_approaches")?,
        occluded_crosswalks: approaches(&list.occluded_crosswalks, "occluded_crosswalks")?,
        road_surface: surface_from(list.road_surface, "frame.objects.road_surface")?,
    })
}

/// A frame from the wire; enum values are checked here, numbers by the core.
pub fn frame_from(f: pb::Frame) -> Result<Frame, Status> {
    let ego = f.ego.ok_or_else(|| invalid("frame.ego", "missing"))?;
    let objects = f.objects.map(object_list_from).transpose()?;
    let cameras = f
        .cameras
        .into_iter()
        .enumerate()
        .map(|(i, c)| {
            Ok(CameraFrame {
                camera_id: c.camera_id,
                width: c.width,
                height: c.height,
                intrinsics: c.intrinsics,
                extrinsics: c.extrinsics,
                boxes: c
                    .boxes
                    .into_iter()
                    .enumerate()
                    .map(|(j, b)| {
                        Ok(CameraBox {
                            class: class_from(
                                b.object_class,
                                &format!("frame.cameras[{i}].boxes[{j}].object_class"),
                            )?,
                            score: b.score,
                            x_min: b.x_min,
                            y_min: b.y_min,
                            x_max: b.x_max,
                            y_max: b.y_max,
                            turn_signal: signal_from(
                                b.turn_signal,
                                &format!("frame.cameras[{i}].boxes[{j}].turn_signal"),
                            )?,
                        })
                    })
                    .collect::<Result<_, Status>>()?,
            })
        })
        .collect::<Result<_, Status>>()?;
    let lidar = f
        .lidar
        .into_iter()
        .enumerate()
        .map(|(i, l)| {
            Ok(LidarBatch {
                sensor_id: l.sensor_id,
                fields: l
                    .fields
                    .into_iter()
                    .enumerate()
                    .map(|(j, p)| match pb::PointFieldType::try_from(p.datatype) {
                        Ok(pb::PointFieldType::Float32) => Ok(PointField {
                            name: p.name,
                            offset: p.offset,
                            datatype: PointFieldType::Float32,
                        }),
                        _ => Err(invalid(
                            &format!("frame.lidar[{i}].fields[{j}].datatype"),
                            format!("unsupported point field type {}; only FLOAT32", p.datatype),
                        )),
                    })
                    .collect::<Result<_, Status>>()?,
                point_step: l.point_step,
                point_count: l.point_count,
                data: l.data.to_vec(),
            })
        })
        .collect::<Result<_, Status>>()?;
    Ok(Frame {
        timestamp_s: f.timestamp_s,
        ego: EgoState {
            x: ego.x,
            y: ego.y,
            speed: ego.speed,
            heading: ego.heading,
        },
        objects,
        cameras,
        lidar,
        road_surface: surface_from(f.road_surface, "frame.road_surface")?,
    })
}

fn intent_to(i: &RoadUserIntent) -> pb::RoadUserIntent {
    pb::RoadUserIntent {
        approach: approach_to(i.approach),
        presence: i.presence,
        r#yield: i.yield_,
        proceed: i.proceed,
        turn_across: i.turn_across,
        track_id: i.track_id,
    }
}

fn intent_from(i: &pb::RoadUserIntent, field: &str) -> Result<RoadUserIntent, Status> {
    Ok(RoadUserIntent {
        approach: approach_from(i.approach, field)?,
        presence: i.presence,
        yield_: i.r#yield,
        proceed: i.proceed,
        turn_across: i.turn_across,
        track_id: i.track_id,
    })
}

/// The rules of an explanation and their wire values.
const DECISION_RULES: [(DecisionRule, pb::DecisionRule); 15] = [
    (DecisionRule::Clear, pb::DecisionRule::Clear),
    (DecisionRule::EgoInJunction, pb::DecisionRule::EgoInJunction),
    (
        DecisionRule::PedestrianOnCrosswalk,
        pb::DecisionRule::PedestrianOnCrosswalk,
    ),
    (DecisionRule::StopSign, pb::DecisionRule::StopSign),
    (
        DecisionRule::VehicleInJunction,
        pb::DecisionRule::VehicleInJunction,
    ),
    (
        DecisionRule::EarlierArrival,
        pb::DecisionRule::EarlierArrival,
    ),
    (
        DecisionRule::PrecedenceToTheRight,
        pb::DecisionRule::PrecedenceToTheRight,
    ),
    (
        DecisionRule::OncomingTraffic,
        pb::DecisionRule::OncomingTraffic,
    ),
    (DecisionRule::PriorityRoad, pb::DecisionRule::PriorityRoad),
    (DecisionRule::ApproachOrder, pb::DecisionRule::ApproachOrder),
    (DecisionRule::Occlusion, pb::DecisionRule::Occlusion),
    (
        DecisionRule::UncertainIntent,
        pb::DecisionRule::UncertainIntent,
    ),
    (DecisionRule::Caution, pb::DecisionRule::Caution),
    (DecisionRule::SafetyCheck, pb::DecisionRule::SafetyCheck),
    (DecisionRule::Fallback, pb::DecisionRule::Fallback),
];

fn explanation_to(e: &Explanation) -> pb::Explanation {
    let rule = DECISION_RULES
        .iter()
        .find(|(r, _)| *r == e.rule)
        .map_or(pb::DecisionRule::Unspecified, |(_, w)| *w);
    pb::Explanation {
        rule: rule as i32,
        track_id: e.track_id,
        approach: e.approach.map_or(0, approach_to),
        time_gap_s: e.time_gap_s,
        probability: e.probability,
        text: e.text.clone(),
    }
}

fn explanation_from(e: &pb::Explanation) -> Option<Explanation> {
    let rule = DECISION_RULES
        .iter()
        .find(|(_, w)| *w as i32 == e.rule)
        .map(|(r, _)| *r)?;
    Some(Explanation {
        rule,
        track_id: e.track_id,
        approach: approach_from(e.approach, "").ok(),
        time_gap_s: e.time_gap_s,
        probability: e.probability,
        text: e.text.clone(),
    })
}

/// A decision to the wire.
pub fn decision_to(d: &DecisionOut) -> pb::Decision {
    pb::Decision {
        frame_index: d.frame_index,
        action: action_to(d.action),
        confidence: d.confidence,
        action_values: d
            .action_values
            .iter()
            .map(|v: &ActionValueOut| pb::ActionValue {
                action: action_to(v.action),
                value: v.value,
                visits: v.visits,
            })
            .collect(),
        intents: d.intents.iter().map(intent_to).collect(),
        reason: d.reason.clone(),
        degraded: d.degraded,
        timings: Some(pb::StageTimings {
            validate_ms: d.timings.validate_ms,
            perception_ms: d.timings.perception_ms,
            belief_ms: d.timings.belief_ms,
            plan_ms: d.timings.plan_ms,
            total_ms: d.timings.total_ms,
        }),
        simulations: d.simulations,
        safety_override: d.safety_override,
        explanation: d.explanation.as_ref().map(explanation_to),
        safety: d.safety.as_ref().map(|s| pb::SafetyOverride {
            planner_action: action_to(s.planner_action),
            track_id: s.track_id,
            road_user: s.road_user.clone(),
            approach: s.approach.map_or(0, approach_to),
            conflict_area: s.conflict_area.clone(),
            time_gap_s: s.time_gap_s,
        }),
        frames_skipped: d.frames_skipped,
    }
}

fn belief_to(b: &BeliefSummary) -> pb::BeliefSummary {
    pb::BeliefSummary {
        particles: b.particles,
        effective_sample_size: b.effective_sample_size,
        slippery: b.slippery,
        road_users: b.road_users.iter().map(intent_to).collect(),
        last_action: action_to(b.last_action),
    }
}

/// A recording's step record on its protobuf channel.
pub(crate) fn step_to(s: &StepRecord) -> pb::RecordedStep {
    pb::RecordedStep {
        frame_index: s.frame_index,
        timestamp_s: s.timestamp_s,
        committed_fallback: s.committed_fallback,
        fallback: action_to(s.fallback),
        search_cut: s.search_cut,
        belief: s.belief.as_ref().map(belief_to),
    }
}

/// A step record read back from a recording; an error names the field it cannot use.
pub(crate) fn step_from(s: &pb::RecordedStep) -> Result<StepRecord, Status> {
    let fallback = action_from(s.fallback)
        .ok_or_else(|| invalid("fallback", format!("unknown action {}", s.fallback)))?;
    Ok(StepRecord {
        frame_index: s.frame_index,
        timestamp_s: s.timestamp_s,
        committed_fallback: s.committed_fallback,
        fallback,
        search_cut: s.search_cut,
        belief: s.belief.as_ref().map(belief_from).transpose()?,
    })
}

/// A belief summary from the wire, the inverse of [`belief_to`].
fn belief_from(b: &pb::BeliefSummary) -> Result<BeliefSummary, Status> {
    Ok(BeliefSummary {
        particles: b.particles,
        effective_sample_size: b.effective_sample_size,
        slippery: b.slippery,
        road_users: b
            .road_users
            .iter()
            .map(|i| intent_from(i, "belief.road_users.approach"))
            .collect::<Result<_, Status>>()?,
        last_action: action_from(b.last_action).ok_or_else(|| {
            invalid(
                "belief.last_action",
                format!("unknown action {}", b.last_action),
            )
        })?,
    })
}

fn session_to(s: &SessionInfo) -> pb::Session {
    pb::Session {
        session_id: s.session_id.clone(),
        planner: planner_to(s.planner) as i32,
        settings: Some(settings_to(&s.settings)),
        context: Some(context_to(&s.context)),
        frames: s.frames,
        last_timestamp_s: s.last_timestamp_s.unwrap_or(0.0),
        idle_s: s.idle_s,
        belief: s.belief.as_ref().map(belief_to),
    }
}

fn planner_info_to(p: &PlannerInfo) -> pb::PlannerInfo {
    pb::PlannerInfo {
        planner: planner_to(p.planner) as i32,
        name: p.planner.name().to_string(),
        description: p.description.clone(),
        defaults: Some(settings_to(&p.defaults)),
    }
}

/// The gRPC service over the core.
pub struct GrpcService {
    core: Arc<DecisionService>,
    shutdown: watch::Receiver<bool>,
    stream_buffer: usize,
}

/// The client a request comes from, as the authenticator found it (the anonymous client
/// where no authenticator runs, as in a service embedded without one).
fn caller_of<T>(request: &Request<T>) -> Caller {
    request
        .extensions()
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(Caller::anonymous)
}

/// The frame of a request, translated; a missing or untranslatable frame is counted as
/// an `invalid_argument` error, as the core counts its own rejections.
fn request_frame(core: &DecisionService, frame: Option<pb::Frame>) -> Result<Frame, Status> {
    frame
        .ok_or_else(|| invalid("frame", "missing"))
        .and_then(frame_from)
        .inspect_err(|_| core.metrics().error("invalid_argument"))
}

/// The routing key of `request`'s metadata ([`SESSION_HEADER`]), checked against the
/// `session_id` it names elsewhere where `named` gives it; a refusal is counted as the
/// core counts its own.
fn routed<'r, T>(
    core: &DecisionService,
    request: &'r Request<T>,
    named: Option<&str>,
) -> Result<Option<&'r str>, Status> {
    let values = request.metadata().get_all(SESSION_HEADER);
    routing::checked(
        values.iter().map(|v| v.as_encoded_bytes()),
        named.map(|id| ("session_id", id)),
    )
    .map_err(|e| refused(core, &e))
}

/// A caller's error found here, counted as the core counts its own.
fn refused(core: &DecisionService, e: &ServiceError) -> Status {
    core.metrics().error(e.code());
    status_of(e)
}

impl GrpcService {
    /// A gRPC layer over `core`; when `shutdown` turns true, open `Drive` streams finish the
    /// frame in flight and then close cleanly.
    pub fn new(core: Arc<DecisionService>, shutdown: watch::Receiver<bool>) -> Self {
        GrpcService {
            core,
            shutdown,
            stream_buffer: 16,
        }
    }
}

type DriveStream = Pin<Box<dyn Stream<Item = Result<pb::DriveResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::decision_service_server::DecisionService for GrpcService {
    async fn create_session(
        &self,
        request: Request<pb::CreateSessionRequest>,
    ) -> Result<Response<pb::CreateSessionResponse>, Status> {
        let caller = caller_of(&request);
        let body = routing::body_id(Some(&request.get_ref().session_id));
        let key = routed(&self.core, &request, body)?;
        let session_id = routing::chosen_id(key, body);
        let r = request.into_inner();
        let create = CreateSession {
            session_id,
            planner: planner_from(r.planner, "planner")?,
            settings: settings_from(r.settings),
            context: context_from(r.context)?,
        };
        let info = self
            .core
            .create_session(&caller, create)
            .await
            .map_err(|e| status_of(&e))?;
        Ok(Response::new(pb::CreateSessionResponse {
            session: Some(session_to(&info)),
        }))
    }

    async fn get_session(
        &self,
        request: Request<pb::GetSessionRequest>,
    ) -> Result<Response<pb::GetSessionResponse>, Status> {
        let caller = caller_of(&request);
        routed(&self.core, &request, Some(&request.get_ref().session_id))?;
        let id = request.into_inner().session_id;
        let info = self
            .core
            .get_session(&caller, &id)
            .map_err(|e| status_of(&e))?;
        Ok(Response::new(pb::GetSessionResponse {
            session: Some(session_to(&info)),
        }))
    }

    async fn close_session(
        &self,
        request: Request<pb::CloseSessionRequest>,
    ) -> Result<Response<pb::CloseSessionResponse>, Status> {
        let caller = caller_of(&request);
        routed(&self.core, &request, Some(&request.get_ref().session_id))?;
        let id = request.into_inner().session_id;
        let closed = self
            .core
            .close_session(&caller, &id)
            .map_err(|e| status_of(&e))?;
        Ok(Response::new(pb::CloseSessionResponse {
            frames: closed.frames,
        }))
    }

    async fn list_sessions(
        &self,
        request: Request<pb::ListSessionsRequest>,
    ) -> Result<Response<pb::ListSessionsResponse>, Status> {
        let caller = caller_of(&request);
        Ok(Response::new(pb::ListSessionsResponse {
            sessions: self
                .core
                .list_sessions(&caller)
                .iter()
                .map(session_to)
                .collect(),
        }))
    }

    type DriveStream = DriveStream;

    async fn drive(
        &self,
        request: Request<Streaming<pb::DriveRequest>>,
    ) -> Result<Response<Self::DriveStream>, Status> {
        let caller = caller_of(&request);
        let key = routed(&self.core, &request, None)?.map(str::to_string);
        let mut inbound = request.into_inner();
        let (tx, rx) = mpsc::channel(self.stream_buffer);
        let core = self.core.clone();
        let mut shutdown = self.shutdown.clone();
        tokio::spawn(async move {
            let mut session: Option<String> = None;
            // Whether frames that wait while one is decided are skipped (backlog latest).
            let mut latest = true;
            let mut ended = false;
            while !ended {
                let next = tokio::select! {
                    biased;
                    _ = shutdown.wait_for(|stop| *stop) => break,
                    m = inbound.message() => m,
                };
                let mut message = match next {
                    Ok(Some(m)) => m,
                    Ok(None) => break,
                    Err(status) => {
                        // The client went away or sent garbage; the session stays.
                        let _ = tx.send(Err(super::codec::caller_status(status))).await;
                        break;
                    }
                };
                let first = session.is_none();
                let id = match stream_session(&core, &mut session, key.as_deref(), &message) {
                    Ok(id) => id,
                    Err(status) => {
                        let _ = tx.send(Err(status)).await;
                        break;
                    }
                };
                if first {
                    latest = core
                        .backlog(&caller, &id)
                        .map_or(true, |b| b == Backlog::Latest);
                }
                // Latest frame wins: of the frames already here, only the newest is decided.
                let mut skipped = 0;
                let mut failed = None;
                if latest {
                    loop {
                        match ready_message(&mut inbound) {
                            None => break,
                            Some(Ok(None)) => {
                                ended = true;
                                break;
                            }
                            Some(Ok(Some(newer))) => {
                                match stream_session(&core, &mut session, key.as_deref(), &newer) {
                                    Ok(_) => {
                                        skipped += 1;
                                        message = newer;
                                    }
                                    Err(status) => {
                                        failed = Some(status);
                                        break;
                                    }
                                }
                            }
                            Some(Err(status)) => {
                                failed = Some(super::codec::caller_status(status));
                                break;
                            }
                        }
                    }
                }
                let reply = match request_frame(&core, message.frame) {
                    Ok(frame) => core
                        .decide_newest(&caller, &id, frame, skipped)
                        .await
                        .map(|d| pb::DriveResponse {
                            decision: Some(decision_to(&d)),
                        })
                        .map_err(|e| status_of(&e)),
                    Err(status) => Err(status),
                };
                let stop = reply.is_err();
                // A bounded channel: a slow reader stops us reading frames.
                if tx.send(reply).await.is_err() || stop {
                    break;
                }
                if let Some(status) = failed {
                    let _ = tx.send(Err(status)).await;
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn decide(
        &self,
        request: Request<pb::DecideRequest>,
    ) -> Result<Response<pb::DecideResponse>, Status> {
        let caller = caller_of(&request);
        routed(&self.core, &request, Some(&request.get_ref().session_id))?;
        let r = request.into_inner();
        let frame = request_frame(&self.core, r.frame)?;
        let d = self
            .core
            .decide(&caller, &r.session_id, frame)
            .await
            .map_err(|e| status_of(&e))?;
        Ok(Response::new(pb::DecideResponse {
            decision: Some(decision_to(&d)),
        }))
    }

    async fn list_planners(
        &self,
        _request: Request<pb::ListPlannersRequest>,
    ) -> Result<Response<pb::ListPlannersResponse>, Status> {
        Ok(Response::new(pb::ListPlannersResponse {
            planners: self.core.planners().iter().map(planner_info_to).collect(),
        }))
    }
}

/// The session a `Drive` message is for: the first message names it (and must agree with
/// the routing header), later ones may repeat it or leave it empty.
fn stream_session(
    core: &DecisionService,
    session: &mut Option<String>,
    key: Option<&str>,
    message: &pb::DriveRequest,
) -> Result<String, Status> {
    match (session.as_deref(), message.session_id.as_str()) {
        (None, "") => Err(invalid("session_id", "required in the first message")),
        (None, id) => {
            routing::agrees(key, id, "session_id").map_err(|e| refused(core, &e))?;
            *session = Some(id.to_string());
            Ok(id.to_string())
        }
        (Some(s), id) if id.is_empty() || id == s => Ok(s.to_string()),
        (Some(s), id) => Err(invalid(
            "session_id",
            format!("{id:?} differs from the stream's session {s:?}"),
        )),
    }
}

/// The next message of a stream if it is already here, without waiting for one.
fn ready_message(
    inbound: &mut Streaming<pb::DriveRequest>,
) -> Option<Result<Option<pb::DriveRequest>, Status>> {
    use tokio_stream::Stream;
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    match std::pin::Pin::new(inbound).poll_next(&mut cx) {
        std::task::Poll::Pending => None,
        std::task::Poll::Ready(None) => Some(Ok(None)),
        std::task::Poll::Ready(Some(m)) => Some(m.map(Some)),
    }
}

/// A frame to the wire (for clients: the load client and the tests).
pub fn frame_to(f: &Frame) -> pb::Frame {
    let class = |c: ObjectClass| {
        (match c {
            ObjectClass::Car => pb::ObjectClass::Vehicle,
            ObjectClass::Pedestrian => pb::ObjectClass::Pedestrian,
            ObjectClass::Bicycle => pb::ObjectClass::Cyclist,
            ObjectClass::Truck => pb::ObjectClass::Truck,
            ObjectClass::Bus => pb::ObjectClass::Bus,
            ObjectClass::Motorcycle => pb::ObjectClass::Motorcycle,
            ObjectClass::Unknown => pb::ObjectClass::Unknown,
        }) as i32
    };
    pb::Frame {
        timestamp_s: f.timestamp_s,
        ego: Some(pb::EgoState {
            x: f.ego.x,
            y: f.ego.y,
            speed: f.ego.speed,
            heading: f.ego.heading,
        }),
        objects: f.objects.as_ref().map(|l| pb::ObjectList {
            objects: l
                .objects
                .iter()
                .map(|o| pb::TrackedObject {
                    id: o.id,
                    object_class: class(o.class),
                    x: o.x,
                    y: o.y,
                    vx: o.vx,
                    vy: o.vy,
                    heading: o.heading,
                    covariance: o.covariance.clone(),
                    turn_signal: signal_to(o.turn_signal),
                    length: o.length,
                    width: o.width,
                    existence_probability: o.existence_probability,
                })
                .collect(),
            occluded_approaches: l
                .occluded_approaches
                .iter()
                .map(|a| approach_to(*a))
                .collect(),
            occluded_crosswalks: l
                .occluded_crosswalks
                .iter()
                .map(|a| approach_to(*a))
                .collect(),
            road_surface: surface_to(l.road_surface),
        }),
        cameras: f
            .cameras
            .iter()
            .map(|c| pb::CameraFrame {
                camera_id: c.camera_id.clone(),
                width: c.width,
                height: c.height,
                intrinsics: c.intrinsics.clone(),
                extrinsics: c.extrinsics.clone(),
                boxes: c
                    .boxes
                    .iter()
                    .map(|b| pb::CameraBox {
                        object_class: class(b.class),
                        score: b.score,
                        x_min: b.x_min,
                        y_min: b.y_min,
                        x_max: b.x_max,
                        y_max: b.y_max,
                        turn_signal: signal_to(b.turn_signal),
                    })
                    .collect(),
            })
            .collect(),
        lidar: f
            .lidar
            .iter()
            .map(|l| pb::LidarBatch {
                sensor_id: l.sensor_id.clone(),
                fields: l
                    .fields
                    .iter()
                    .map(|p| pb::PointField {
                        name: p.name.clone(),
                        offset: p.offset,
                        datatype: pb::PointFieldType::Float32 as i32,
                    })
                    .collect(),
                point_step: l.point_step,
                point_count: l.point_count,
                data: l.data.clone(),
            })
            .collect(),
        road_surface: surface_to(f.road_surface),
    }
}

/// A session request to the wire.
pub fn create_session_to(c: &CreateSession) -> pb::CreateSessionRequest {
    pb::CreateSessionRequest {
        session_id: c.session_id.clone().unwrap_or_default(),
        planner: planner_to(c.planner) as i32,
        settings: Some(settings_to(&c.settings)),
        context: Some(context_to(&c.context)),
    }
}

/// The action of a decision from the wire.
pub fn action_from(v: i32) -> Option<RowAction> {
    match pb::Action::try_from(v) {
        Ok(pb::Action::Stop) => Some(RowAction::Stop),
        Ok(pb::Action::Yield) => Some(RowAction::Yield),
        Ok(pb::Action::Go) => Some(RowAction::Go),
        _ => None,
    }
}

/// A decision from the wire (for clients); `None` if an enum value is unknown.
pub fn decision_from(d: &pb::Decision) -> Option<DecisionOut> {
    let approach = |v: i32| approach_from(v, "").ok();
    let t = d.timings.unwrap_or_default();
    Some(DecisionOut {
        frame_index: d.frame_index,
        action: action_from(d.action)?,
        confidence: d.confidence,
        action_values: d
            .action_values
            .iter()
            .map(|v| {
                Some(ActionValueOut {
                    action: action_from(v.action)?,
                    value: v.value,
                    visits: v.visits,
                })
            })
            .collect::<Option<_>>()?,
        intents: d
            .intents
            .iter()
            .map(|i| intent_from(i, "intents.approach").ok())
            .collect::<Option<_>>()?,
        reason: d.reason.clone(),
        degraded: d.degraded,
        timings: super::api::StageTimings {
            validate_ms: t.validate_ms,
            perception_ms: t.perception_ms,
            belief_ms: t.belief_ms,
            plan_ms: t.plan_ms,
            total_ms: t.total_ms,
        },
        simulations: d.simulations,
        safety_override: d.safety_override,
        safety: match &d.safety {
            Some(s) => Some(super::api::SafetyOverride {
                planner_action: action_from(s.planner_action)?,
                track_id: s.track_id,
                road_user: s.road_user.clone(),
                approach: approach(s.approach),
                conflict_area: s.conflict_area.clone(),
                time_gap_s: s.time_gap_s,
            }),
            None => None,
        },
        frames_skipped: d.frames_skipped,
        explanation: match &d.explanation {
            Some(e) => Some(explanation_from(e)?),
            None => None,
        },
    })
}
