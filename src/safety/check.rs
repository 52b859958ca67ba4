//! The check and what it remembers between frames: how long each road user has stood
//! still, and how far up each approach was last seen clear.

use super::corridor::{CrosswalkArea, EgoCorridor};
use super::kinematics::{GoProfile, time_to_cover};
use super::scene::{RoadUser, SafetyScene};
use super::{AreaName, SafetyLimits, Threat, Veto};
use crate::intersection::{
    ARRIVAL_ZONE, Approach, Claim, ConflictTable, Control, IntersectionMap, Layout, Location,
    OrderClock, Path, Route, STOPPED_SPEED, TIE_WINDOW,
};
use crate::pomdp::right_of_way::RowAction;
use crate::sensors::EgoVehicle;
use std::collections::{HashMap, HashSet, VecDeque};

/// A road user's braking is judged over about this long, seconds.
const SLOWING_WINDOW_S: f64 = 1.0;
/// Braking harder than this (m/s²), or moving slower than [`CRAWL`], shows a driver
/// preparing to stop.
const SLOWING: f64 = -0.5;
const CRAWL: f64 = 2.0;
/// Walking towards the road faster than this, m/s, a pedestrian at the kerb is stepping
/// off.
const STEPPING_OFF: f64 = 0.8;

/// Where someone stands at the kerb of one of the ego's crosswalks.
#[derive(Clone, Copy, Debug)]
struct KerbSpot {
    at: (f64, f64),
    since: f64,
    seen: f64,
    /// Whoever stands there has let the ego wait [`SafetyLimits::patience_s`] without
    /// stepping out: they are not crossing, and the ego may go while they stay.
    waved: bool,
}

/// A road user a frame lacks is carried on at its velocity for this long, seconds.
const COAST_S: f64 = 1.5;

/// A pedestrian a frame lacks is kept this long, seconds: two missed frames at 1 Hz (a
/// hidden crosswalk, a dropout, a missed box) do not make someone on or at a crosswalk
/// gone. They are carried on at their velocity for at most [`COAST_S`], then held there.
const PEDESTRIAN_COAST_S: f64 = 3.0;

/// How long the check carries `user` when frames lack it, seconds.
fn coast_for(user: &RoadUser) -> f64 {
    if user.class.crosses_on_foot() {
        PEDESTRIAN_COAST_S
    } else {
        COAST_S
    }
}

/// A kerb spot nobody has been seen at for this long is forgotten, seconds. A person
/// standing there is missed in some frames (a hidden sector, a dropout, a missed box), and
/// one missed frame at 1 Hz is longer than [`COAST_S`]: forgetting the spot then would
/// start their patience again and hold the ego for it again.
const KERB_MEMORY_S: f64 = 10.0;

/// Speed above which a road user counts as moving, m/s.
const MOVING: f64 = 1.0;
/// A road user that stays within this of where it came to rest, metres, holds its place:
/// a tracked position's noise, not a move (a fused velocity reads 0.5–3 m/s at rest).
const HOLD_RADIUS: f64 = 1.5;
/// A road user is placed on a path whose centre line is at most this far from its
/// centre, metres, and that runs within 60° of its direction of travel.
const ON_PATH: f64 = 2.0;
const ALIGNED: f64 = 0.5;
/// Speed above which a road user's velocity says which way it goes, m/s.
const CLEAR_DIRECTION: f64 = 3.0;

/// Where a road user came to rest, and since when it has held that place.
#[derive(Clone, Copy, Debug)]
struct Hold {
    at: (f64, f64),
    since: f64,
}

/// What the check found at one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SafetyVerdict {
    /// Set when the planner's GO is turned down.
    pub veto: Option<Veto>,
    /// For a GO the check let through: the smallest time gap of any road user it tested,
    /// seconds (`None`: nobody was tested, or the GO commits nothing yet: the next
    /// decision can still take it back).
    pub accepted_gap_s: Option<f64>,
    /// Each road user it tested with its smallest time gap, were the ego to go now,
    /// whatever the action (empty: the check is off, or the ego is committed). The
    /// decision's explanation reads it; it decides nothing.
    pub gaps: Vec<TestedGap>,
}

/// One tested road user's (or phantom's) smallest time gap: its earliest entry to a
/// conflict area less the ego's exit from it, were the ego to go now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestedGap {
    /// Who.
    pub threat: Threat,
    /// Which area gave the smallest gap.
    pub area: AreaName,
    /// The gap, seconds (negative: it can be there while the ego is).
    pub gap_s: f64,
}

/// The session's safety check.
#[derive(Clone, Debug)]
pub struct SafetyCheck {
    limits: SafetyLimits,
    corridor: EgoCorridor,
    map: IntersectionMap,
    control: Control,
    approach: Approach,
    route: Route,
    ego_body: EgoVehicle,
    /// Track id → where it came to rest and since when it has held that place.
    held: HashMap<u64, Hold>,
    /// The last time the ego stood at (or past) its line, seconds (kept only with
    /// [`SafetyLimits::wave_by_place`]).
    ego_rested: Option<f64>,
    /// Track id → its `(time, speed)` over the last [`SLOWING_WINDOW_S`] and a frame.
    speeds: HashMap<u64, VecDeque<(f64, f64)>>,
    /// Per approach, when it was last seen and how far from the line it was clear then.
    seen: [Option<(f64, f64)>; 4],
    /// Pedestrians (track ids) seen on the road at one of the ego's crosswalks.
    crossed: HashSet<u64>,
    /// Where pedestrians stand off the road at the ego's crosswalks, and since when.
    kerb: Vec<KerbSpot>,
    /// Since when the ego has stood still (`None`: it is moving).
    ego_stood_since: Option<f64>,
    /// Track id → when it was last seen, and as what.
    recent: HashMap<u64, (f64, RoadUser)>,
    /// The last scene's time.
    last_time: Option<f64>,
    /// Seconds between the last two scenes (at most a second): how soon the next
    /// decision comes.
    interval: f64,
}

/// The ego at one check: its front's arc length, how far it would get stopping now, its
/// GO profile and its arrival at its line.
struct EgoNow {
    s: f64,
    reachable: f64,
    profile: GoProfile,
    arrival: f64,
}

/// One road user's (or phantom's) claim on one area.
struct Reach {
    threat: Threat,
    area: AreaName,
    gap_s: f64,
    /// A vehicle with priority by the rules moving off from its line, under
    /// [`SafetyLimits::wave_by_place`]: it is judged even against a GO the next decision
    /// could still take back, since that decision may come too late.
    moving_off_with_priority: bool,
}

/// Each threat's smallest gap among `reaches`, in the order threats first appear.
fn smallest_per_threat(reaches: &[Reach]) -> Vec<TestedGap> {
    let mut gaps: Vec<TestedGap> = Vec::new();
    for r in reaches {
        match gaps.iter_mut().find(|g| g.threat == r.threat) {
            Some(g) if r.gap_s < g.gap_s => {
                g.area = r.area;
                g.gap_s = r.gap_s;
            }
            Some(_) => {}
            None => gaps.push(TestedGap {
                threat: r.threat,
                area: r.area,
                gap_s: r.gap_s,
            }),
        }
    }
    gaps
}

impl SafetyCheck {
    /// The check for an ego of body `ego_body` on `route` from `approach`, at the junction
    /// `table` describes, under `control`.
    pub fn new(
        limits: SafetyLimits,
        table: &ConflictTable,
        control: Control,
        (approach, route): (Approach, Route),
        ego_body: EgoVehicle,
    ) -> Self {
        SafetyCheck {
            corridor: EgoCorridor::new(
                table,
                approach,
                route,
                ego_body.width,
                limits.lateral_margin_m,
            ),
            map: IntersectionMap::new(table.layout()),
            limits,
            control,
            approach,
            route,
            ego_body,
            held: HashMap::new(),
            ego_rested: None,
            speeds: HashMap::new(),
            seen: [None; 4],
            recent: HashMap::new(),
            ego_stood_since: None,
            crossed: HashSet::new(),
            kerb: Vec::new(),
            last_time: None,
            interval: 1.0,
        }
    }

    /// The limits it runs with.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The ego's corridor.
    pub fn corridor(&self) -> &EgoCorridor {
        &self.corridor
    }

    /// The ego's body the check was built for.
    pub fn ego_body(&self) -> EgoVehicle {
        self.ego_body
    }

    fn layout(&self) -> &Layout {
        self.map.layout()
    }

    /// Remembers `scene` and judges `action`: a GO (or a YIELD that takes the ego past its
    /// line into the box) is vetoed when a tested road user can reach a conflict area
    /// while the ego occupies it (see the module's doc). Every other action passes; the
    /// memory is updated whatever the action.
    pub fn check(&mut self, scene: &SafetyScene, action: RowAction) -> SafetyVerdict {
        let users = self.remember(scene);
        let (ego_s, profile) = self.ego_on_path(scene);
        // Only the research reading of a wave asks when the ego last stood at its line.
        if self.limits.wave_by_place && scene.ego.speed < STOPPED_SPEED && ego_s >= -ARRIVAL_ZONE {
            self.ego_rested = Some(scene.time);
        }
        // YIELD holds the ego at its line; where the driver, acting after the reaction
        // time, would already be past it, YIELD means clearing the box: a creep into it.
        let speed = scene.ego.speed.max(0.0);
        let past_line = ego_s >= 0.0
            || (speed >= STOPPED_SPEED && ego_s + speed * self.limits.reaction_s >= -0.3);
        let enters = action == RowAction::Go || (action == RowAction::Yield && past_line);
        if !self.limits.enabled {
            return SafetyVerdict::default();
        }
        // Unable to stop before the first conflict area with traffic ahead (the driver
        // acting after the reaction time, braking hardest), the ego is committed: the way
        // out is through. Areas it can no longer stop before are not judged; a crosswalk
        // it can still stop before is, since stopping short of a pedestrian in the box
        // is what a driver turning into their path does.
        let reachable = ego_s
            + speed * self.limits.reaction_s
            + speed * speed / (2.0 * self.limits.ego_max_brake);
        let first = self.corridor.first_start_after(ego_s, true);
        let committed = reachable >= self.corridor.first_start_after(ego_s, false);
        if !first.is_finite() || (committed && !self.corridor.crosswalk_ahead(reachable)) {
            return SafetyVerdict::default();
        }
        // A GO the next decision can still take back, braking comfortably before the
        // first area ahead, commits nothing yet.
        let horizon = self.limits.reaction_s + self.interval;
        let (ahead, speed) = profile.after(horizon);
        let revisable = ego_s + ahead + speed * speed / (2.0 * self.limits.ego_brake) + 0.5 < first;
        let ego = EgoNow {
            s: ego_s,
            reachable,
            profile,
            // When it arrived at its line (perception's memory), or is expected to.
            arrival: scene.ego_arrival.unwrap_or_else(|| {
                self.expected_arrival(scene, self.approach, -ego_s, scene.ego.speed)
            }),
        };
        let mut reaches: Vec<Reach> = Vec::new();
        for user in &users {
            if user.class.rides_the_lanes() && !committed {
                self.vehicle_reaches(scene, user, &ego, &mut reaches);
            }
            if user.class.crosses_on_foot() {
                self.pedestrian_reaches(user, &ego, &mut reaches);
            }
        }
        if !committed {
            for a in &scene.occluded {
                self.phantom_reaches(scene, *a, &ego, &mut reaches);
            }
        }
        let gaps = smallest_per_threat(&reaches);
        // Nothing is committed yet by a GO the next decision can take back: only a vehicle
        // with priority moving off from its line judges it (`wave_by_place`).
        let worst = reaches
            .into_iter()
            .filter(|r| !revisable || r.moving_off_with_priority)
            .min_by(|a, b| a.gap_s.total_cmp(&b.gap_s));
        let verdict = match worst {
            // Only an action that enters is judged.
            _ if !enters => SafetyVerdict::default(),
            // A revisable GO: no gap accepted, and a veto only as above.
            Some(r) if revisable && r.gap_s >= self.limits.exit_margin_s => {
                SafetyVerdict::default()
            }
            Some(r) if r.gap_s < self.limits.exit_margin_s => {
                // Past the line only STOP holds the ego.
                let stop = matches!(r.threat, Threat::Pedestrian { .. }) || past_line;
                SafetyVerdict {
                    veto: Some(Veto {
                        vetoed: action,
                        action: if stop {
                            RowAction::Stop
                        } else {
                            RowAction::Yield
                        },
                        threat: r.threat,
                        area: r.area,
                        gap_s: r.gap_s,
                    }),
                    ..SafetyVerdict::default()
                }
            }
            Some(r) => SafetyVerdict {
                accepted_gap_s: Some(r.gap_s),
                ..SafetyVerdict::default()
            },
            None => SafetyVerdict::default(),
        };
        SafetyVerdict { gaps, ..verdict }
    }

    /// Updates the memory with `scene` and returns the road users to test: the scene's,
    /// and those seen within the last [`COAST_S`] ([`PEDESTRIAN_COAST_S`] for people on
    /// foot) that it lacks (a missed detection, a lost track, a dropout), carried on at
    /// their velocities.
    fn remember(&mut self, scene: &SafetyScene) -> Vec<RoadUser> {
        let t = scene.time;
        if let Some(before) = self.last_time
            && t > before
        {
            self.interval = (t - before).min(1.0);
        }
        self.last_time = Some(t);
        self.recent.retain(|_, (seen, u)| t - *seen <= coast_for(u));
        let mut users = scene.users.clone();
        for (id, (seen, u)) in &self.recent {
            if scene.users.iter().all(|v| v.id != *id) {
                let dt = (t - seen).clamp(0.0, COAST_S);
                users.push(RoadUser {
                    position: (
                        u.position.0 + u.velocity.0 * dt,
                        u.position.1 + u.velocity.1 * dt,
                    ),
                    // Unseen, it is not known to be standing through its turn.
                    yielding: false,
                    ..*u
                });
            }
        }
        users.sort_by_key(|u| u.id);
        if scene.dropout {
            return users;
        }
        for u in &scene.users {
            self.recent.insert(u.id, (t, *u));
        }
        let on_road: Vec<u64> = scene
            .users
            .iter()
            .filter(|u| u.class.crosses_on_foot() && self.on_a_crossing(u.position))
            .map(|u| u.id)
            .collect();
        self.crossed.extend(on_road);
        self.crossed.retain(|id| self.recent.contains_key(id));
        self.kerb.retain(|k| t - k.seen <= KERB_MEMORY_S);
        // Someone at the kerb lets the ego go once they have stood there for the patience
        // time while the ego stood too: a pedestrian who stands while the ego drives up
        // has not yet been offered the crossing.
        self.ego_stood_since =
            (scene.ego.speed < STOPPED_SPEED).then(|| self.ego_stood_since.unwrap_or(t));
        for u in scene.users.iter().filter(|u| u.class.crosses_on_foot()) {
            if self.on_a_crossing(u.position) || !self.near_a_crossing(u.position) {
                continue;
            }
            match self
                .kerb
                .iter_mut()
                .find(|k| (k.at.0 - u.position.0).hypot(k.at.1 - u.position.1) < 1.0)
            {
                Some(k) => {
                    k.at = u.position;
                    k.seen = t;
                    k.waved |= self
                        .ego_stood_since
                        .is_some_and(|stood| t - k.since.max(stood) >= self.limits.patience_s);
                }
                None => self.kerb.push(KerbSpot {
                    at: u.position,
                    since: t,
                    seen: t,
                    waved: false,
                }),
            }
        }
        // Held from the first frame it reads at rest for as long as it reads at rest (the
        // default), or, with `wave_by_place`, for as long as it stays within HOLD_RADIUS
        // of where it was then: by place, which a tracker's noisy velocity at rest does
        // not reset.
        let mut held = HashMap::with_capacity(scene.users.len());
        for u in &scene.users {
            let hold = match self.held.get(&u.id) {
                Some(h) if self.holds(h, u) => Some(*h),
                _ => (u.speed() < STOPPED_SPEED).then_some(Hold {
                    at: u.position,
                    since: t,
                }),
            };
            if let Some(h) = hold {
                held.insert(u.id, h);
            }
        }
        self.held = held;
        let mut speeds = HashMap::with_capacity(scene.users.len());
        for u in &scene.users {
            let mut history = self.speeds.remove(&u.id).unwrap_or_default();
            history.push_back((t, u.speed()));
            while history.len() > 2 && history[1].0 <= t - SLOWING_WINDOW_S {
                history.pop_front();
            }
            speeds.insert(u.id, history);
        }
        self.speeds = speeds;
        for a in Approach::ALL {
            if !self.layout().has(a) || scene.occluded.contains(&a) {
                continue;
            }
            let nearest = scene
                .users
                .iter()
                .filter_map(|u| match self.map.locate(u.position) {
                    Location::Inbound { approach, s } if approach == a => {
                        Some((-s - u.length / 2.0).max(0.0))
                    }
                    _ => None,
                })
                .fold(self.limits.visibility_m, f64::min);
            self.seen[a.index()] = Some((t, nearest));
        }
        users
    }

    /// The ego's front on its path, and its GO profile.
    fn ego_on_path(&self, scene: &SafetyScene) -> (f64, GoProfile) {
        let (s, _, _) = self.corridor.path.project((scene.ego.x, scene.ego.y));
        let front = s + self.ego_body.front_offset();
        let top = if self.route == Route::Straight {
            self.limits.ego_speed
        } else {
            self.limits.ego_turn_speed.min(self.limits.ego_speed)
        };
        let profile = GoProfile {
            speed: scene.ego.speed.max(0.0),
            accel: self.limits.ego_accel,
            top_speed: top.max(scene.ego.speed),
            reaction: self.limits.reaction_s,
        };
        (front, profile)
    }

    /// When the ego, front at `ego_s`, enters `[start, end]` of its path and when its
    /// rear has left it.
    fn ego_window(&self, ego: &EgoNow, span: (f64, f64)) -> (f64, f64) {
        (
            ego.profile.earliest(span.0 - ego.s),
            ego.profile.latest(span.1 + self.ego_body.length - ego.s),
        )
    }

    /// Whether a vehicle from `approach` on `route`, arriving (or arrived) at its line at
    /// `arrival`, goes before the ego (arriving at `ego_arrival`) under the rule set at
    /// time `now`.
    fn has_priority(
        &self,
        now: f64,
        ego_arrival: f64,
        (approach, route): (Approach, Route),
        arrival: f64,
    ) -> bool {
        let clock = OrderClock {
            now,
            tie_window: TIE_WINDOW,
            horizon: f64::MAX,
            standoff: false,
            traffic: self.layout().traffic(),
        };
        let ego = Claim {
            approach: self.approach,
            route: self.route,
            committed: false,
            arrival: ego_arrival,
        };
        let other = Claim {
            approach,
            route,
            committed: false,
            arrival,
        };
        self.control.yields(&ego, &other, &clock)
    }

    /// Expected arrival of a road user `to_line` metres before its line at `speed`.
    fn expected_arrival(
        &self,
        scene: &SafetyScene,
        approach: Approach,
        to_line: f64,
        speed: f64,
    ) -> f64 {
        let stop = if self.control.must_stop_at(self.layout(), approach) {
            1.0
        } else {
            0.0
        };
        scene.time + to_line.max(0.0) / speed.max(1.0) + stop
    }

    /// Whether someone stands at the kerb spot `p` (within a metre) who has not let the
    /// ego go ([`KerbSpot::waved`]).
    fn kerb_waiting(&self, p: (f64, f64)) -> bool {
        self.kerb
            .iter()
            .any(|k| (k.at.0 - p.0).hypot(k.at.1 - p.1) < 1.0 && !k.waved)
    }

    /// Whether `p` is on the road at one of the ego's crosswalks.
    fn on_a_crossing(&self, p: (f64, f64)) -> bool {
        self.at_a_crossing(p, 0.0)
    }

    /// Whether `p` is at one of the ego's crosswalks, on the road or within 3 m of it.
    fn near_a_crossing(&self, p: (f64, f64)) -> bool {
        self.at_a_crossing(p, 3.0)
    }

    fn at_a_crossing(&self, p: (f64, f64), kerb: f64) -> bool {
        self.corridor.crosswalks.iter().any(|cw| {
            let arm = self.layout().arm(cw.road);
            let Some((near, far)) = arm.crosswalk else {
                return false;
            };
            let (along, across) = (arm.along(p), arm.across(p));
            along >= near - 1.5
                && along <= far + 1.5
                && across > -arm.outbound_width() - kerb
                && across < arm.inbound_width() + kerb
        })
    }

    /// Whether `u` still holds the place of `hold`: within [`HOLD_RADIUS`] of it with
    /// [`SafetyLimits::wave_by_place`], else (the default) read at rest again.
    fn holds(&self, hold: &Hold, u: &RoadUser) -> bool {
        if self.limits.wave_by_place {
            (u.position.0 - hold.at.0).hypot(u.position.1 - hold.at.1) <= HOLD_RADIUS
        } else {
            u.speed() < STOPPED_SPEED
        }
    }

    /// Whether road user `id` is seen preparing to stop: crawling, or braking over the
    /// last window (one frame is not enough to tell).
    fn slowing(&self, id: u64, speed: f64) -> bool {
        if speed < CRAWL {
            return true;
        }
        match self.speeds.get(&id) {
            Some(h) if h.len() >= 2 => {
                let (t0, v0) = h[0];
                let (t1, v1) = h[h.len() - 1];
                t1 - t0 >= 0.5 * SLOWING_WINDOW_S && (v1 - v0) / (t1 - t0) <= SLOWING
            }
            _ => false,
        }
    }

    /// The paths of the other approaches `user` may be on, with its centre's arc length
    /// there and its speed.
    fn placements<'a>(&'a self, user: &RoadUser) -> Vec<(&'a Path, f64, f64)> {
        let speed = user.speed();
        // A slow road user's direction says little (a stack's heading, or a track's from a
        // noisy velocity): it may set off along any path it stands on.
        let dir =
            (speed >= CLEAR_DIRECTION).then(|| (user.velocity.0 / speed, user.velocity.1 / speed));
        self.corridor
            .others
            .iter()
            .filter_map(|p| {
                let (s, offset, t) = p.project(user.position);
                let aligned = dir.is_none_or(|d| d.0 * t.0 + d.1 * t.1 >= ALIGNED);
                // Its whole speed counts along the path: the cautious reading of a
                // velocity whose direction is noisy.
                (offset <= ON_PATH && aligned && s < p.end).then_some((p, s, speed))
            })
            .collect()
    }

    fn vehicle_reaches(
        &self,
        scene: &SafetyScene,
        user: &RoadUser,
        ego: &EgoNow,
        out: &mut Vec<Reach>,
    ) {
        let l = &self.limits;
        // It waves the ego through when it has held its place for the patience time while
        // the ego stands (perception's reading of a car standing through its turn, or the
        // check's own). With `wave_by_place` the wave also holds while the ego moves off
        // on it, once the ego stood at its line after the patience time, for as long as
        // the vehicle holds its place. One that moves off is tested again (`moving_off`,
        // and its hold ends once it leaves its place).
        let held_since = self
            .held
            .get(&user.id)
            .map(|h| h.since)
            .filter(|since| scene.time - since >= l.patience_s);
        let ego_waits = scene.ego.speed < STOPPED_SPEED;
        let waved = (user.yielding && ego_waits)
            || held_since.is_some_and(|since| {
                ego_waits
                    || (l.wave_by_place
                        && self.ego_rested.is_some_and(|r| r - since >= l.patience_s))
            });
        let slowing = self.slowing(user.id, user.speed());
        for (path, s, v) in self.placements(user) {
            let (front, rear) = (s + user.length / 2.0, s - user.length / 2.0);
            let arrival = user
                .arrival
                .unwrap_or_else(|| self.expected_arrival(scene, path.from, -front, v));
            let by_the_rules =
                self.has_priority(scene.time, ego.arrival, (path.from, path.route), arrival);
            let priority = by_the_rules && !waved;
            let moving_off = front > -2.0 && v >= MOVING;
            let moving_off_with_priority = l.wave_by_place && by_the_rules && moving_off;
            let suspect =
                (user.may_not_comply || scene.suspects.contains(&path.from)) && v >= MOVING;
            for area in self.corridor.areas.iter().filter(|a| {
                a.approach == path.from && a.route == path.route && a.ego.0 > ego.reachable
            }) {
                if rear > area.other.1 {
                    continue;
                }
                let (enter, exit, tested) = if front >= area.other.0 {
                    // In the area now: it leaves once its rear is past, if it keeps going.
                    let exit = if v >= STOPPED_SPEED {
                        (area.other.1 - rear) / v
                    } else {
                        f64::INFINITY
                    };
                    (0.0, exit, true)
                } else {
                    let d = area.other.0 - front;
                    let can_stop = v * v / (2.0 * l.other_brake) < d;
                    if !can_stop || priority || moving_off || suspect {
                        let enter = time_to_cover(d, v, l.other_accel, l.speed_limit.max(v));
                        (enter, f64::INFINITY, true)
                    } else {
                        // Without priority, and able to stop: until it is seen slowing, it
                        // may be one who does not (it keeps its speed).
                        (d / v.max(1e-6), f64::INFINITY, !slowing)
                    }
                };
                if !tested {
                    continue;
                }
                let (ego_in, ego_out) = self.ego_window(ego, area.ego);
                if exit < ego_in - l.entry_margin_s {
                    continue;
                }
                out.push(Reach {
                    threat: Threat::Vehicle { track_id: user.id },
                    area: AreaName::Path {
                        approach: area.approach,
                        route: area.route,
                    },
                    gap_s: enter - ego_out,
                    moving_off_with_priority,
                });
            }
        }
    }

    fn pedestrian_reaches(&self, user: &RoadUser, ego: &EgoNow, out: &mut Vec<Reach>) {
        let l = &self.limits;
        for cw in self
            .corridor
            .crosswalks
            .iter()
            .filter(|c| c.ahead_of(ego.reachable))
        {
            let Some(reach) = self.pedestrian_on(cw, user) else {
                continue;
            };
            let (_, ego_out) = self.ego_window(ego, cw.ego);
            let (d, toward) = reach;
            let enter = time_to_cover(
                d,
                toward,
                l.pedestrian_accel,
                l.pedestrian_speed.max(toward),
            );
            out.push(Reach {
                threat: Threat::Pedestrian { track_id: user.id },
                area: AreaName::Crosswalk { road: cw.road },
                gap_s: enter - ego_out,
                moving_off_with_priority: false,
            });
        }
    }

    /// A pedestrian the check tests at crosswalk `cw`: on the road there, or off it and
    /// walking towards the ego's lane. Their distance to the ego's body and their speed
    /// towards it.
    fn pedestrian_on(&self, cw: &CrosswalkArea, user: &RoadUser) -> Option<(f64, f64)> {
        let arm = self.layout().arm(cw.road);
        let (near, far) = arm.crosswalk?;
        let along = arm.along(user.position);
        if along < near - 1.5 || along > far + 1.5 {
            return None;
        }
        let across = arm.across(user.position);
        let side = if cw.across >= across { 1.0 } else { -1.0 };
        let v_across = user.velocity.0 * arm.inbound_side.0 + user.velocity.1 * arm.inbound_side.1;
        let toward = v_across * side;
        let on_road = across > -arm.outbound_width() && across < arm.inbound_width();
        // Someone at the kerb may step out: tested while walking towards the road, or
        // while they stand there until they have let the ego wait for
        // [`SafetyLimits::patience_s`] (after that they are not crossing), unless they came
        // off the road (they have crossed). Kept by where they stand, not by track id,
        // which a tracker may change.
        if !on_road {
            let stepping_off = toward >= STEPPING_OFF;
            let waiting = !self.crossed.contains(&user.id) && self.kerb_waiting(user.position);
            if !stepping_off && !waiting {
                return None;
            }
        }
        let clearance = self.ego_body.width / 2.0 + user.width / 2.0 + self.limits.lateral_margin_m;
        Some(((cw.across - across).abs() - clearance, toward))
    }

    fn phantom_reaches(
        &self,
        scene: &SafetyScene,
        approach: Approach,
        ego: &EgoNow,
        out: &mut Vec<Reach>,
    ) {
        if approach == self.approach || !self.layout().has(approach) {
            return;
        }
        let l = &self.limits;
        let v = l.speed_limit;
        // The edge of what was last seen clear, closer by what a vehicle at the limit
        // could have driven since; never seen: at the line.
        let clear = self.seen[approach.index()]
            .map_or(0.0, |(t, clear)| (clear - v * (scene.time - t)).max(0.0));
        for area in self
            .corridor
            .areas
            .iter()
            .filter(|a| a.approach == approach && a.ego.0 > ego.reachable)
        {
            let d = area.other.0 + clear;
            let can_stop = v * v / (2.0 * l.other_brake) < d;
            let arrival = self.expected_arrival(scene, approach, clear, v);
            if can_stop
                && !self.has_priority(scene.time, ego.arrival, (approach, area.route), arrival)
            {
                continue;
            }
            let (_, ego_out) = self.ego_window(ego, area.ego);
            out.push(Reach {
                threat: Threat::Phantom { approach },
                area: AreaName::Path {
                    approach,
                    route: area.route,
                },
                gap_s: d / v - ego_out,
                moving_off_with_priority: false,
            });
        }
    }
}
