//! Plausibility: whether a valid frame can describe the session's scene at all. A frame
//! whose numbers are fine may still put the ego on another approach, five kilometres away,
//! reversing, or teleported since the last frame; the decision on such a frame is the
//! conservative fallback, flagged degraded, with the check that failed as its reason.

use crate::intersection::{Approach, IntersectionMap, Layout, Location, Route};
use crate::sensors::Frame;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The bounds of the checks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlausibilityLimits {
    /// Farthest the ego may be from the junction's centre, metres. Default 300.
    pub extent_m: f64,
    /// Fastest any road user may move between frames, m/s. Default 70 (252 km/h).
    pub max_speed_mps: f64,
    /// Added to the distance `max_speed_mps` allows between frames, for localisation
    /// noise, metres. Default 2.
    pub jump_slack_m: f64,
    /// Farthest the ego may move back from its stop line between frames before it counts
    /// as reversing, metres. Default 1.
    pub reverse_m: f64,
    /// An object not seen for this long is forgotten (a reappearing id starts afresh),
    /// seconds. Default 1.
    pub object_memory_s: f64,
}

impl Default for PlausibilityLimits {
    fn default() -> Self {
        PlausibilityLimits {
            extent_m: 300.0,
            max_speed_mps: 70.0,
            jump_slack_m: 2.0,
            reverse_m: 1.0,
            object_memory_s: 1.0,
        }
    }
}

/// The check a frame failed.
#[derive(Clone, Debug, PartialEq)]
pub enum Implausibility {
    /// The ego is farther from the junction than its extent.
    TooFar {
        /// Its distance from the centre, metres.
        distance_m: f64,
        /// The extent, metres.
        extent_m: f64,
    },
    /// The ego is on none of the junction's lanes.
    OffTheMap {
        /// Its position.
        x: f64,
        /// Its position.
        y: f64,
    },
    /// The ego is on another approach than the session's.
    WrongApproach {
        /// Where it is.
        found: Approach,
        /// The session's approach.
        expected: Approach,
    },
    /// The ego leaves by another road than its route's exit.
    OffRoute {
        /// The road it is on.
        found: Approach,
        /// Its route's exit road.
        expected: Approach,
    },
    /// The ego moved back from its stop line.
    Reversing {
        /// How far, metres.
        metres: f64,
    },
    /// The ego moved faster than any vehicle can.
    EgoJump {
        /// How far, metres.
        metres: f64,
        /// In how long, seconds.
        seconds: f64,
    },
    /// An object of the list moved faster than any road user can.
    ObjectJump {
        /// Its track id.
        id: u64,
        /// How far, metres.
        metres: f64,
        /// In how long, seconds.
        seconds: f64,
    },
}

fn name(a: Approach) -> &'static str {
    match a {
        Approach::North => "north",
        Approach::East => "east",
        Approach::South => "south",
        Approach::West => "west",
    }
}

impl std::fmt::Display for Implausibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Implausibility::TooFar {
                distance_m,
                extent_m,
            } => write!(
                f,
                "ego too far: {distance_m:.0} m from the junction, beyond its extent of {extent_m} m"
            ),
            Implausibility::OffTheMap { x, y } => {
                write!(
                    f,
                    "ego off the map: ({x:.1}, {y:.1}) is on none of the junction's lanes"
                )
            }
            Implausibility::WrongApproach { found, expected } => write!(
                f,
                "ego off its approach: on the {} approach, not the session's {}",
                name(*found),
                name(*expected)
            ),
            Implausibility::OffRoute { found, expected } => write!(
                f,
                "ego off its route: leaving by the {} road, not its route's {}",
                name(*found),
                name(*expected)
            ),
            Implausibility::Reversing { metres } => write!(
                f,
                "ego moving backwards: {metres:.1} m back from its stop line since the last frame"
            ),
            Implausibility::EgoJump { metres, seconds } => write!(
                f,
                "ego position jump: {metres:.1} m in {seconds:.2} s, beyond what a vehicle can move"
            ),
            Implausibility::ObjectJump {
                id,
                metres,
                seconds,
            } => write!(
                f,
                "object position jump: object {id} moved {metres:.1} m in {seconds:.2} s, beyond what a road user can move"
            ),
        }
    }
}

/// Where the ego was at the last frame.
#[derive(Clone, Copy, Debug)]
struct EgoFix {
    t: f64,
    x: f64,
    y: f64,
    /// Arc length from its stop line, while on its approach.
    s: Option<f64>,
}

/// One session's plausibility check: its junction, approach and route, and where the ego
/// and the listed objects were last.
#[derive(Clone, Debug)]
pub struct PlausibilityCheck {
    limits: PlausibilityLimits,
    map: IntersectionMap,
    approach: Approach,
    exit: Approach,
    ego: Option<EgoFix>,
    objects: HashMap<u64, (f64, f64, f64)>,
}

impl PlausibilityCheck {
    /// The check for an ego arriving on `approach` along `route` at `layout`.
    pub fn new(
        layout: &Layout,
        approach: Approach,
        route: Route,
        limits: PlausibilityLimits,
    ) -> Self {
        PlausibilityCheck {
            limits,
            map: IntersectionMap::new(layout),
            approach,
            exit: route.exit(approach),
            ego: None,
            objects: HashMap::new(),
        }
    }

    /// The first check `frame` (validated) fails, if any; remembers the frame's positions
    /// for the next one either way.
    pub fn check(&mut self, frame: &Frame) -> Option<Implausibility> {
        let t = frame.timestamp_s;
        let (x, y) = (frame.ego.x, frame.ego.y);
        let location = self.map.locate((x, y));
        let s = match location {
            Location::Inbound { approach, s } if approach == self.approach => Some(s),
            _ => None,
        };
        let verdict = self
            .where_the_ego_is(x, y, location)
            .or_else(|| self.how_the_ego_moved(t, x, y, s))
            .or_else(|| self.how_objects_moved(frame));
        self.remember(frame, s);
        verdict
    }

    fn where_the_ego_is(&self, x: f64, y: f64, location: Location) -> Option<Implausibility> {
        let distance_m = x.hypot(y);
        if distance_m > self.limits.extent_m {
            return Some(Implausibility::TooFar {
                distance_m,
                extent_m: self.limits.extent_m,
            });
        }
        match location {
            Location::Off => Some(Implausibility::OffTheMap { x, y }),
            Location::Inbound { approach, .. } if approach != self.approach => {
                Some(Implausibility::WrongApproach {
                    found: approach,
                    expected: self.approach,
                })
            }
            Location::Outbound { road, .. } if road != self.exit => {
                Some(Implausibility::OffRoute {
                    found: road,
                    expected: self.exit,
                })
            }
            _ => None,
        }
    }

    fn reach(&self, seconds: f64) -> f64 {
        self.limits.max_speed_mps * seconds + self.limits.jump_slack_m
    }

    fn how_the_ego_moved(&self, t: f64, x: f64, y: f64, s: Option<f64>) -> Option<Implausibility> {
        let last = self.ego?;
        let seconds = t - last.t;
        let metres = (x - last.x).hypot(y - last.y);
        if metres > self.reach(seconds) {
            return Some(Implausibility::EgoJump { metres, seconds });
        }
        match (last.s, s) {
            (Some(before), Some(now)) if before - now > self.limits.reverse_m => {
                Some(Implausibility::Reversing {
                    metres: before - now,
                })
            }
            _ => None,
        }
    }

    fn how_objects_moved(&self, frame: &Frame) -> Option<Implausibility> {
        let list = frame.objects.as_ref()?;
        list.objects.iter().find_map(|o| {
            let &(t, x, y) = self.objects.get(&o.id)?;
            let seconds = frame.timestamp_s - t;
            let metres = (o.x - x).hypot(o.y - y);
            (seconds <= self.limits.object_memory_s && metres > self.reach(seconds)).then_some(
                Implausibility::ObjectJump {
                    id: o.id,
                    metres,
                    seconds,
                },
            )
        })
    }

    fn remember(&mut self, frame: &Frame, s: Option<f64>) {
        let t = frame.timestamp_s;
        self.ego = Some(EgoFix {
            t,
            x: frame.ego.x,
            y: frame.ego.y,
            s,
        });
        let memory = self.limits.object_memory_s;
        self.objects.retain(|_, (seen, _, _)| t - *seen <= memory);
        if let Some(list) = &frame.objects {
            for o in &list.objects {
                self.objects.insert(o.id, (t, o.x, o.y));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::{EgoState, ObjectClass, ObjectList, TrackedObject};

    fn check() -> PlausibilityCheck {
        PlausibilityCheck::new(
            &Layout::default(),
            Approach::South,
            Route::Straight,
            PlausibilityLimits::default(),
        )
    }

    /// A frame at `t` with the ego at `(x, y)`.
    fn at(t: f64, x: f64, y: f64) -> Frame {
        Frame {
            timestamp_s: t,
            ego: EgoState {
                x,
                y,
                speed: 5.0,
                heading: std::f64::consts::FRAC_PI_2,
            },
            objects: Some(ObjectList::default()),
            ..Frame::default()
        }
    }

    #[test]
    fn an_ego_driving_its_route_is_plausible() {
        let mut c = check();
        // Up the south approach's inbound lane (x = +1.75), through the box, out north.
        for (k, y) in [-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0]
            .iter()
            .enumerate()
        {
            assert_eq!(c.check(&at(k as f64, 1.75, *y)), None, "at y = {y}");
        }
    }

    #[test]
    fn an_ego_elsewhere_is_not() {
        let mut c = check();
        let far = c.check(&at(0.0, 1.75, -5000.0));
        assert!(
            matches!(far, Some(Implausibility::TooFar { .. })),
            "{far:?}"
        );
        assert!(far.unwrap().to_string().contains("ego too far"));
        let mut c = check();
        // The east approach's inbound lane, then the west road's outbound lane.
        let east = c.check(&at(0.0, 20.0, 1.75));
        assert_eq!(
            east,
            Some(Implausibility::WrongApproach {
                found: Approach::East,
                expected: Approach::South
            })
        );
        assert!(
            east.unwrap()
                .to_string()
                .contains("not the session's south")
        );
        let mut c = check();
        let west = c.check(&at(0.0, -20.0, 1.75));
        assert!(
            matches!(
                west,
                Some(Implausibility::OffRoute {
                    found: Approach::West,
                    ..
                })
            ),
            "{west:?}"
        );
        let mut c = check();
        assert!(matches!(
            c.check(&at(0.0, 30.0, -30.0)),
            Some(Implausibility::OffTheMap { .. })
        ));
    }

    #[test]
    fn reversing_and_jumps_are_caught() {
        let mut c = check();
        assert_eq!(c.check(&at(0.0, 1.75, -20.0)), None);
        let back = c.check(&at(1.0, 1.75, -23.0));
        assert!(
            matches!(back, Some(Implausibility::Reversing { metres }) if (metres - 3.0).abs() < 1e-9),
            "{back:?}"
        );
        // Half a metre back is noise, not reversing.
        assert_eq!(c.check(&at(2.0, 1.75, -23.5)), None);
        // 100 m in 0.1 s is no vehicle.
        let jump = c.check(&at(2.1, 1.75, -123.5));
        assert!(
            matches!(jump, Some(Implausibility::EgoJump { .. })),
            "{jump:?}"
        );
    }

    #[test]
    fn objects_that_teleport_are_caught_and_forgotten_ones_are_not() {
        let mut c = check();
        let with = |t: f64, y: f64| {
            let mut f = at(t, 1.75, -30.0 + t);
            f.objects = Some(ObjectList {
                objects: vec![TrackedObject::moving(
                    7,
                    ObjectClass::Car,
                    (-1.75, y),
                    (0.0, -5.0),
                )],
                ..ObjectList::default()
            });
            f
        };
        assert_eq!(c.check(&with(0.0, 40.0)), None);
        assert_eq!(c.check(&with(0.1, 39.5)), None);
        let jump = c.check(&with(0.2, 10.0));
        assert!(
            matches!(jump, Some(Implausibility::ObjectJump { id: 7, .. })),
            "{jump:?}"
        );
        // Unseen for longer than the memory, the id starts afresh wherever it is.
        assert_eq!(c.check(&at(1.5, 1.75, -28.5)), None);
        assert_eq!(c.check(&with(1.6, 80.0)), None);
    }
}
