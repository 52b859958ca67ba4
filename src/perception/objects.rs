//! Tracked objects to the POMDP observation: the perception stage every object list goes
//! through, whether it comes from an upstream stack in a frame or from our own fusion
//! ([`crate::fusion::SensorFusion`]).
//!
//! Each vehicle is placed on the intersection's map (an approach's inbound lane, the box,
//! or a road's outbound lane) and remembered by track id, so that a vehicle keeps its
//! approach once it has entered the box. From the map position follow its zone; from its
//! speed whether it moves; from its speed between frames whether it brakes for its line;
//! from the first frame it stood at its line (or passed it) its arrival step, and from that
//! its order against the ego's. Pedestrians count on a crosswalk when they stand inside
//! its band. What the list says it could not see stays marked as occluded; a frame with no
//! object list is a dropout.

use crate::intersection::zones::{CLEARED, FAR, approaching};
use crate::intersection::{
    ARRIVAL_ZONE, Approach, IntersectionMap, Layout, Location, STOPPED_SPEED,
};
use crate::pomdp::right_of_way::{
    Agent, CrosswalkView, Cue, Order, RowModel, RowObservation, VEHICLE_SLOTS, VehicleView,
};
use crate::sensors::{
    EgoState, Frame, ObjectClass, ObjectList, RoadSurface, TrackedObject, TurnSignal,
};
use std::collections::HashMap;

/// What the stage remembers of one vehicle track.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TrackMemory {
    approach: Approach,
    last_time: f64,
    last_speed: f64,
    arrival: Option<u8>,
}

/// What the stage remembers of the ego.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct EgoMemory {
    stopped_once: bool,
    arrival: Option<u8>,
}

/// The perception stage of one session.
#[derive(Clone, Debug)]
pub struct ObjectPerception {
    map: IntersectionMap,
    step_seconds: f64,
    tracks: HashMap<u64, TrackMemory>,
    ego: EgoMemory,
}

/// Braking harder than this (m/s²) while approaching counts as decelerating.
const BRAKING: f64 = -0.5;

fn arrived(location: Location, moving: bool) -> bool {
    match location {
        Location::Inbound { s, .. } => s >= 0.0 || (s > -ARRIVAL_ZONE && !moving),
        Location::Box | Location::Outbound { .. } => true,
        Location::Off => false,
    }
}

impl ObjectPerception {
    /// The stage for `layout`, with decisions every `step_seconds`.
    pub fn new(layout: &Layout, step_seconds: f64) -> Self {
        ObjectPerception {
            map: IntersectionMap::new(layout),
            step_seconds: if step_seconds.is_finite() && step_seconds > 0.0 {
                step_seconds
            } else {
                1.0
            },
            tracks: HashMap::new(),
            ego: EgoMemory::default(),
        }
    }

    /// Vehicle tracks remembered.
    pub fn tracks(&self) -> usize {
        self.tracks.len()
    }

    fn step_of(&self, t: f64) -> u8 {
        (t / self.step_seconds + 1e-9).floor().clamp(0.0, 250.0) as u8
    }

    /// The observation of a (validated) frame's upstream object list for the session
    /// `model` describes.
    pub fn observe(&mut self, frame: &Frame, model: &RowModel) -> RowObservation {
        self.observe_list(frame.timestamp_s, &frame.ego, frame.objects.as_ref(), model)
    }

    /// The observation at time `t` of an object list (`None`: the frame carried no data),
    /// with the ego's odometry `ego`.
    pub fn observe_list(
        &mut self,
        t: f64,
        ego: &EgoState,
        list: Option<&ObjectList>,
        model: &RowModel,
    ) -> RowObservation {
        let step = self.step_of(t);
        let ego = self.observe_ego(step, ego, model);
        let Some(list) = list else {
            return RowObservation {
                ego,
                vehicles: [VehicleView::Occluded; VEHICLE_SLOTS],
                crosswalks: [CrosswalkView::Occluded; 2],
                slippery_hint: false,
                dropout: true,
            };
        };
        RowObservation {
            ego,
            vehicles: self.observe_vehicles(t, step, list, model),
            crosswalks: self.observe_crosswalks(list, model),
            slippery_hint: list.road_surface == RoadSurface::Slippery,
            dropout: false,
        }
    }

    /// The ego's agent state at decision step `step`, remembering its stop at the line and
    /// its arrival.
    fn observe_ego(&mut self, step: u8, ego: &EgoState, model: &RowModel) -> Agent {
        let location = self.map.locate((ego.x, ego.y));
        let moving = ego.speed >= STOPPED_SPEED;
        if let Location::Inbound { s, approach } = location
            && approach == model.context.ego_approach
            && s > -ARRIVAL_ZONE
            && s <= 0.5
            && !moving
        {
            self.ego.stopped_once = true;
        }
        if self.ego.arrival.is_none() && arrived(location, moving) {
            self.ego.arrival = Some(step);
        }
        Agent {
            zone: self.map.zone(location).unwrap_or(FAR),
            moving,
            stopped_once: self.ego.stopped_once,
            arrival: self.ego.arrival,
        }
    }

    /// The view of each other approach: its vehicle farthest along and not yet cleared,
    /// occluded where the list says it could not see, else absent.
    fn observe_vehicles(
        &mut self,
        t: f64,
        step: u8,
        list: &ObjectList,
        model: &RowModel,
    ) -> [VehicleView; VEHICLE_SLOTS] {
        let mut best: [Option<(f64, VehicleView)>; VEHICLE_SLOTS] = [None; VEHICLE_SLOTS];
        for o in list
            .objects
            .iter()
            .filter(|o| o.class == ObjectClass::Vehicle)
        {
            if let Some((slot, progress, view)) = self.vehicle_view(o, t, step, model)
                && best[slot].is_none_or(|(p, _)| progress > p)
            {
                best[slot] = Some((progress, view));
            }
        }
        let mut vehicles = [VehicleView::Absent; VEHICLE_SLOTS];
        for (k, v) in vehicles.iter_mut().enumerate() {
            *v = match best[k] {
                Some((_, view)) => view,
                None if list.occluded_approaches.contains(&model.slot_approach(k)) => {
                    VehicleView::Occluded
                }
                None => VehicleView::Absent,
            };
        }
        vehicles
    }

    /// One vehicle's slot, how far along it is, and its view; its track's memory (approach,
    /// speed, arrival) is updated. `None` for the ego's approach, off the map, or cleared.
    fn vehicle_view(
        &mut self,
        o: &TrackedObject,
        t: f64,
        step: u8,
        model: &RowModel,
    ) -> Option<(usize, f64, VehicleView)> {
        let location = self.map.locate((o.x, o.y));
        let approach = match (location, self.tracks.get(&o.id)) {
            (Location::Inbound { approach, .. }, _) => approach,
            (_, Some(m)) => m.approach,
            _ => return None,
        };
        if approach == model.context.ego_approach {
            return None;
        }
        let slot = model.slot_of(approach)?;
        let speed = o.speed();
        let moving = speed >= STOPPED_SPEED;
        let memory = self.tracks.entry(o.id).or_insert(TrackMemory {
            approach,
            last_time: t,
            last_speed: speed,
            arrival: None,
        });
        let dt = t - memory.last_time;
        let accel = if dt > 1e-6 {
            (speed - memory.last_speed) / dt
        } else {
            0.0
        };
        memory.last_time = t;
        memory.last_speed = speed;
        if memory.arrival.is_none() && arrived(location, moving) {
            memory.arrival = Some(step);
        }
        let arrival = memory.arrival;
        let zone = self.map.zone(location).filter(|z| *z != CLEARED)?;
        let (progress, approaching) = match location {
            Location::Inbound { s, .. } => (s, moving && approaching(s)),
            Location::Box => (100.0, false),
            Location::Outbound { d, .. } => (200.0 + d, false),
            Location::Off => return None,
        };
        let view = VehicleView::Seen {
            zone,
            moving,
            decelerating: approaching && accel < BRAKING,
            cue: match o.turn_signal {
                TurnSignal::Left => Cue::Left,
                TurnSignal::Right => Cue::Right,
                TurnSignal::Off | TurnSignal::Unknown => Cue::None,
            },
            order: Order::between(arrival, self.ego.arrival),
        };
        Some((slot, progress, view))
    }

    /// The ego's entry and exit crosswalks: occupied by a pedestrian or cyclist in the
    /// band, occluded where the list could not see, else clear.
    fn observe_crosswalks(&self, list: &ObjectList, model: &RowModel) -> [CrosswalkView; 2] {
        let roads = [
            model.context.ego_approach,
            model.context.ego_route.exit(model.context.ego_approach),
        ];
        roads.map(|road| {
            let occupied = list.objects.iter().any(|o| {
                matches!(o.class, ObjectClass::Pedestrian | ObjectClass::Cyclist)
                    && self.map.on_crosswalk((o.x, o.y), road)
            });
            if occupied {
                CrosswalkView::Occupied
            } else if list.occluded_crosswalks.contains(&road) {
                CrosswalkView::Occluded
            } else {
                CrosswalkView::Clear
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Path, Route};

    #[test]
    fn the_map_agrees_with_the_paths() {
        let layout = Layout::default();
        let map = IntersectionMap::new(&layout);
        for from in Approach::ALL {
            for route in Route::ALL {
                let path = Path::new(&layout, from, route);
                let mut s = -40.0;
                while s < path.end + 3.0 {
                    let p = path.position(s);
                    let want = crate::intersection::zone_of(s, &path);
                    let got = map.zone(map.locate(p)).expect("on the map");
                    // Within a step of the zone boundaries the two may differ by one zone.
                    let edge = [-16.0, -8.0, -1.5, 0.0, path.box_exit, path.end]
                        .iter()
                        .any(|b| (s - b).abs() < 0.6);
                    assert!(
                        got == want || edge,
                        "{from:?} {route:?} s={s}: map {got}, path {want}"
                    );
                    s += 0.25;
                }
            }
        }
    }
}
