//! The rules of the road every party shares: how the intersection is controlled (its rule
//! set), and who goes first between two vehicles whose paths conflict.
//!
//! The simulator's drivers, the oracle, the FSM and the model's compliant drivers all take
//! precedence from [`Control::yields`] (and its tie-break, [`tie_break`]), so that they
//! agree on what the law says. Each party supplies its own reading of the two vehicles as
//! a [`Claim`] (the simulator in seconds, the model in steps, the FSM from its
//! observation); the rule set decides. Pedestrians on a crosswalk in a vehicle's path go
//! first under every rule set; the parties test that themselves, before precedence.
//!
//! | Rule set | Who goes first (after anyone already committed to the junction) | Source |
//! |---|---|---|
//! | [`Control::Uncontrolled`] | the earlier arrival; within [`TIE_WINDOW`], [`tie_break`] | US Uniform Vehicle Code §11-401 |
//! | [`Control::AllWayStop`] | the earlier arrival once stopped; within the window, [`tie_break`] | UVC §11-403, MUTCD 2B.07 |
//! | [`Control::RightBeforeLeft`] | [`tie_break`], whatever the arrival: the vehicle from the right; a left turn yields to oncoming traffic. With a vehicle waiting on every arm ([`Control::standoff`]), the earliest arrival | StVO §8(1) and §9(3), Vienna Convention art. 18 |
//! | [`Control::PriorityNorthSouth`], [`Control::PriorityEastWest`] | a vehicle on the priority road; on it, a left turn yields to oncoming traffic; between the stop-controlled minor arms, the earlier stop, then [`tie_break`] | UVC §11-403(b), StVO §8(1) and Zeichen 306 |

use super::{Approach, ArmControl, ConflictTable, Layout, Route, TrafficSide};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// How the intersection is controlled: the rule set that decides precedence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// No signs, first come first served: the earlier arrival goes first, and on a tie the
    /// vehicle on the right (US uncontrolled intersections).
    Uncontrolled,
    /// Stop signs on every approach: stop, then go in order of arrival.
    AllWayStop,
    /// No signs, right before left: the vehicle from the right goes first whoever arrived
    /// first (continental Europe).
    RightBeforeLeft,
    /// The north–south road has priority; the east and west arms have stop signs (a
    /// two-way stop).
    PriorityNorthSouth,
    /// The east–west road has priority; the north and south arms have stop signs.
    PriorityEastWest,
}

/// A value by the name it has on the wire (`priority_north_south`), for messages.
pub trait WireName {
    /// Its name on the wire (empty if it does not serialise to a string).
    fn wire_name(&self) -> String;
}

impl<T: Serialize> WireName for T {
    fn wire_name(&self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default()
    }
}

/// Arrivals at the line closer than this (seconds) count as simultaneous, and go to
/// [`tie_break`].
pub const TIE_WINDOW: f64 = 1.0;

/// How long a vehicle with precedence holds its line while the other waits at its own
/// before it is read as letting the other go, seconds: the default of both perception's
/// reading and the safety check's (`SafetyLimits::patience_s`).
pub const PATIENCE_S: f64 = 3.0;

/// One vehicle as a party to the precedence rules, read by whoever asks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Claim {
    /// Its approach.
    pub approach: Approach,
    /// Its route through the junction.
    pub route: Route,
    /// Past its line or unable to stop before it: it goes, whatever the rules say.
    pub committed: bool,
    /// When it arrived at its line, or is expected to (for a stop-controlled arm, once it
    /// has stopped), in the asking party's time unit.
    pub arrival: f64,
}

/// The asking party's time: now, the tie window and how far ahead a vehicle takes part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrderClock {
    /// The current time.
    pub now: f64,
    /// Arrivals within this of each other are a tie.
    pub tie_window: f64,
    /// A vehicle not committed whose expected arrival is more than this ahead takes no
    /// part in the order.
    pub horizon: f64,
    /// Right before left names no first: a vehicle waits on every arm
    /// ([`Control::standoff`]). The earliest arrival then goes (ties by [`tie_break`]).
    pub standoff: bool,
    /// The side traffic keeps to, which says whose hand wins a tie and which turn crosses
    /// oncoming traffic ([`tie_break_on`]).
    pub traffic: TrafficSide,
}

impl Control {
    /// Every rule set.
    pub const ALL: [Control; 5] = [
        Control::Uncontrolled,
        Control::AllWayStop,
        Control::RightBeforeLeft,
        Control::PriorityNorthSouth,
        Control::PriorityEastWest,
    ];

    /// Whether `approach` is a priority road.
    pub fn is_priority(self, approach: Approach) -> bool {
        let north_south = matches!(approach, Approach::North | Approach::South);
        match self {
            Control::PriorityNorthSouth => north_south,
            Control::PriorityEastWest => !north_south,
            _ => false,
        }
    }

    /// Whether traffic on `approach` must come to a full stop at its line.
    pub fn must_stop(self, approach: Approach) -> bool {
        match self {
            Control::AllWayStop => true,
            Control::PriorityNorthSouth | Control::PriorityEastWest => !self.is_priority(approach),
            Control::Uncontrolled | Control::RightBeforeLeft => false,
        }
    }

    /// Whether traffic on `approach` has neither a sign nor priority (it slows and looks
    /// on its approach).
    pub fn unsigned(self, approach: Approach) -> bool {
        !self.must_stop(approach) && !self.is_priority(approach)
    }

    /// The sign the rule set puts on `approach` where the layout gives none.
    pub fn default_sign(self, approach: Approach) -> ArmControl {
        if self.is_priority(approach) {
            ArmControl::Priority
        } else if self.must_stop(approach) {
            ArmControl::Stop
        } else {
            ArmControl::None
        }
    }

    /// The sign on `approach` at `layout`: the arm's own, else the rule set's default.
    pub fn sign_at(self, layout: &Layout, approach: Approach) -> ArmControl {
        layout
            .arm(approach)
            .control
            .unwrap_or(self.default_sign(approach))
    }

    /// Whether traffic on `approach` at `layout` must come to a full stop at its line: a
    /// minor arm of a priority road may carry a yield sign instead of a stop sign.
    pub fn must_stop_at(self, layout: &Layout, approach: Approach) -> bool {
        self.sign_at(layout, approach) == ArmControl::Stop
    }

    /// Whether traffic on `approach` at `layout` slows and looks, rather than stopping or
    /// having priority (no sign, or a yield sign).
    pub fn slows_at(self, layout: &Layout, approach: Approach) -> bool {
        matches!(
            self.sign_at(layout, approach),
            ArmControl::None | ArmControl::Yield
        )
    }

    /// Checks that the signs `layout` gives its arms agree with this rule set: none under
    /// first come first served and right before left, stop signs at an all-way stop, and
    /// under a priority road the priority on its two arms and a stop or yield sign on
    /// the others. The error names the arm's field.
    pub fn check_signs(self, layout: &Layout) -> Result<(), String> {
        for (i, arm) in layout.spec().arms.iter().flatten().enumerate() {
            let Some(sign) = arm.control else { continue };
            let want = self.default_sign(arm.approach);
            let fits = sign == want
                || (want == ArmControl::Stop
                    && sign == ArmControl::Yield
                    && !matches!(self, Control::AllWayStop));
            if !fits {
                let name = |v: &dyn WireName| v.wire_name();
                return Err(format!(
                    "junction.arms[{i}].control: {} on the {} arm does not fit the rule set {}, which puts {} there",
                    name(&sign),
                    name(&arm.approach),
                    name(&self),
                    name(&want),
                ));
            }
        }
        Ok(())
    }

    /// Whether the precedence of the rows depends on which approach the ego takes (the
    /// priority roads); the other rule sets look the same from every arm.
    pub fn is_symmetric(self) -> bool {
        !matches!(
            self,
            Control::PriorityNorthSouth | Control::PriorityEastWest
        )
    }

    /// Whether the vehicles `claims` are in a standoff under this rule set: under right
    /// before left, every vehicle not committed and within the horizon must yield to
    /// another on a conflicting path (a vehicle on every arm, or a cycle through a left
    /// turn's duty to oncoming traffic). The traffic codes leave it to the drivers; the
    /// rule set resolves it by arrival, so that nobody waits forever. Never under the
    /// others, whose arrival order has no cycle.
    pub fn standoff(self, claims: &[Claim], clock: &OrderClock, conflicts: &ConflictTable) -> bool {
        if self != Control::RightBeforeLeft {
            return false;
        }
        let plain = OrderClock {
            standoff: false,
            ..*clock
        };
        let waiting: Vec<&Claim> = claims
            .iter()
            .filter(|c| !c.committed && c.arrival <= clock.now + clock.horizon)
            .collect();
        waiting.len() >= 2
            && waiting.iter().enumerate().all(|(i, me)| {
                waiting.iter().enumerate().any(|(j, other)| {
                    i != j
                        && conflicts
                            .conflict(me.approach, me.route, other.approach, other.route)
                            .is_some()
                        && self.yields(me, other, &plain)
                })
            })
    }

    /// Whether `me` must let `other` go first, their paths conflicting: a committed
    /// vehicle goes first; one expected beyond the clock's horizon takes no part; then the
    /// rule set decides (see the module's table).
    pub fn yields(self, me: &Claim, other: &Claim, clock: &OrderClock) -> bool {
        self.precedence(me, other, clock).is_some()
    }

    /// Why `me` must let `other` go first ([`Control::yields`]), naming the rule that
    /// decided it; `None` where `me` goes first or `other` takes no part.
    pub fn precedence(self, me: &Claim, other: &Claim, clock: &OrderClock) -> Option<Precedence> {
        match (me.committed, other.committed) {
            (true, false) => return None,
            (false, true) => return Some(Precedence::Committed),
            _ => {}
        }
        if other.arrival > clock.now + clock.horizon {
            return None;
        }
        let tie = || {
            tie_rule(
                clock.traffic,
                me.approach,
                me.route,
                other.approach,
                other.route,
            )
        };
        let by_arrival = || {
            if other.arrival + clock.tie_window < me.arrival {
                (Ordering::Greater, Precedence::EarlierArrival)
            } else if me.arrival + clock.tie_window < other.arrival {
                (Ordering::Less, Precedence::EarlierArrival)
            } else {
                tie()
            }
        };
        let (order, rule) = match self {
            Control::Uncontrolled | Control::AllWayStop => by_arrival(),
            Control::RightBeforeLeft if clock.standoff => by_arrival(),
            Control::RightBeforeLeft => tie(),
            Control::PriorityNorthSouth | Control::PriorityEastWest => {
                match (
                    self.is_priority(me.approach),
                    self.is_priority(other.approach),
                ) {
                    (true, false) => (Ordering::Less, Precedence::PriorityRoad),
                    (false, true) => (Ordering::Greater, Precedence::PriorityRoad),
                    (true, true) => tie(),
                    (false, false) => by_arrival(),
                }
            }
        };
        (order == Ordering::Greater).then_some(rule)
    }
}

/// The rule by which one vehicle goes before another ([`Control::precedence`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Precedence {
    /// It is past its line or cannot stop before it: it goes, whatever the rules say.
    Committed,
    /// It arrived at its line (stopped, at a stop sign) before the other, by more than
    /// the tie window.
    EarlierArrival,
    /// It comes from the priority hand: the right under right-hand traffic, the left
    /// under left-hand traffic.
    PriorityHand,
    /// The other turns across its path from the opposite approach (a left turn under
    /// right-hand traffic, a right turn under left-hand traffic).
    OncomingTraffic,
    /// It is on the priority road and the other is not.
    PriorityRoad,
    /// Nothing else decided: the fixed order of approaches, clockwise from north.
    ApproachOrder,
}

/// Tie-break between two vehicles that arrived together: `Less` if `a` goes first.
///
/// The vehicle on the right goes first; between opposite approaches, a left turn yields to
/// traffic going straight or turning right; a remaining tie goes to the approach that comes
/// first clockwise from north.
///
/// ```
/// use rowguard::intersection::{Approach, Route, tie_break};
/// use std::cmp::Ordering;
///
/// // Arriving from the south, the vehicle from the east is on the right: it goes first.
/// let ego_first = tie_break(Approach::South, Route::Straight, Approach::East, Route::Straight);
/// assert_eq!(ego_first, Ordering::Greater);
/// // Between opposite approaches the left turn waits for the one going straight.
/// let left_first = tie_break(Approach::South, Route::Left, Approach::North, Route::Straight);
/// assert_eq!(left_first, Ordering::Greater);
/// ```
pub fn tie_break(a: Approach, ra: Route, b: Approach, rb: Route) -> Ordering {
    tie_break_on(TrafficSide::Right, a, ra, b, rb)
}

/// [`tie_break`] where traffic keeps to `traffic`'s side: under left-hand traffic the
/// rules mirror, so the vehicle on the left goes first (Japan's Road Traffic Act art. 36)
/// and a right turn yields to oncoming traffic.
pub fn tie_break_on(
    traffic: TrafficSide,
    a: Approach,
    ra: Route,
    b: Approach,
    rb: Route,
) -> Ordering {
    tie_rule(traffic, a, ra, b, rb).0
}

/// [`tie_break_on`] with the rule that decided it.
fn tie_rule(
    traffic: TrafficSide,
    a: Approach,
    ra: Route,
    b: Approach,
    rb: Route,
) -> (Ordering, Precedence) {
    let (priority_hand, far_turn): (fn(Approach) -> Approach, Route) = match traffic {
        TrafficSide::Right => (Approach::right_hand, Route::Left),
        TrafficSide::Left => (Approach::left_hand, Route::Right),
    };
    if b == priority_hand(a) {
        return (Ordering::Greater, Precedence::PriorityHand);
    }
    if a == priority_hand(b) {
        return (Ordering::Less, Precedence::PriorityHand);
    }
    if b == a.opposite() {
        match (ra == far_turn, rb == far_turn) {
            (true, false) => return (Ordering::Greater, Precedence::OncomingTraffic),
            (false, true) => return (Ordering::Less, Precedence::OncomingTraffic),
            _ => {}
        }
    }
    (a.index().cmp(&b.index()), Precedence::ApproachOrder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use Approach::*;
    use Route::*;

    #[test]
    fn the_vehicle_on_the_right_goes_first() {
        // From the south, the east is on the right.
        assert_eq!(
            tie_break(South, Straight, East, Straight),
            Ordering::Greater
        );
        assert_eq!(tie_break(East, Straight, South, Straight), Ordering::Less);
    }

    #[test]
    fn between_opposite_approaches_the_left_turn_waits() {
        assert_eq!(tie_break(South, Left, North, Straight), Ordering::Greater);
        assert_eq!(tie_break(North, Right, South, Left), Ordering::Less);
        // Two straights from opposite roads: the lower index, deterministically.
        assert_eq!(tie_break(North, Straight, South, Straight), Ordering::Less);
    }

    /// A party arriving at `arrival` s (now is 0), not committed.
    fn at(approach: Approach, route: Route, arrival: f64) -> Claim {
        Claim {
            approach,
            route,
            committed: false,
            arrival,
        }
    }

    /// A party already in the junction (or unable to stop before it).
    fn inside(approach: Approach, route: Route, arrival: f64) -> Claim {
        Claim {
            committed: true,
            ..at(approach, route, arrival)
        }
    }

    /// One precedence case: its name (with the rule it comes from), the asking vehicle, the
    /// other, and whether the first must yield.
    type Case = (&'static str, Claim, Claim, bool);

    /// Checks every case of `control`'s table; returns how many there were.
    fn check(control: Control, cases: &[Case]) -> usize {
        let clock = OrderClock {
            now: 0.0,
            tie_window: TIE_WINDOW,
            horizon: 4.0,
            standoff: false,
            traffic: TrafficSide::Right,
        };
        for (name, me, other, want) in cases {
            assert_eq!(
                control.yields(me, other, &clock),
                *want,
                "{control:?}: {name}"
            );
        }
        cases.len()
    }

    #[test]
    fn first_come_first_served_with_yield_to_the_right() {
        // US Uniform Vehicle Code §11-401 (approaching at about the same time, the vehicle
        // on the left yields to the one on the right; yield to a vehicle lawfully in the
        // intersection) and §11-402 (a left turn yields to oncoming traffic).
        let cases = check(
            Control::Uncontrolled,
            &[
                (
                    "together, the other on the right",
                    at(South, Straight, 0.0),
                    at(East, Straight, 0.0),
                    true,
                ),
                (
                    "together, the other on the left",
                    at(South, Straight, 0.0),
                    at(West, Straight, 0.0),
                    false,
                ),
                (
                    "the one on the right arrived 2 s earlier",
                    at(South, Straight, 0.0),
                    at(East, Straight, -2.0),
                    true,
                ),
                (
                    "the one on the left arrived 2 s earlier",
                    at(South, Straight, 0.0),
                    at(West, Straight, -2.0),
                    true,
                ),
                (
                    "the one on the right comes 2 s later",
                    at(South, Straight, 0.0),
                    at(East, Straight, 2.0),
                    false,
                ),
                (
                    "the one on the left comes 2 s later",
                    at(South, Straight, 0.0),
                    at(West, Straight, 2.0),
                    false,
                ),
                (
                    "0.8 s apart is together: right goes",
                    at(South, Straight, 0.0),
                    at(East, Straight, 0.8),
                    true,
                ),
                (
                    "0.8 s apart is together: I am on its right",
                    at(South, Straight, 0.0),
                    at(West, Straight, -0.8),
                    false,
                ),
                (
                    "1.2 s apart is not together",
                    at(South, Straight, 0.0),
                    at(East, Straight, 1.2),
                    false,
                ),
                (
                    "turning left, the oncoming goes straight",
                    at(South, Left, 0.0),
                    at(North, Straight, 0.0),
                    true,
                ),
                (
                    "turning left, the oncoming turns right",
                    at(South, Left, 0.0),
                    at(North, Right, 0.0),
                    true,
                ),
                (
                    "straight, the oncoming turns left",
                    at(South, Straight, 0.0),
                    at(North, Left, 0.0),
                    false,
                ),
                (
                    "turning left, the oncoming came later",
                    at(South, Left, 0.0),
                    at(North, Straight, 2.0),
                    false,
                ),
                (
                    "the other is in the intersection",
                    at(South, Straight, -3.0),
                    inside(West, Straight, 0.0),
                    true,
                ),
                (
                    "I am in the intersection",
                    inside(South, Straight, 0.0),
                    at(East, Straight, -3.0),
                    false,
                ),
                (
                    "both inside: the earlier goes on",
                    inside(South, Straight, 0.0),
                    inside(East, Straight, -2.0),
                    true,
                ),
                (
                    "the right one is far off (6 s)",
                    at(South, Straight, 0.0),
                    at(East, Straight, 6.0),
                    false,
                ),
                (
                    "the right one is turning left: still the right",
                    at(South, Straight, 0.0),
                    at(East, Left, 0.0),
                    true,
                ),
                (
                    "from the east, the north is on the right",
                    at(East, Straight, 0.0),
                    at(North, Straight, 0.0),
                    true,
                ),
                (
                    "from the west, the south is on the right",
                    at(West, Right, 0.0),
                    at(South, Straight, 0.0),
                    true,
                ),
                (
                    "from the north, the east is on the left",
                    at(North, Straight, 0.0),
                    at(East, Straight, 0.0),
                    false,
                ),
                (
                    "opposite straights together: north first, by order",
                    at(South, Straight, 0.0),
                    at(North, Straight, 0.0),
                    true,
                ),
            ],
        );
        assert!(cases >= 20, "{cases} cases");
    }

    #[test]
    fn all_way_stop_in_order_of_stopping() {
        // UVC §11-403 and MUTCD §2B.07 with the state driver manuals: the first to stop
        // goes first; stopping together, the vehicle on the right; a left turn yields to
        // oncoming traffic. The arrival given is the stop (the caller adds the stop still
        // to be made to a moving vehicle's).
        let cases = check(
            Control::AllWayStop,
            &[
                (
                    "stopped together, the other on the right",
                    at(South, Straight, 0.0),
                    at(East, Straight, 0.0),
                    true,
                ),
                (
                    "stopped together, the other on the left",
                    at(South, Straight, 0.0),
                    at(West, Straight, 0.0),
                    false,
                ),
                (
                    "the left one stopped 3 s earlier",
                    at(South, Straight, 0.0),
                    at(West, Straight, -3.0),
                    true,
                ),
                (
                    "the right one stopped 3 s later",
                    at(South, Straight, 0.0),
                    at(East, Straight, 3.0),
                    false,
                ),
                (
                    "the right one is still 1.5 s from its stop",
                    at(South, Straight, 0.0),
                    at(East, Straight, 1.5),
                    false,
                ),
                (
                    "the oncoming stopped earlier",
                    at(South, Left, 0.0),
                    at(North, Straight, -2.0),
                    true,
                ),
                (
                    "turning left, the oncoming stopped together",
                    at(South, Left, 0.0),
                    at(North, Straight, 0.5),
                    true,
                ),
                (
                    "going straight, the oncoming left stopped together",
                    at(South, Straight, 0.0),
                    at(North, Left, 0.5),
                    false,
                ),
                (
                    "I stopped earlier and turn left",
                    at(South, Left, -2.0),
                    at(North, Straight, 0.0),
                    false,
                ),
                (
                    "a runner already in the box",
                    at(South, Straight, -5.0),
                    inside(East, Straight, 0.0),
                    true,
                ),
                (
                    "a runner on the left already in the box",
                    at(South, Straight, -5.0),
                    inside(West, Straight, 0.0),
                    true,
                ),
                (
                    "I have entered",
                    inside(South, Straight, 0.0),
                    at(East, Straight, -4.0),
                    false,
                ),
                (
                    "the earlier of two inside",
                    inside(South, Straight, 0.0),
                    inside(West, Straight, -1.5),
                    true,
                ),
                (
                    "the later of two inside",
                    inside(South, Straight, -1.5),
                    inside(West, Straight, 0.0),
                    false,
                ),
                (
                    "the other far up its road",
                    at(South, Straight, 0.0),
                    at(West, Straight, 8.0),
                    false,
                ),
                (
                    "from the east: the north stopped together",
                    at(East, Right, 0.0),
                    at(North, Straight, 0.0),
                    true,
                ),
                (
                    "from the east: the south stopped together",
                    at(East, Straight, 0.0),
                    at(South, Straight, 0.0),
                    false,
                ),
                (
                    "from the north: the west stopped together",
                    at(North, Left, 0.0),
                    at(West, Straight, 0.3),
                    true,
                ),
                (
                    "from the west: the east turns left, together",
                    at(West, Straight, 0.0),
                    at(East, Left, 0.0),
                    false,
                ),
                (
                    "from the west: I turn left, the east goes straight",
                    at(West, Left, 0.0),
                    at(East, Straight, 0.0),
                    true,
                ),
                (
                    "0.9 s apart is together",
                    at(South, Straight, 0.0),
                    at(West, Straight, -0.9),
                    false,
                ),
                (
                    "1.1 s apart is not",
                    at(South, Straight, 0.0),
                    at(West, Straight, -1.1),
                    true,
                ),
            ],
        );
        assert!(cases >= 20, "{cases} cases");
    }

    #[test]
    fn right_before_left_whoever_came_first() {
        // StVO §8(1) (at junctions the vehicle from the right has priority), §9(3) (a left
        // turn lets oncoming traffic through), Vienna Convention art. 18(4); arrival order
        // gives no priority. A vehicle already in the junction goes on.
        let cases = check(
            Control::RightBeforeLeft,
            &[
                (
                    "the right one comes 3 s after me",
                    at(South, Straight, 0.0),
                    at(East, Straight, 3.0),
                    true,
                ),
                (
                    "the right one arrives together",
                    at(South, Straight, 0.0),
                    at(East, Straight, 0.0),
                    true,
                ),
                (
                    "the left one was there 3 s before me",
                    at(South, Straight, 0.0),
                    at(West, Straight, -3.0),
                    false,
                ),
                (
                    "the left one together",
                    at(South, Straight, 0.0),
                    at(West, Straight, 0.0),
                    false,
                ),
                (
                    "the right one turns right",
                    at(South, Straight, 0.0),
                    at(East, Right, 2.0),
                    true,
                ),
                (
                    "the right one turns left",
                    at(South, Left, 0.0),
                    at(East, Left, 1.0),
                    true,
                ),
                (
                    "I turn right, the right one goes straight",
                    at(South, Right, 0.0),
                    at(East, Straight, 1.0),
                    true,
                ),
                (
                    "the right one is beyond the horizon",
                    at(South, Straight, 0.0),
                    at(East, Straight, 5.0),
                    false,
                ),
                (
                    "turning left, the oncoming comes later",
                    at(South, Left, -2.0),
                    at(North, Straight, 2.0),
                    true,
                ),
                (
                    "turning left, the oncoming turns right",
                    at(South, Left, 0.0),
                    at(North, Right, 1.0),
                    true,
                ),
                (
                    "straight, the oncoming turns left",
                    at(South, Straight, 1.0),
                    at(North, Left, -2.0),
                    false,
                ),
                (
                    "the left one is in the junction",
                    at(South, Straight, -2.0),
                    inside(West, Straight, 0.0),
                    true,
                ),
                (
                    "I am in the junction",
                    inside(South, Straight, 0.0),
                    at(East, Straight, 0.0),
                    false,
                ),
                (
                    "from the east, the north is on the right",
                    at(East, Straight, 0.0),
                    at(North, Straight, 2.0),
                    true,
                ),
                (
                    "from the east, the south is on the left",
                    at(East, Straight, 0.0),
                    at(South, Straight, -2.0),
                    false,
                ),
                (
                    "from the north, the west is on the right",
                    at(North, Straight, 0.0),
                    at(West, Left, 3.0),
                    true,
                ),
                (
                    "from the north, the east is on the left",
                    at(North, Straight, 0.0),
                    at(East, Straight, -3.0),
                    false,
                ),
                (
                    "from the west, the south is on the right",
                    at(West, Straight, 0.0),
                    at(South, Right, 1.0),
                    true,
                ),
                (
                    "from the west, the north is on the left",
                    at(West, Left, 0.0),
                    at(North, Straight, -1.0),
                    false,
                ),
                (
                    "from the west turning left, the east goes straight",
                    at(West, Left, 0.0),
                    at(East, Straight, 3.0),
                    true,
                ),
                (
                    "from the east going straight, the west turns left",
                    at(East, Straight, 3.0),
                    at(West, Left, 0.0),
                    false,
                ),
                (
                    "both inside: the one from the right first",
                    inside(South, Straight, 0.0),
                    inside(East, Straight, 0.0),
                    true,
                ),
            ],
        );
        assert!(cases >= 20, "{cases} cases");
    }

    #[test]
    fn a_right_before_left_standoff_goes_by_arrival() {
        let clock = OrderClock {
            now: 0.0,
            tie_window: TIE_WINDOW,
            horizon: 4.0,
            standoff: false,
            traffic: TrafficSide::Right,
        };
        let rbl = Control::RightBeforeLeft;
        let arms = |arrivals: [f64; 4]| -> Vec<Claim> {
            Approach::ALL
                .iter()
                .zip(arrivals)
                .map(|(a, t)| at(*a, Straight, t))
                .collect()
        };
        let table = ConflictTable::new(&crate::intersection::Layout::default());
        let standoff =
            |control: Control, claims: &[Claim]| control.standoff(claims, &clock, &table);
        assert!(standoff(rbl, &arms([0.0, 1.0, 2.0, 3.0])));
        let mut three = arms([0.0, 1.0, 2.0, 3.0]);
        three.pop();
        assert!(!standoff(rbl, &three), "an arm empty");
        assert!(
            !standoff(rbl, &arms([0.0, 1.0, 2.0, 6.0])),
            "one beyond the horizon"
        );
        let mut one_in = arms([0.0, 1.0, 2.0, 3.0]);
        one_in[2].committed = true;
        assert!(!standoff(rbl, &one_in), "one already in the junction");
        for other in [
            Control::Uncontrolled,
            Control::AllWayStop,
            Control::PriorityEastWest,
        ] {
            assert!(!standoff(other, &arms([0.0; 4])), "{other:?}");
        }
        // In a standoff the earlier arrival goes, ties to the right.
        let stand = OrderClock {
            standoff: true,
            ..clock
        };
        let yields = |me, other| rbl.yields(&me, &other, &stand);
        assert!(!yields(at(South, Straight, 0.0), at(East, Straight, 2.0)));
        assert!(yields(at(South, Straight, 0.0), at(West, Straight, -2.0)));
        assert!(yields(at(South, Straight, 0.0), at(East, Straight, 0.5)));
        assert!(!yields(at(South, Straight, 0.0), at(West, Straight, 0.5)));
    }

    #[test]
    fn priority_road_before_the_stop_controlled_arms() {
        // UVC §11-403(b) (after stopping, yield to vehicles on the through highway) and
        // StVO §8(1) with sign 306: the priority road goes first; on it, a left turn
        // yields to oncoming traffic (§9(3)); between the minor arms, the first to stop,
        // then the right.
        let north_south = check(
            Control::PriorityNorthSouth,
            &[
                (
                    "on the priority road, a minor car stopped earlier",
                    at(South, Straight, 0.0),
                    at(East, Straight, -5.0),
                    false,
                ),
                (
                    "on the priority road, a minor car on my left",
                    at(South, Straight, 0.0),
                    at(West, Straight, -5.0),
                    false,
                ),
                (
                    "on a minor arm, the priority car comes in 3 s",
                    at(East, Straight, -5.0),
                    at(South, Straight, 3.0),
                    true,
                ),
                (
                    "on a minor arm, the priority car from the left",
                    at(West, Straight, -5.0),
                    at(North, Straight, 2.0),
                    true,
                ),
                (
                    "on a minor arm, the priority car is far off",
                    at(East, Straight, 0.0),
                    at(North, Straight, 7.0),
                    false,
                ),
                (
                    "on a minor arm turning right, the priority car",
                    at(East, Right, -3.0),
                    at(North, Straight, 1.0),
                    true,
                ),
                (
                    "on the priority road turning left, oncoming straight",
                    at(South, Left, 0.0),
                    at(North, Straight, 2.0),
                    true,
                ),
                (
                    "on the priority road turning left, oncoming right",
                    at(South, Left, -2.0),
                    at(North, Right, 1.0),
                    true,
                ),
                (
                    "on the priority road straight, oncoming turns left",
                    at(North, Straight, 1.0),
                    at(South, Left, -2.0),
                    false,
                ),
                (
                    "minor arms: the other stopped earlier",
                    at(East, Straight, 0.0),
                    at(West, Straight, -2.0),
                    true,
                ),
                (
                    "minor arms: the other stops later",
                    at(East, Straight, 0.0),
                    at(West, Straight, 2.0),
                    false,
                ),
                (
                    "minor arms together: I turn left, it goes straight",
                    at(East, Left, 0.0),
                    at(West, Straight, 0.0),
                    true,
                ),
                (
                    "minor arms together: I go straight, it turns left",
                    at(East, Straight, 0.0),
                    at(West, Left, 0.0),
                    false,
                ),
                (
                    "a minor car already in the junction",
                    at(South, Straight, 0.0),
                    inside(East, Straight, -1.0),
                    true,
                ),
                (
                    "I am in the junction from a minor arm",
                    inside(West, Straight, 0.0),
                    at(North, Straight, 0.5),
                    false,
                ),
                (
                    "the priority car came before me, minor",
                    at(West, Left, 0.0),
                    at(South, Straight, -1.0),
                    true,
                ),
            ],
        );
        let east_west = check(
            Control::PriorityEastWest,
            &[
                (
                    "on the priority road, a minor car stopped earlier",
                    at(East, Straight, 0.0),
                    at(North, Straight, -5.0),
                    false,
                ),
                (
                    "on a minor arm, the priority car comes in 3 s",
                    at(South, Straight, -5.0),
                    at(East, Straight, 3.0),
                    true,
                ),
                (
                    "on a minor arm, the priority car from the left",
                    at(South, Left, -5.0),
                    at(West, Straight, 2.0),
                    true,
                ),
                (
                    "on the priority road turning left, oncoming straight",
                    at(West, Left, 0.0),
                    at(East, Straight, 2.0),
                    true,
                ),
                (
                    "minor arms: the other stopped earlier",
                    at(North, Straight, 0.0),
                    at(South, Straight, -2.0),
                    true,
                ),
                (
                    "minor arms: I stopped earlier",
                    at(North, Straight, -2.0),
                    at(South, Left, 0.0),
                    false,
                ),
            ],
        );
        assert!(
            north_south + east_west >= 20,
            "{north_south} + {east_west} cases"
        );
    }

    #[test]
    fn the_rule_sets_say_who_stops_and_who_has_priority() {
        for a in Approach::ALL {
            assert!(Control::AllWayStop.must_stop(a));
            assert!(!Control::Uncontrolled.must_stop(a) && Control::Uncontrolled.unsigned(a));
            assert!(!Control::RightBeforeLeft.must_stop(a) && Control::RightBeforeLeft.unsigned(a));
        }
        let ns = Control::PriorityNorthSouth;
        assert!(ns.is_priority(North) && ns.is_priority(South) && !ns.must_stop(South));
        assert!(ns.must_stop(East) && ns.must_stop(West) && !ns.unsigned(East));
        let ew = Control::PriorityEastWest;
        assert!(ew.is_priority(East) && ew.must_stop(North) && !ew.is_symmetric());
        assert!(Control::ALL.iter().filter(|c| c.is_symmetric()).count() == 3);
    }

    #[test]
    fn under_left_hand_traffic_the_rules_mirror() {
        let clock = OrderClock {
            now: 0.0,
            tie_window: TIE_WINDOW,
            horizon: 4.0,
            standoff: false,
            traffic: TrafficSide::Left,
        };
        // Japan's Road Traffic Act art. 36: on a tie the vehicle from the left goes first;
        // art. 37: a right turn yields to oncoming traffic.
        let cases = [
            (
                "together, the other on the left",
                at(South, Straight, 0.0),
                at(West, Straight, 0.0),
                true,
            ),
            (
                "together, the other on the right",
                at(South, Straight, 0.0),
                at(East, Straight, 0.0),
                false,
            ),
            (
                "the right turn waits for oncoming traffic",
                at(South, Right, 0.0),
                at(North, Straight, 0.0),
                true,
            ),
            (
                "the oncoming right turn waits for the left turn",
                at(South, Left, 0.0),
                at(North, Right, 0.0),
                false,
            ),
            (
                "first come first served still",
                at(South, Straight, 0.0),
                at(East, Straight, -2.0),
                true,
            ),
        ];
        for (name, me, other, want) in cases {
            assert_eq!(
                Control::Uncontrolled.yields(&me, &other, &clock),
                want,
                "{name}"
            );
        }
        assert!(
            Control::RightBeforeLeft.yields(
                &at(South, Straight, -3.0),
                &at(West, Straight, 0.0),
                &clock
            ),
            "left before right: the one on the left goes even if later"
        );
    }

    #[test]
    fn arm_signs_refine_the_rule_set_and_must_agree_with_it() {
        use crate::intersection::{ArmControl, ArmSpec, JunctionSpec, Layout};
        let with = |approach: Approach, sign: ArmControl| {
            let mut arms: Vec<ArmSpec> = Approach::ALL.iter().map(|&a| ArmSpec::new(a)).collect();
            arms[approach.index()].control = Some(sign);
            Layout::new(&JunctionSpec {
                arms: Some(arms),
                ..Default::default()
            })
            .unwrap()
        };
        // A yield sign on a minor arm of a priority road: no full stop there.
        let l = with(East, ArmControl::Yield);
        let p = Control::PriorityNorthSouth;
        assert!(p.check_signs(&l).is_ok());
        assert!(!p.must_stop_at(&l, East) && p.must_stop_at(&l, West));
        assert!(p.slows_at(&l, East) && !p.slows_at(&l, North));
        // Signs that contradict the rule set are refused, naming the arm.
        let e = p.check_signs(&with(North, ArmControl::Stop)).unwrap_err();
        assert!(e.contains("arms[0].control"), "{e}");
        assert!(
            Control::AllWayStop
                .check_signs(&with(East, ArmControl::Yield))
                .is_err()
        );
        assert!(
            Control::Uncontrolled
                .check_signs(&with(East, ArmControl::Stop))
                .is_err()
        );
        assert!(
            Control::AllWayStop
                .check_signs(&with(East, ArmControl::Stop))
                .is_ok()
        );
    }
}
