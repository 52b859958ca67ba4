//! The observations `Ω` and their likelihood `O(o | s')`.
//!
//! Perception reports, once per decision step, the ego's own state (from odometry,
//! exact), and for each other approach whether it is empty, occluded, or holds a
//! vehicle with its (noisy) zone, motion, turn signal and arrival order relative to the ego;
//! for the ego's two crosswalks whether they are clear, occupied or occluded; and a road
//! condition hint. With probability `dropout` the whole frame is lost.

use super::model::NoiseConfig;
use super::state::{Agent, Other, RowState, VEHICLE_SLOTS};
use crate::intersection::Route;
use crate::intersection::zones::{CLEARED, FAR, MID, NEAR};
use rand::{Rng, RngExt};
use serde::Serialize;

/// A turn signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cue {
    /// No signal.
    None,
    /// Left indicator.
    Left,
    /// Right indicator.
    Right,
}

impl Cue {
    /// All three.
    pub const ALL: [Cue; 3] = [Cue::None, Cue::Left, Cue::Right];

    /// The signal a driver taking `route` gives.
    pub fn of(route: Route) -> Cue {
        match route {
            Route::Straight => Cue::None,
            Route::Left => Cue::Left,
            Route::Right => Cue::Right,
        }
    }

    /// The cue perception reports of a driver taking `route`: the right one with
    /// probability `p_correct`, else one of the two wrong ones at random.
    pub fn sampled<R: Rng + ?Sized>(route: Route, p_correct: f64, rng: &mut R) -> Cue {
        if rng.random_bool(p_correct) {
            Cue::of(route)
        } else {
            // The two wrong cues in `ALL`'s order, without a list on the heap.
            let right = Cue::of(route);
            let mut wrong = Cue::ALL.into_iter().filter(|c| *c != right);
            let pick = rng.random_range(0..2);
            wrong.nth(pick).unwrap_or(right)
        }
    }
}

/// When another vehicle arrived at its line relative to the ego.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// Before the ego.
    Earlier,
    /// Together: in the same step, or within the rules' tie window.
    Tie,
    /// After the ego.
    Later,
    /// Not both have arrived.
    Unknown,
}

impl Order {
    /// The order of an arrival at `other` against one at `ego` (decision steps).
    pub fn between(other: Option<u8>, ego: Option<u8>) -> Order {
        match (other, ego) {
            (Some(o), Some(e)) if o < e => Order::Earlier,
            (Some(o), Some(e)) if o == e => Order::Tie,
            (Some(_), Some(_)) => Order::Later,
            _ => Order::Unknown,
        }
    }

    /// The order of an arrival at time `other` against one at `ego` (seconds): within
    /// `tie_window` of each other they are a tie.
    pub fn between_times(other: Option<f64>, ego: Option<f64>, tie_window: f64) -> Order {
        match (other, ego) {
            // (Frame times carry rounding: a whole window apart is not a tie.)
            (Some(o), Some(e)) if (o - e).abs() < tie_window - 1e-6 => Order::Tie,
            (Some(o), Some(e)) if o < e => Order::Earlier,
            (Some(_), Some(_)) => Order::Later,
            _ => Order::Unknown,
        }
    }

    fn rank(self) -> i8 {
        match self {
            Order::Earlier => -1,
            Order::Tie => 0,
            Order::Later => 1,
            Order::Unknown => 9,
        }
    }
}

/// What perception says about one approach.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case", tag = "view")]
pub enum VehicleView {
    /// Nobody there.
    Absent,
    /// The view is blocked: someone may be there.
    Occluded,
    /// A vehicle.
    Seen {
        /// Its zone (noisy).
        zone: i8,
        /// Whether it moves.
        moving: bool,
        /// Whether it is braking (compliant drivers brake for the line; stop-runners do
        /// not).
        decelerating: bool,
        /// Its turn signal.
        cue: Cue,
        /// Its arrival relative to the ego's.
        order: Order,
        /// It has held its line for the patience time while the ego waited at its own:
        /// whatever its order, it is letting the ego go (perception's reading; the model
        /// neither draws nor weighs it).
        yielding: bool,
    },
}

/// What perception says about one crosswalk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CrosswalkView {
    /// Nobody on it.
    Clear,
    /// A pedestrian on it.
    Occupied,
    /// The view is blocked.
    Occluded,
}

/// One decision step's observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct RowObservation {
    /// The ego's own state (from odometry: zone, motion, whether it has made its stop, and
    /// its arrival step), measured, not estimated.
    pub ego: Agent,
    /// Slot by slot, as in [`RowState::others`].
    pub vehicles: [VehicleView; VEHICLE_SLOTS],
    /// Entry and exit crosswalks.
    pub crosswalks: [CrosswalkView; 2],
    /// Whether the road looks slippery.
    pub slippery_hint: bool,
    /// Whether the frame was lost: then everything but the ego's own state is unknown.
    pub dropout: bool,
}

/// `P(observed zone | true zone)`: `zone_correct` for the right zone, `zone_adjacent` for a
/// neighbour, and what remains spread over the others.
pub fn zone_likelihood(noise: &NoiseConfig, observed: i8, truth: i8) -> f64 {
    let d = (observed - truth).abs();
    let neighbours = if truth == FAR || truth == CLEARED {
        1.0
    } else {
        2.0
    };
    match d {
        0 => noise.zone_correct,
        1 => noise.zone_adjacent,
        _ => ((1.0 - noise.zone_correct - neighbours * noise.zone_adjacent).max(0.0)
            / (6.0 - neighbours))
            .max(1e-4),
    }
}

/// `P(cue | route, compliance)`.
pub fn cue_likelihood(noise: &NoiseConfig, cue: Cue, route: Route, runner: bool) -> f64 {
    let right = if runner {
        noise.runner_cue_correct
    } else {
        noise.cue_correct
    };
    if cue == Cue::of(route) {
        right
    } else {
        (1.0 - right) / 2.0
    }
}

/// `P(observed order | true order)`: right with `order_correct`, otherwise one step off
/// (an end category stays put when pushed outwards); `Unknown` exactly when either has not
/// arrived.
pub fn order_likelihood(noise: &NoiseConfig, observed: Order, truth: Order) -> f64 {
    let c = noise.order_correct;
    match (observed, truth) {
        (Order::Unknown, Order::Unknown) => 0.999,
        (_, Order::Unknown) | (Order::Unknown, _) => 0.001,
        (o, t) if o == t && t == Order::Tie => c,
        (o, t) if o == t => c + (1.0 - c) / 2.0,
        (o, t) if (o.rank() - t.rank()).abs() == 1 => (1.0 - c) / 2.0,
        _ => 0.001,
    }
}

fn vehicle_likelihood(
    noise: &NoiseConfig,
    view: &VehicleView,
    truth: Option<&Other>,
    ego: &Agent,
) -> f64 {
    let present = truth.filter(|o| !o.agent.cleared());
    match (view, present) {
        (VehicleView::Absent, None) => 1.0 - noise.occlusion,
        (VehicleView::Occluded, _) => noise.occlusion,
        (VehicleView::Seen { .. }, None) => noise.false_positive,
        (VehicleView::Absent, Some(o)) => {
            if o.agent.zone == FAR {
                noise.far_miss
            } else {
                noise.miss
            }
        }
        (
            VehicleView::Seen {
                zone,
                moving,
                decelerating,
                cue,
                order,
                ..
            },
            Some(o),
        ) => {
            let seen = 1.0
                - noise.occlusion
                - if o.agent.zone == FAR {
                    noise.far_miss
                } else {
                    noise.miss
                };
            let motion = if *moving == o.agent.moving {
                noise.motion_correct
            } else {
                1.0 - noise.motion_correct
            };
            seen * zone_likelihood(noise, *zone, o.agent.zone)
                * motion
                * braking_likelihood(noise, *decelerating, o)
                * cue_likelihood(noise, *cue, o.route, o.runner)
                * order_likelihood(noise, *order, Order::between(o.agent.arrival, ego.arrival))
        }
    }
}

/// Whether `o` brakes in truth: a compliant driver approaching its line (mid or near zone)
/// does; a stop-runner does not. Elsewhere braking says nothing.
pub fn brakes(o: &Other) -> Option<bool> {
    let approaching = o.agent.moving && (o.agent.zone == MID || o.agent.zone == NEAR);
    approaching.then_some(!o.runner)
}

/// `P(observed braking | vehicle)`.
pub fn braking_likelihood(noise: &NoiseConfig, observed: bool, o: &Other) -> f64 {
    match brakes(o) {
        Some(truth) if truth == observed => noise.braking_correct,
        Some(_) => 1.0 - noise.braking_correct,
        None => {
            if observed {
                noise.braking_elsewhere
            } else {
                1.0 - noise.braking_elsewhere
            }
        }
    }
}

fn crosswalk_likelihood(noise: &NoiseConfig, view: CrosswalkView, occupied: bool) -> f64 {
    match (view, occupied) {
        (CrosswalkView::Occluded, _) => noise.occlusion,
        (CrosswalkView::Occupied, true) | (CrosswalkView::Clear, false) => {
            1.0 - noise.occlusion - noise.pedestrian_miss
        }
        (CrosswalkView::Clear, true) | (CrosswalkView::Occupied, false) => noise.pedestrian_miss,
    }
}

/// `O(o | s')`: the likelihood of `obs` in state `next`.
pub fn likelihood(noise: &NoiseConfig, obs: &RowObservation, next: &RowState) -> f64 {
    // The ego's own state is measured; a state that disagrees is all but ruled out (not
    // quite, so that a filter never empties on it).
    let ego = if obs.ego == next.ego { 1.0 } else { 1e-6 };
    if obs.dropout {
        return noise.dropout * ego;
    }
    let mut p = (1.0 - noise.dropout) * ego;
    for (view, truth) in obs.vehicles.iter().zip(&next.others) {
        p *= vehicle_likelihood(noise, view, truth.as_ref(), &next.ego);
    }
    for (view, remaining) in obs.crosswalks.iter().zip(&next.crosswalks) {
        p *= crosswalk_likelihood(noise, *view, *remaining > 0);
    }
    p * if obs.slippery_hint == next.slippery {
        noise.road_hint_correct
    } else {
        1.0 - noise.road_hint_correct
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zone_likelihoods_form_a_distribution() {
        let noise = NoiseConfig::default();
        for truth in -3..=3 {
            let total: f64 = (-3..=3).map(|o| zone_likelihood(&noise, o, truth)).sum();
            assert!((total - 1.0).abs() < 0.05, "zone {truth}: {total}");
        }
    }

    #[test]
    fn cue_and_order_likelihoods_form_distributions() {
        let noise = NoiseConfig::default();
        for route in Route::ALL {
            for runner in [false, true] {
                let total: f64 = Cue::ALL
                    .iter()
                    .map(|c| cue_likelihood(&noise, *c, route, runner))
                    .sum();
                assert!((total - 1.0).abs() < 1e-9);
            }
        }
        for truth in [Order::Earlier, Order::Tie, Order::Later] {
            let total: f64 = [Order::Earlier, Order::Tie, Order::Later, Order::Unknown]
                .iter()
                .map(|o| order_likelihood(&noise, *o, truth))
                .sum();
            assert!((total - 1.0).abs() < 0.05, "{truth:?}: {total}");
        }
    }

    #[test]
    fn order_between_arrivals() {
        assert_eq!(Order::between(Some(2), Some(3)), Order::Earlier);
        assert_eq!(Order::between(Some(3), Some(3)), Order::Tie);
        assert_eq!(Order::between(Some(4), Some(3)), Order::Later);
        assert_eq!(Order::between(None, Some(3)), Order::Unknown);
    }
}
