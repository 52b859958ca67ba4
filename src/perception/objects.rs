//! Tracked objects to the POMDP observation: the perception stage every object list goes
//! through, whether it comes from an upstream stack in a frame or from our own fusion
//! ([`crate::fusion::SensorFusion`]).
//!
//! Each vehicle is placed on the intersection's map (an approach's inbound lane, the box,
//! or a road's outbound lane) and remembered by track id, so that a vehicle keeps its
//! approach once it has entered the box. From the map position follow its zone; from its
//! speed whether it moves; from its speed between frames whether it brakes for its line;
//! from the first frame it stood at its line (or passed it) its arrival time, and from that
//! its order against the ego's (a tie within [`TIE_WINDOW`]). Pedestrians count on a crosswalk when they stand inside
//! its band. What the list says it could not see stays marked as occluded; a frame with no
//! object list is a dropout.

use crate::intersection::zones::{CLEARED, FAR, IN_BOX, LINE, approaching};
use crate::intersection::{
    ARRIVAL_ZONE, Approach, IntersectionMap, Layout, Location, PATIENCE_S, STOPPED_SPEED,
    TIE_WINDOW,
};
use crate::pomdp::right_of_way::{
    Agent, CrosswalkView, Cue, Order, RowModel, RowObservation, VEHICLE_SLOTS, VehicleView,
};
use crate::sensors::{
    EgoState, EgoVehicle, Frame, ObjectList, RoadSurface, TrackedObject, TurnSignal,
};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// Readings of the perception stage that are measured but not the default yet, for
/// research (docs/MODEL.md, "Arrival times between frames and standing through a turn").
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionSettings {
    /// Place each arrival between the two frames it fell between (where the front crossed
    /// the line, or came to rest), not at the later frame's time.
    pub interpolate_arrivals: bool,
    /// Read a vehicle that has held its line for the safety check's patience time, while
    /// the ego waited at its own and nobody was in the box or on a crosswalk, as letting
    /// the ego go: the FSM and the safety check no longer give it its turn.
    pub standing_yields: bool,
}

/// What the stage remembers of one vehicle track.
#[derive(Clone, Debug, PartialEq)]
struct TrackMemory {
    approach: Approach,
    /// Its frames over the last [`HISTORY_S`], oldest first.
    history: VecDeque<Sample>,
    /// When it arrived at its line, seconds.
    arrival: Option<f64>,
    /// Since when it has kept to its line (arrived, and not placed past
    /// [`STANDING_OVERRUN`] on two frames in a row since), seconds.
    held_since: Option<f64>,
    /// Whether its last frame placed its front past [`STANDING_OVERRUN`] (or in the box).
    past_line: bool,
    /// When it was last listed, seconds.
    last_seen: f64,
}

/// One frame of a body's motion: when, its speed, and where its front was on its inbound
/// lane (arc length; `None` past the lane, in the box or beyond).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    t: f64,
    speed: f64,
    s: Option<f64>,
}

/// A track not listed for this long is forgotten, seconds (its arrival time with it).
const TRACK_MEMORY_S: f64 = 30.0;

/// Most tracks a session remembers: past it the longest unseen go first, so that a
/// stream of new ids cannot grow the memory without bound.
pub const MAX_TRACKS: usize = 1024;

/// Braking is judged over about this long, seconds, whatever the frame rate: a speed
/// change over 0.1 s is mostly noise at 10 Hz.
const CUE_WINDOW_S: f64 = 1.0;

/// Whether a vehicle moves is judged over this long, seconds.
const MOTION_WINDOW_S: f64 = 0.5;

/// Whether a vehicle stands at its line is judged from how far it went over at least this
/// long, seconds: a tracker's velocity of a standing car is noisy (a fused track of a car
/// at rest often reads 1-3 m/s), its place much less so.
const STANDING_WINDOW_S: f64 = 1.5;

/// How long the frames of a track are remembered, seconds: the standing window's and two
/// cue windows' worth at any frame rate.
const HISTORY_S: f64 = 3.0;

/// Below this mean speed over [`STANDING_WINDOW_S`] a vehicle stands, m/s: a car pulling
/// away at 2 m/s² has gone 2.25 m after 1.5 s.
const STANDING_SPEED: f64 = 0.5;

/// An arrival is placed between two frames at most this far apart, seconds; after a
/// longer gap it is the later frame's time.
const ARRIVAL_INTERPOLATION_S: f64 = 2.0;

impl TrackMemory {
    /// Remembers a frame, first forgetting those more than [`HISTORY_S`] older than the
    /// last one: after a gap in a track's frames, the frames before the gap are kept for
    /// this one, so that the cue window spans the gap.
    fn remember(&mut self, sample: Sample) {
        if let Some(last) = self.history.back().map(|s| s.t) {
            while self
                .history
                .front()
                .is_some_and(|old| last - old.t > HISTORY_S + 1e-6)
            {
                self.history.pop_front();
            }
        }
        self.history.push_back(sample);
    }

    /// The frame before the latest, if any.
    fn previous(&self) -> Option<Sample> {
        self.history.iter().rev().nth(1).copied()
    }

    /// The latest remembered frame at least `age` seconds before `t` that `keep` accepts.
    fn latest_before(&self, t: f64, age: f64, keep: impl Fn(&Sample) -> bool) -> Option<Sample> {
        self.history
            .iter()
            .rev()
            .find(|old| t - old.t >= age - 0.05 && keep(old))
            .copied()
    }

    /// The acceleration over the last cue window up to the latest frame, at `t`: the
    /// change of the smoothed speed since the latest frame at least a window old (the
    /// oldest remembered if none is).
    fn accel(&self, t: f64) -> f64 {
        let reference = self
            .latest_before(t, CUE_WINDOW_S, |_| true)
            .or(self.history.front().copied());
        match reference {
            Some(old) if t - old.t > 1e-6 => {
                (self.smoothed_speed(t) - self.smoothed_speed(old.t)) / (t - old.t)
            }
            _ => 0.0,
        }
    }

    /// The mean speed of the frames of the [`MOTION_WINDOW_S`] up to `t` (the frame at `t`
    /// included): whether a vehicle moves, and how its speed changes, are read from it, so
    /// that one noisy frame at a high frame rate does not stop, start or brake it (at 1 Hz
    /// no earlier frame is that recent).
    fn smoothed_speed(&self, t: f64) -> f64 {
        let (sum, n) = self
            .history
            .iter()
            .filter(|old| old.t <= t + 1e-9 && t - old.t < MOTION_WINDOW_S)
            .fold((0.0, 0usize), |(sum, n), old| (sum + old.speed, n + 1));
        sum / n.max(1) as f64
    }

    /// Whether it stands at `t`, its front at arc length `s` of its inbound lane: from its
    /// progress since the latest place at least [`STANDING_WINDOW_S`] old, or, with none
    /// that old, from its smoothed speed.
    fn standing(&self, t: f64, s: f64) -> bool {
        let recent = |old: &Sample| old.s.is_some() && t - old.t <= HISTORY_S + 1e-6;
        match self.latest_before(t, STANDING_WINDOW_S, recent) {
            Some(Sample {
                t: seen,
                s: Some(then),
                ..
            }) => (s - then).abs() < STANDING_SPEED * (t - seen),
            _ => self.smoothed_speed(t) < STOPPED_SPEED,
        }
    }
}

/// What the stage remembers of the ego.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct EgoMemory {
    stopped_once: bool,
    /// When the ego arrived at its line, seconds.
    arrival: Option<f64>,
    /// Its last frame.
    last: Option<Sample>,
    /// Whether it stands at its line now.
    waiting: bool,
}

/// The perception stage of one session.
#[derive(Clone, Debug)]
pub struct ObjectPerception {
    map: IntersectionMap,
    step_seconds: f64,
    settings: PerceptionSettings,
    patience_s: f64,
    tracks: HashMap<u64, TrackMemory>,
    ego: EgoMemory,
    ego_body: EgoVehicle,
    seen: SeenTracks,
    /// The tracks the last observation read as letting the ego go.
    yielding: Vec<u64>,
}

/// Whose track the last observation read into each of its views: the vehicle it shows on
/// each other approach, and a pedestrian on each of the ego's crosswalks, by the track ids
/// the frame gave (the caller's, for an upstream object list).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeenTracks {
    /// Per vehicle slot of the observation.
    pub vehicles: [Option<u64>; VEHICLE_SLOTS],
    /// Per crosswalk of the observation (the ego's road's, then its exit road's).
    pub crosswalks: [Option<u64>; 2],
}

/// Walking towards the road faster than this (m/s), a person in a crosswalk's kerb margin
/// is crossing.
const KERB_STEPPING_OFF: f64 = 0.5;

/// A vehicle standing with its front up to this far past its stop line (metres) is
/// waiting at the line, not in the box: drivers stop a little over the line, and a fused
/// body's front is often placed a metre or so beyond where it is. Read as in the box, it
/// would be committed, and whoever must yield to it would wait for ever.
const STANDING_OVERRUN: f64 = ARRIVAL_ZONE;

/// Braking harder than this (m/s²) while approaching counts as decelerating.
const BRAKING: f64 = -0.5;

fn arrived(location: Location, moving: bool) -> bool {
    match location {
        Location::Inbound { s, .. } => s >= 0.0 || (s > -ARRIVAL_ZONE && !moving),
        Location::Box | Location::Outbound { .. } => true,
        Location::Off => false,
    }
}

/// When a body that has arrived by the frame `now` (and had not by the frame `before`)
/// reached its line, between the two frames: where its front crossed the line, or,
/// stopped short of it, when it came to rest braking evenly from its speed `before`.
/// Frames come once a decision interval, so the frame time alone would be up to an
/// interval late, and two arrivals 0.8 s apart could read a whole interval apart: no
/// longer a tie.
fn arrival_time(before: Option<Sample>, now: Sample) -> f64 {
    let Some(Sample {
        t: t0,
        speed: v0,
        s: Some(s0),
    }) = before
    else {
        return now.t;
    };
    let dt = now.t - t0;
    if !(dt > 0.0 && dt <= ARRIVAL_INTERPOLATION_S) {
        return now.t;
    }
    let after = match now.s {
        // Crossed the line.
        Some(s1) if s1 >= 0.0 && s0 < 0.0 => -s0 / (s1 - s0),
        // Stopped short of it: at rest after covering the distance at half its speed.
        Some(s1) if s1 > s0 && v0 > 0.0 => 2.0 * (s1 - s0) / v0,
        // Already standing where it stands now.
        Some(_) => 0.0,
        // In the box: the line is behind it.
        None if s0 < 0.0 && v0 > 0.0 => -s0 / v0,
        None => dt,
    };
    t0 + after.clamp(0.0, dt)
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
            settings: PerceptionSettings::default(),
            patience_s: PATIENCE_S,
            tracks: HashMap::new(),
            ego: EgoMemory::default(),
            ego_body: EgoVehicle::default(),
            seen: SeenTracks::default(),
            yielding: Vec::new(),
        }
    }

    /// The stage with `settings`; with [`PerceptionSettings::standing_yields`] it reads
    /// a vehicle as yielding its turn once it has held its line for `patience_s` while the
    /// ego waited at its own (the safety check's
    /// [`crate::safety::SafetyLimits::patience_s`]; a value that is not a positive number
    /// keeps the default).
    pub fn with_settings(mut self, settings: &PerceptionSettings, patience_s: f64) -> Self {
        self.settings = settings.clone();
        if patience_s.is_finite() && patience_s > 0.0 {
            self.patience_s = patience_s;
        }
        self
    }

    /// The stage for an ego of body `ego` (its size and the point its positions give).
    pub fn with_ego_vehicle(mut self, ego: EgoVehicle) -> Self {
        self.ego_body = ego;
        self
    }

    /// Where the ego's front is, from its position in `ego`.
    fn ego_front(&self, ego: &EgoState) -> Location {
        self.map
            .front_of((ego.x, ego.y), ego.heading, self.ego_body.front_offset())
    }

    /// The ego's zone, from its position and body alone (no memory of earlier frames).
    pub fn ego_zone(&self, ego: &EgoState) -> i8 {
        let at = self.map.locate((ego.x, ego.y));
        self.map
            .body_zone(self.ego_front(ego), at, self.ego_body.rear_offset())
            .unwrap_or(FAR)
    }

    /// When the vehicle of track `id` arrived at its line, seconds, if it has (and the
    /// stage has seen it).
    pub fn arrival_of(&self, id: u64) -> Option<f64> {
        self.tracks.get(&id).and_then(|t| t.arrival)
    }

    /// When the ego arrived at its line, seconds, if it has.
    pub fn ego_arrival(&self) -> Option<f64> {
        self.ego.arrival
    }

    /// Whose tracks the last observation shows, per view.
    pub fn seen_tracks(&self) -> &SeenTracks {
        &self.seen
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
        let ego = self.observe_ego(t, ego, model);
        self.seen = SeenTracks::default();
        self.yielding.clear();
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
            vehicles: self.observe_vehicles(t, list, model),
            crosswalks: self.observe_crosswalks(list, model),
            slippery_hint: list.road_surface == RoadSurface::Slippery,
            dropout: false,
        }
    }

    /// The ego's agent state at time `t`, remembering its stop at the line and its arrival
    /// (the model's state holds the arrival's decision step).
    fn observe_ego(&mut self, t: f64, ego: &EgoState, model: &RowModel) -> Agent {
        let location = self.ego_front(ego);
        let moving = ego.speed >= STOPPED_SPEED;
        if let Location::Inbound { s, approach } = location
            && approach == model.context.ego_approach
            && s > -ARRIVAL_ZONE
            && s <= 0.5
            && !moving
        {
            self.ego.stopped_once = true;
        }
        self.ego.waiting = matches!(location, Location::Inbound { s, approach }
            if approach == model.context.ego_approach && s > -ARRIVAL_ZONE && s < STANDING_OVERRUN)
            && !moving;
        let now = Sample {
            t,
            speed: ego.speed,
            s: match location {
                Location::Inbound { s, approach } if approach == model.context.ego_approach => {
                    Some(s)
                }
                _ => None,
            },
        };
        if self.ego.arrival.is_none() && arrived(location, moving) {
            self.ego.arrival = Some(if self.settings.interpolate_arrivals {
                arrival_time(self.ego.last, now)
            } else {
                t
            });
        }
        self.ego.last = Some(now);
        Agent {
            zone: self.ego_zone(ego),
            moving,
            stopped_once: self.ego.stopped_once,
            arrival: self.ego.arrival.map(|at| self.step_of(at)),
        }
    }

    /// The view of each other approach: its vehicle farthest along and not yet cleared,
    /// occluded where the list says it could not see, else absent.
    fn observe_vehicles(
        &mut self,
        t: f64,
        list: &ObjectList,
        model: &RowModel,
    ) -> [VehicleView; VEHICLE_SLOTS] {
        let mut best: [Option<(f64, VehicleView)>; VEHICLE_SLOTS] = [None; VEHICLE_SLOTS];
        for o in list.objects.iter().filter(|o| o.class.rides_the_lanes()) {
            if let Some((slot, progress, view)) = self.vehicle_view(o, t, model)
                && best[slot].is_none_or(|(p, _)| progress > p)
            {
                best[slot] = Some((progress, view));
                self.seen.vehicles[slot] = Some(o.id);
            }
        }
        self.forget_tracks(t);
        if self.settings.standing_yields {
            self.keep_yielding_where_quiet(&mut best, list);
        }
        let mut vehicles = [VehicleView::Absent; VEHICLE_SLOTS];
        for (k, v) in vehicles.iter_mut().enumerate() {
            *v = match best[k] {
                Some((_, view)) => view,
                None if list.occluded_approaches.contains(&model.slot_approach(k))
                    && model.layout().has(model.slot_approach(k)) =>
                {
                    VehicleView::Occluded
                }
                None => VehicleView::Absent,
            };
        }
        vehicles
    }

    /// Keeps the views read as yielding only where nobody else can be what the vehicle
    /// waits for (a vehicle in the box, someone on a crosswalk), and remembers their tracks.
    fn keep_yielding_where_quiet(
        &mut self,
        best: &mut [Option<(f64, VehicleView)>; VEHICLE_SLOTS],
        list: &ObjectList,
    ) {
        let busy = best
            .iter()
            .flatten()
            .any(|(_, view)| matches!(view, VehicleView::Seen { zone, .. } if *zone == IN_BOX))
            || list.objects.iter().any(|o| {
                o.class.crosses_on_foot()
                    && Approach::ALL
                        .iter()
                        .any(|&road| self.map.on_crosswalk((o.x, o.y), road))
            });
        for (k, entry) in best.iter_mut().enumerate() {
            if let Some((_, VehicleView::Seen { yielding, .. })) = entry {
                if busy {
                    *yielding = false;
                } else if *yielding {
                    self.yielding.extend(self.seen.vehicles[k]);
                }
            }
        }
    }

    /// Whether a vehicle that has kept to its line since `held_since` has done so for the
    /// patience time while the ego waited at its own line.
    fn held_for_patience(&self, held_since: Option<f64>, t: f64) -> bool {
        match (held_since, self.ego.arrival) {
            (Some(held), Some(ego)) if self.ego.waiting && self.settings.standing_yields => {
                t - held.max(ego) >= self.patience_s - 1e-9
            }
            _ => false,
        }
    }

    /// Whether vehicle track `id` was read, in the last observation, as letting the ego
    /// go: it has held its line for the patience time while the ego waited at its own,
    /// with nobody in the box or on a crosswalk (whom it could be waiting for).
    pub fn yielding(&self, id: u64) -> bool {
        self.yielding.contains(&id)
    }

    /// Drops the tracks unseen for [`TRACK_MEMORY_S`], then, past [`MAX_TRACKS`], the
    /// longest unseen (ties by id, so that the choice does not depend on hashing).
    fn forget_tracks(&mut self, t: f64) {
        self.tracks.retain(|_, m| t - m.last_seen <= TRACK_MEMORY_S);
        if self.tracks.len() <= MAX_TRACKS {
            return;
        }
        let mut seen: Vec<(f64, u64)> = self
            .tracks
            .iter()
            .map(|(&id, m)| (m.last_seen, id))
            .collect();
        seen.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (_, id) in &seen[..seen.len() - MAX_TRACKS] {
            self.tracks.remove(id);
        }
    }

    /// One vehicle's slot, how far along it is, and its view; its track's memory (approach,
    /// speed, arrival) is updated. `None` for the ego's approach, off the map, or cleared.
    fn vehicle_view(
        &mut self,
        o: &TrackedObject,
        t: f64,
        model: &RowModel,
    ) -> Option<(usize, f64, VehicleView)> {
        // Zones, arrival and progress are the front's; clearing is the rear's.
        let centre = self.map.locate((o.x, o.y));
        let half = o.size().0 / 2.0;
        let location = self.map.front_of((o.x, o.y), o.heading, half);
        let approach = match (location, self.tracks.get(&o.id)) {
            (Location::Inbound { approach, .. }, _) => approach,
            (_, Some(m)) => m.approach,
            _ => return None,
        };
        if approach == model.context.ego_approach {
            return None;
        }
        let slot = model.slot_of(approach)?;
        let memory = self.tracks.entry(o.id).or_insert(TrackMemory {
            approach,
            history: VecDeque::new(),
            arrival: None,
            held_since: None,
            past_line: false,
            last_seen: t,
        });
        memory.last_seen = t;
        let now = Sample {
            t,
            speed: o.speed(),
            s: match location {
                Location::Inbound { s, .. } => Some(s),
                _ => None,
            },
        };
        memory.remember(now);
        let accel = memory.accel(t);
        let moving = memory.smoothed_speed(t) >= STOPPED_SPEED;
        if memory.arrival.is_none() && arrived(location, moving) {
            memory.arrival = Some(if self.settings.interpolate_arrivals {
                arrival_time(memory.previous(), now)
            } else {
                t
            });
        }
        let arrival = memory.arrival;
        // One frame placed past the line is as likely noise (a fused or listed front is
        // often a metre or more off); two in a row, it has gone.
        let at_line = matches!(location, Location::Inbound { s, .. } if s < STANDING_OVERRUN);
        memory.held_since = match (arrival, at_line, memory.past_line) {
            (None, _, _) | (_, false, true) => None,
            (Some(_), true, _) => memory.held_since.or(Some(t)),
            (Some(_), false, false) => memory.held_since,
        };
        memory.past_line = !at_line;
        let held_since = memory.held_since;
        let zone = self
            .map
            .body_zone(location, centre, half)
            .filter(|z| *z != CLEARED)?;
        let zone = match location {
            Location::Inbound { s, .. } => {
                let standing = memory.standing(t, s);
                if zone == IN_BOX && s < STANDING_OVERRUN && standing {
                    LINE
                } else {
                    zone
                }
            }
            _ => zone,
        };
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
            order: Order::between_times(arrival, self.ego.arrival, TIE_WINDOW),
            yielding: zone >= LINE && self.held_for_patience(held_since, t),
        };
        Some((slot, progress, view))
    }

    /// The ego's entry and exit crosswalks: occupied by a pedestrian or cyclist in the
    /// band, occluded where the list could not see, else clear.
    /// Whether someone inside a crosswalk's span is crossing: on the road, or in the kerb
    /// margin walking towards it. One standing in the margin is waiting, or has crossed
    /// (a person who stands there after crossing would hold the crosswalk occupied
    /// forever); the safety check tests the waiting ones.
    fn crossing(&self, o: &TrackedObject, road: Approach) -> bool {
        let arm = self.map.layout().arm(road);
        let across = arm.across((o.x, o.y));
        if across > -arm.outbound_width() && across < arm.inbound_width() {
            return true;
        }
        let towards = if across > 0.0 { -1.0 } else { 1.0 };
        let v = o.vx * arm.inbound_side.0 + o.vy * arm.inbound_side.1;
        v * towards >= KERB_STEPPING_OFF
    }

    fn observe_crosswalks(&mut self, list: &ObjectList, model: &RowModel) -> [CrosswalkView; 2] {
        let roads = [
            model.context.ego_approach,
            model.context.ego_route.exit(model.context.ego_approach),
        ];
        let mut k = 0;
        roads.map(|road| {
            let walker = list.objects.iter().find(|o| {
                o.class.crosses_on_foot()
                    && self.map.on_crosswalk((o.x, o.y), road)
                    && self.crossing(o, road)
            });
            self.seen.crosswalks[k] = walker.map(|o| o.id);
            k += 1;
            if walker.is_some() {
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
                    // The path's point is a car's front; its rear is a car length behind.
                    let at = map.locate(p);
                    let got = map.body_zone(at, at, 4.5).expect("on the map");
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

    use crate::intersection::Control;
    use crate::intersection::zones::{EXITING, IN_BOX, LINE, NEAR};
    use crate::pomdp::right_of_way::{RowConfig, RowContext};
    use crate::sensors::{EgoReference, ObjectClass};

    fn model() -> RowModel {
        RowModel::new(
            RowContext {
                control: Control::AllWayStop,
                ego_approach: Approach::South,
                ego_route: Route::Straight,
            },
            RowConfig::default(),
        )
    }

    /// A stopped vehicle of `class` from the east (heading west) with its centre at `x` on
    /// its inbound lane, `length` long if given.
    fn from_east(class: ObjectClass, x: f64, length: Option<f64>) -> TrackedObject {
        TrackedObject {
            id: 3,
            class,
            x,
            y: 1.75,
            vx: 0.0,
            vy: 0.0,
            heading: std::f64::consts::PI,
            covariance: Vec::new(),
            turn_signal: TurnSignal::Off,
            length,
            width: None,
            existence_probability: None,
        }
    }

    /// The east slot's view after the stage has seen `track`, one object a second.
    fn view_after(track: &[TrackedObject]) -> VehicleView {
        let mut p = ObjectPerception::new(&Layout::default(), 1.0);
        let ego = EgoState {
            x: 1.75,
            y: -30.0,
            speed: 5.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        let m = model();
        let mut last = VehicleView::Absent;
        for (t, o) in track.iter().enumerate() {
            let list = ObjectList {
                objects: vec![o.clone()],
                ..ObjectList::default()
            };
            let obs = p.observe_list(t as f64, &ego, Some(&list), &m);
            last = obs.vehicles[m.slot_of(Approach::East).expect("a slot")];
        }
        last
    }

    fn view(o: TrackedObject) -> VehicleView {
        view_after(&[o])
    }

    #[test]
    fn a_stream_of_new_ids_does_not_grow_the_track_memory() {
        let mut p = ObjectPerception::new(&Layout::default(), 1.0);
        let ego = EgoState {
            x: 1.75,
            y: -30.0,
            speed: 5.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        let m = model();
        // 256 new ids a frame at 20 Hz, as an attacker within the rate limit might send.
        for frame in 0..200u64 {
            let objects = (0..256)
                .map(|k| TrackedObject {
                    id: frame * 256 + k,
                    ..from_east(ObjectClass::Car, 20.0 + k as f64 * 0.1, None)
                })
                .collect();
            let list = ObjectList {
                objects,
                ..ObjectList::default()
            };
            p.observe_list(frame as f64 * 0.05, &ego, Some(&list), &m);
            assert!(p.tracks() <= MAX_TRACKS, "{} tracks", p.tracks());
        }
        assert_eq!(p.tracks(), MAX_TRACKS);
        // The latest frame's tracks are the ones kept.
        assert!(p.tracks.contains_key(&(199 * 256 + 255)));
        assert!(!p.tracks.contains_key(&0));
        // Unseen for longer than the memory, every track is forgotten.
        let empty = ObjectList::default();
        p.observe_list(10.0 + TRACK_MEMORY_S + 1.0, &ego, Some(&empty), &m);
        assert_eq!(p.tracks(), 0);
    }

    fn zone(v: VehicleView) -> Option<i8> {
        match v {
            VehicleView::Seen { zone, .. } => Some(zone),
            _ => None,
        }
    }

    #[test]
    fn a_body_is_at_the_line_when_its_front_is() {
        // The east stop line is 7.5 m from the centre; bodies are centred behind it.
        type Case = (&'static str, ObjectClass, f64, Option<f64>, Option<i8>);
        let cases: Vec<Case> = vec![
            // A car stopped at its line: centre 3 m back, front 0.75 m short of it.
            ("car at the line", ObjectClass::Car, 10.5, None, Some(LINE)),
            (
                "car a little back",
                ObjectClass::Car,
                12.0,
                None,
                Some(NEAR),
            ),
            (
                "stated length",
                ObjectClass::Car,
                12.0,
                Some(7.0),
                Some(LINE),
            ),
            (
                "truck at the line",
                ObjectClass::Truck,
                13.0,
                None,
                Some(LINE),
            ),
            ("bus at the line", ObjectClass::Bus, 14.0, None, Some(LINE)),
            ("motorcycle", ObjectClass::Motorcycle, 9.0, None, Some(LINE)),
            (
                "unknown is a vehicle",
                ObjectClass::Unknown,
                10.5,
                None,
                Some(LINE),
            ),
            ("car nosing in", ObjectClass::Car, 8.0, None, Some(IN_BOX)),
            // A cyclist on the lane is a road user whom the right of way concerns.
            (
                "a cyclist at the line",
                ObjectClass::Bicycle,
                8.9,
                None,
                Some(LINE),
            ),
            // Standing with its front 0.4 m over the line, it waits there (see
            // a_car_standing_a_little_over_its_line_waits_there); 1.9 m over, it is in.
            (
                "a cyclist a little over its line",
                ObjectClass::Bicycle,
                8.0,
                None,
                Some(LINE),
            ),
            (
                "a cyclist nosing in",
                ObjectClass::Bicycle,
                6.5,
                None,
                Some(IN_BOX),
            ),
            (
                "a pedestrian is no vehicle",
                ObjectClass::Pedestrian,
                8.0,
                None,
                None,
            ),
        ];
        for (name, class, x, length, want) in cases {
            assert_eq!(zone(view(from_east(class, x, length))), want, "{name}");
        }
    }

    #[test]
    fn a_car_standing_a_little_over_its_line_waits_there() {
        // From the east, the stop line at x = 7.5 and a 4.5 m car: its front is `over`
        // metres past the line with its centre at 7.5 - over + 2.25. Its tracked velocity
        // is noise of 1.5 m/s, as a fused track of a car at rest often reads; it moves
        // `speed` m/s in truth, seen one frame a second for four seconds.
        let seen = |over: f64, speed: f64| {
            let track: Vec<TrackedObject> = (0..4)
                .map(|k| {
                    let mut o = from_east(ObjectClass::Car, 9.75 - over - speed * k as f64, None);
                    o.vx = if k % 2 == 0 { 1.5 } else { -1.5 };
                    o
                })
                .collect();
            zone(view_after(&track))
        };
        assert_eq!(seen(0.3, 0.0), Some(LINE), "standing 0.3 m over");
        assert_eq!(seen(1.4, 0.0), Some(LINE), "standing 1.4 m over");
        // Farther in, it is in the box whether it stands or not.
        assert_eq!(seen(1.6, 0.0), Some(IN_BOX), "standing 1.6 m over");
        // Rolling in at 1 m/s, its front 1.3 m over at the last frame: it has gone 2 m
        // in two seconds, and is in the box.
        assert_eq!(seen(-1.7, 1.0), Some(IN_BOX), "rolling in");
        // The same place on the first frame it is seen: no place to compare, so its
        // speed decides.
        assert_eq!(
            zone(view(from_east(ObjectClass::Car, 9.75 - 0.3, None))),
            Some(LINE),
            "at rest"
        );
        let mut moving = from_east(ObjectClass::Car, 9.75 - 0.3, None);
        moving.vx = -2.0;
        assert_eq!(zone(view(moving)), Some(IN_BOX), "first seen moving");
    }

    #[test]
    fn a_body_has_cleared_when_its_rear_has() {
        // Leaving to the west along the west road's outbound lane (y = +1.75 is the west
        // road's outbound side for traffic from the east): the crosswalk's far edge is
        // 6.5 m out, and the rear must be 1.5 m past it.
        let leaving = |class, x: f64| {
            let mut o = from_east(class, x, None);
            o.vx = -5.0;
            // First seen on its approach, so that its approach is known on the way out.
            zone(view_after(&[from_east(class, 20.0, None), o]))
        };
        assert_eq!(leaving(ObjectClass::Car, -10.3), None, "cleared");
        assert_eq!(leaving(ObjectClass::Car, -10.2), Some(EXITING));
        // A truck with its centre as far out is still on the crosswalk.
        assert_eq!(leaving(ObjectClass::Truck, -10.3), Some(EXITING));
        assert_eq!(leaving(ObjectClass::Truck, -13.1), None, "cleared");
    }

    #[test]
    fn the_ego_is_at_the_line_by_its_front_whatever_its_reference() {
        let at = |reference, y: f64| {
            let p = ObjectPerception::new(&Layout::default(), 1.0).with_ego_vehicle(EgoVehicle {
                reference,
                ..EgoVehicle::default()
            });
            p.ego_zone(&EgoState {
                x: 1.75,
                y,
                speed: 0.0,
                heading: std::f64::consts::FRAC_PI_2,
            })
        };
        // The south stop line is at y = -7.5. A 4.5 m car whose front is 0.5 m short of it
        // has its centre at -10.25 and its rear axle (1 m from the rear) at -11.5.
        assert_eq!(at(EgoReference::Centre, -10.25), LINE);
        assert_eq!(at(EgoReference::RearAxle, -11.5), LINE);
        // The same positions read the other way are 1.25 m off: the rear axle at -10.25 puts
        // the front past the line, the centre at -11.5 leaves it 1.75 m short.
        assert_eq!(at(EgoReference::RearAxle, -10.25), IN_BOX);
        assert_eq!(at(EgoReference::Centre, -11.5), NEAR);
        // Its front in the box.
        assert_eq!(at(EgoReference::Centre, -5.0), IN_BOX);
    }

    /// Irregular frame times at about 20 Hz from 0 to `end` s (gaps of 30, 70 and 50 ms).
    fn irregular_frames(end: f64) -> Vec<f64> {
        let gaps = [0.03, 0.07, 0.05];
        let mut t = 0.0;
        let mut times = Vec::new();
        for k in 0.. {
            if t > end {
                break;
            }
            times.push(t);
            t += gaps[k % gaps.len()];
        }
        times
    }

    #[test]
    fn arrival_order_is_read_from_times_at_any_frame_rate() {
        // The ego stops at its line at 3 s; the car from the east stops at its line at
        // `other` s. Arrivals within the rules' tie window are a tie.
        let order_of = |other: f64| {
            let mut p = ObjectPerception::new(&Layout::default(), 1.0);
            let m = model();
            let mut last = VehicleView::Absent;
            for t in irregular_frames(6.0) {
                let ego = EgoState {
                    x: 1.75,
                    y: if t >= 3.0 { -10.25 } else { -30.0 },
                    speed: if t >= 3.0 { 0.0 } else { 5.0 },
                    heading: std::f64::consts::FRAC_PI_2,
                };
                let objects = if t >= other {
                    vec![from_east(ObjectClass::Car, 10.5, None)]
                } else {
                    Vec::new()
                };
                let list = ObjectList {
                    objects,
                    ..ObjectList::default()
                };
                let obs = p.observe_list(t, &ego, Some(&list), &m);
                last = obs.vehicles[m.slot_of(Approach::East).expect("a slot")];
            }
            match last {
                VehicleView::Seen { order, .. } => order,
                other => panic!("the car is seen, not {other:?}"),
            }
        };
        for (other, want) in [
            (1.0, Order::Earlier),
            (1.9, Order::Earlier),
            (2.3, Order::Tie),
            (3.0, Order::Tie),
            (3.8, Order::Tie),
            (4.2, Order::Later),
            (5.5, Order::Later),
        ] {
            assert_eq!(order_of(other), want, "the other arrives at {other} s");
        }
    }

    /// The stage with the research readings `settings`.
    fn with(settings: PerceptionSettings) -> ObjectPerception {
        ObjectPerception::new(&Layout::default(), 1.0).with_settings(&settings, 3.0)
    }

    /// The ego from the south, standing at its line from 3 s on, driving up before.
    fn ego_stopping_at(t: f64) -> EgoState {
        EgoState {
            x: 1.75,
            y: if t >= 3.0 { -10.25 } else { -12.0 },
            speed: if t >= 3.0 { 0.0 } else { 5.0 },
            heading: std::f64::consts::FRAC_PI_2,
        }
    }

    #[test]
    fn arrivals_are_placed_between_frames_when_asked() {
        // Frames at 1 Hz. The ego, at 5 m/s at 2 s, is at rest at its line 1.75 m on at
        // 3 s: braking evenly, it stopped at 2.7 s. The car from the east, its front 4 m
        // short of its line at 2 s at 8 m/s, is in the box at 3 s: it crossed at 2.5 s.
        let arrivals = |interpolate_arrivals: bool| {
            let mut p = with(PerceptionSettings {
                interpolate_arrivals,
                ..PerceptionSettings::default()
            });
            for t in [0.0, 1.0, 2.0, 3.0] {
                let mut car = from_east(ObjectClass::Car, 13.75 - 8.0 * (t - 2.0), None);
                car.vx = -8.0;
                let list = ObjectList {
                    objects: vec![car],
                    ..ObjectList::default()
                };
                p.observe_list(t, &ego_stopping_at(t), Some(&list), &model());
            }
            (p.ego_arrival(), p.arrival_of(3))
        };
        let (ego, car) = arrivals(true);
        assert!(ego.is_some_and(|a| (a - 2.7).abs() < 1e-6), "ego {ego:?}");
        assert!(car.is_some_and(|a| (a - 2.5).abs() < 1e-6), "car {car:?}");
        assert_eq!(arrivals(false), (Some(3.0), Some(3.0)));
    }

    #[test]
    fn a_car_standing_through_its_turn_is_read_as_yielding_when_asked() {
        // The car from the east stands at its line from 0 s, the ego at its own from 3 s:
        // the car came first. `hitch`: the frame at which something else happens.
        let m = model();
        let layout = Layout::default();
        let map = IntersectionMap::new(&layout);
        let walker = (-200..200)
            .flat_map(|i| (-200..200).map(move |j| (i as f64 * 0.1, j as f64 * 0.1)))
            .find(|p| map.on_crosswalk(*p, Approach::North))
            .expect("a point on the north crosswalk");
        let yielding = |standing_yields: bool, hitch: &dyn Fn(f64, &mut ObjectList)| {
            let mut p = with(PerceptionSettings {
                standing_yields,
                ..PerceptionSettings::default()
            });
            (0..10)
                .map(|k| {
                    let t = k as f64;
                    let mut list = ObjectList {
                        objects: vec![from_east(ObjectClass::Car, 10.5, None)],
                        ..ObjectList::default()
                    };
                    hitch(t, &mut list);
                    let obs = p.observe_list(t, &ego_stopping_at(t), Some(&list), &m);
                    match obs.vehicles[m.slot_of(Approach::East).expect("a slot")] {
                        VehicleView::Seen {
                            yielding, order, ..
                        } => {
                            assert_eq!(yielding, p.yielding(3), "at {t} s");
                            assert!(t < 3.0 || order == Order::Earlier, "at {t} s");
                            yielding
                        }
                        other => panic!("the car is seen at {t} s, not {other:?}"),
                    }
                })
                .collect::<Vec<bool>>()
        };
        let quiet = |_: f64, _: &mut ObjectList| {};
        // Three seconds after the ego arrived, and not before.
        let from = |k: usize| (0..10).map(|i| i >= k).collect::<Vec<bool>>();
        assert_eq!(yielding(true, &quiet), from(6));
        assert_eq!(yielding(false, &quiet), vec![false; 10]);
        // Placed past its line on one frame, it still holds it; on two in a row, it went,
        // and its patience starts again when it is back.
        let placed_past = |frames: &'static [f64]| {
            move |t: f64, list: &mut ObjectList| {
                if frames.contains(&t) {
                    list.objects[0].x = 7.0;
                }
            }
        };
        assert_eq!(yielding(true, &placed_past(&[4.0])), {
            let mut want = from(6);
            want[4] = false;
            want
        });
        assert_eq!(yielding(true, &placed_past(&[4.0, 5.0])), from(9));
        // Someone on a crosswalk may be whom it waits for.
        let pedestrian = |t: f64, list: &mut ObjectList| {
            if t >= 7.0 {
                let mut person = from_east(ObjectClass::Pedestrian, walker.0, None);
                person.id = 40;
                person.y = walker.1;
                list.objects.push(person);
            }
        };
        assert_eq!(
            yielding(true, &pedestrian),
            (0..10).map(|i| i == 6).collect::<Vec<bool>>()
        );
    }

    #[test]
    fn braking_and_motion_are_judged_over_windows_not_frames() {
        // A car from the east approaching at 20 Hz with irregular gaps, its speed reading
        // noisy by ±0.4 m/s frame to frame: `braking` m/s² from 2 s on.
        let seen = |braking: f64| {
            let mut p = ObjectPerception::new(&Layout::default(), 1.0);
            let m = model();
            let ego = EgoState {
                x: 1.75,
                y: -30.0,
                speed: 5.0,
                heading: std::f64::consts::FRAC_PI_2,
            };
            let (mut x, mut last_t) = (45.0, 0.0);
            let mut views = Vec::new();
            for (k, t) in irregular_frames(3.5).into_iter().enumerate() {
                let v = 8.0 + braking * (t - 2.0_f64).max(0.0);
                x -= v * (t - last_t);
                last_t = t;
                let noise = if k % 2 == 0 { 0.4 } else { -0.4 };
                let mut o = from_east(ObjectClass::Car, x, None);
                o.vx = -(v + noise);
                let list = ObjectList {
                    objects: vec![o],
                    ..ObjectList::default()
                };
                let obs = p.observe_list(t, &ego, Some(&list), &m);
                views.push((t, obs.vehicles[m.slot_of(Approach::East).expect("a slot")]));
            }
            views
        };
        let decelerating = |t: f64, v: VehicleView| match v {
            VehicleView::Seen {
                decelerating,
                moving,
                ..
            } => {
                assert!(moving, "a car at 8 m/s moves at {t} s");
                decelerating
            }
            other => panic!("the car is seen at {t} s, not {other:?}"),
        };
        // At a steady speed the frame-to-frame noise (±16 m/s² between frames) is no cue.
        for (t, v) in seen(0.0) {
            assert!(!decelerating(t, v), "no braking at {t} s");
        }
        // Braking at 2 m/s² shows within the window, and holds.
        for (t, v) in seen(-2.0) {
            if t < 2.0 {
                assert!(!decelerating(t, v), "not braking yet at {t} s");
            } else if t > 2.6 {
                assert!(decelerating(t, v), "braking at {t} s");
            }
        }
    }
}
