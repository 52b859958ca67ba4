//! What the safety check sees of a moment: the ego's odometry and every road user as a
//! body with a velocity, whichever source describes them (an upstream object list, our
//! own fusion's tracks, or the simulator's truth).

use crate::intersection::Approach;
use crate::sensors::{EgoState, ObjectClass, ObjectList};

/// One road user as a body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoadUser {
    /// Its track id.
    pub id: u64,
    /// What it is.
    pub class: ObjectClass,
    /// The centre of its body, metres, junction frame.
    pub position: (f64, f64),
    /// Its velocity, m/s.
    pub velocity: (f64, f64),
    /// Its heading, radians counter-clockwise from east (used where it stands still).
    pub heading: f64,
    /// Length of its body, metres.
    pub length: f64,
    /// Width of its body, metres.
    pub width: f64,
    /// When it arrived at its stop line, seconds, if it has.
    pub arrival: Option<f64>,
    /// Whether it may ignore the right of way (the belief cannot rule it out, or the
    /// simulator's truth says so).
    pub may_not_comply: bool,
    /// Whether perception reads it as letting the ego go: it has held its line for the
    /// patience time while the ego waited at its own, and nobody else is in the way.
    pub yielding: bool,
}

impl RoadUser {
    /// Its speed, m/s.
    pub fn speed(&self) -> f64 {
        self.velocity.0.hypot(self.velocity.1)
    }
}

/// One moment as the safety check sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct SafetyScene {
    /// The frame's time, seconds.
    pub time: f64,
    /// The ego's odometry.
    pub ego: EgoState,
    /// When the ego arrived at its stop line, seconds, if it has.
    pub ego_arrival: Option<f64>,
    /// Every road user reported.
    pub users: Vec<RoadUser>,
    /// Approaches whose inbound lanes could not be seen.
    pub occluded: Vec<Approach>,
    /// Whether the frame carried no perception at all.
    pub dropout: bool,
    /// Approaches whose vehicle may ignore the right of way (the belief cannot rule it
    /// out): a vehicle there that moves is tested whatever the rules say.
    pub suspects: Vec<Approach>,
}

impl SafetyScene {
    /// The scene of an object list (`None`: a dropout) at time `time`, the ego's arrival
    /// at its line `ego_arrival`, and what perception remembers of each user,
    /// `memory_of(track id)`: its arrival, and whether it is letting the ego go.
    pub fn of_list(
        time: f64,
        (ego, ego_arrival): (EgoState, Option<f64>),
        list: Option<&ObjectList>,
        memory_of: impl Fn(u64) -> (Option<f64>, bool),
    ) -> Self {
        let Some(list) = list else {
            return SafetyScene {
                time,
                ego,
                ego_arrival,
                users: Vec::new(),
                occluded: Approach::ALL.to_vec(),
                dropout: true,
                suspects: Vec::new(),
            };
        };
        let users = list
            .objects
            .iter()
            .map(|o| {
                let (length, width) = o.size();
                let (arrival, yielding) = memory_of(o.id);
                RoadUser {
                    id: o.id,
                    class: o.class,
                    position: (o.x, o.y),
                    velocity: (o.vx, o.vy),
                    heading: o.heading,
                    length,
                    width,
                    arrival,
                    may_not_comply: false,
                    yielding,
                }
            })
            .collect();
        SafetyScene {
            time,
            ego,
            ego_arrival,
            users,
            occluded: list.occluded_approaches.clone(),
            dropout: false,
            suspects: Vec::new(),
        }
    }
}
