//! Why a decision is what it is: the road user (by the frame's track id), the rule and the
//! time gap that decided it, read after the fact from what the step saw.
//!
//! The explanation decides nothing. It reads the observation as the rules do (the FSM's
//! reading, [`observed_precedence`]), the safety check's gaps for every road user it
//! tested, and the planner's intent marginals, and names the first cause that applies, in
//! the FSM's order of priority: a veto, the ego already in the box, a pedestrian on the
//! ego's crosswalk, a stop sign not yet served, a vehicle with precedence, an approach that
//! cannot be seen, a road user the belief cannot rule out. A GO names the nearest road
//! user tested, with its gap.

use crate::intersection::zones::IN_BOX;
use crate::intersection::{Approach, Precedence, TrafficSide, WireName};
use crate::perception::SeenTracks;
use crate::planners::Decision;
use crate::pomdp::right_of_way::{
    CrosswalkView, RowAction, RowModel, RowObservation, VEHICLE_SLOTS, VehicleView,
    observed_precedence,
};
use crate::safety::{SafetyVerdict, TestedGap, Threat};
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// The rule that decided a decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum DecisionRule {
    /// GO: no road user has precedence over the ego.
    Clear,
    /// GO: the ego is in the junction and clears it.
    EgoInJunction,
    /// A pedestrian is on one of the ego's crosswalks.
    PedestrianOnCrosswalk,
    /// The ego's stop sign is not yet served: it has not stopped at its line.
    StopSign,
    /// A vehicle is already in the junction (or cannot stop before it).
    VehicleInJunction,
    /// A vehicle arrived at its line first.
    EarlierArrival,
    /// A vehicle comes from the priority hand (the right, or the left under left-hand
    /// traffic).
    PrecedenceToTheRight,
    /// The ego turns across an oncoming vehicle's path.
    OncomingTraffic,
    /// A vehicle is on the priority road.
    PriorityRoad,
    /// A vehicle goes first by the fixed order of approaches (a tie nothing else broke).
    ApproachOrder,
    /// An approach or crosswalk the ego's path crosses cannot be seen.
    Occlusion,
    /// The belief cannot rule out that a road user will not yield.
    UncertainIntent,
    /// Nothing to name: the planner's values favour waiting.
    Caution,
    /// The safety check turned the planner's recommendation down.
    SafetyCheck,
    /// The answer is the pipeline's fallback (deadline, stale or implausible input).
    Fallback,
}

impl DecisionRule {
    fn of(p: Precedence) -> Self {
        match p {
            Precedence::Committed => DecisionRule::VehicleInJunction,
            Precedence::EarlierArrival => DecisionRule::EarlierArrival,
            Precedence::PriorityHand => DecisionRule::PrecedenceToTheRight,
            Precedence::OncomingTraffic => DecisionRule::OncomingTraffic,
            Precedence::PriorityRoad => DecisionRule::PriorityRoad,
            Precedence::ApproachOrder => DecisionRule::ApproachOrder,
        }
    }
}

/// What decided one decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Explanation {
    /// The rule.
    pub rule: DecisionRule,
    /// The road user it names, by the frame's track id (absent for a rule about the ego,
    /// an approach nobody can see, or a road user the belief holds but no frame shows).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<u64>,
    /// The approach (or, for a crosswalk, the road) the rule is about.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<Approach>,
    /// The road user's earliest entry to a conflict area of the ego's path less the ego's
    /// exit from it, were the ego to go now, seconds (negative: both could be there).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_gap_s: Option<f64>,
    /// For [`DecisionRule::UncertainIntent`]: the belief's probability that the road user
    /// does not yield.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// The same, in words.
    pub text: String,
}

impl Explanation {
    /// The explanation of a fallback answer whose reason is `text`.
    pub fn fallback(text: String) -> Self {
        Explanation {
            rule: DecisionRule::Fallback,
            track_id: None,
            approach: None,
            time_gap_s: None,
            probability: None,
            text,
        }
    }
}

/// What a step saw, for [`explain`].
pub struct StepView<'a> {
    /// The session's model.
    pub model: &'a RowModel,
    /// The observation decided on.
    pub obs: &'a RowObservation,
    /// Whose tracks the observation shows.
    pub seen: &'a SeenTracks,
    /// The action the driver is told.
    pub action: RowAction,
    /// The planner's decision (absent for a fallback).
    pub decision: Option<&'a Decision<RowAction>>,
    /// The safety check's verdict.
    pub safety: &'a SafetyVerdict,
}

/// A belief probability of not yielding above this names the road user.
const UNCERTAIN: f64 = 0.05;

/// The explanation of a step's action (see the module's doc); `fallback` is the fallback's
/// text when the answer is one.
pub fn explain(view: &StepView<'_>, fallback: Option<String>) -> Explanation {
    let base = |rule| Explanation {
        rule,
        track_id: None,
        approach: None,
        time_gap_s: None,
        probability: None,
        text: String::new(),
    };
    let mut e = if let Some(why) = fallback {
        Explanation::fallback(why)
    } else if let Some(veto) = &view.safety.veto {
        Explanation {
            track_id: veto.threat.track_id(),
            approach: phantom_approach(&veto.threat),
            time_gap_s: Some(veto.gap_s),
            text: veto.to_string(),
            ..base(DecisionRule::SafetyCheck)
        }
    } else if view.obs.ego.zone <= IN_BOX && view.action == RowAction::Go {
        base(DecisionRule::EgoInJunction)
    } else if view.action == RowAction::Go {
        match nearest(&view.safety.gaps) {
            Some(g) => Explanation {
                track_id: g.threat.track_id(),
                approach: phantom_approach(&g.threat),
                time_gap_s: Some(g.gap_s),
                ..base(DecisionRule::Clear)
            },
            None => base(DecisionRule::Clear),
        }
    } else {
        waiting(view, base)
    };
    if e.text.is_empty() {
        e.text = words(&e, view);
    }
    e
}

/// Why the ego waits (STOP or YIELD), in the FSM's order of priority.
fn waiting(view: &StepView<'_>, base: impl Fn(DecisionRule) -> Explanation) -> Explanation {
    let (model, obs) = (view.model, view.obs);
    let ego = model.context.ego_approach;
    let roads = [ego, model.context.ego_route.exit(ego)];
    let gap_of = |threat: Threat| {
        view.safety
            .gaps
            .iter()
            .find(|g| g.threat == threat)
            .map(|g| g.gap_s)
    };
    if let Some(k) = obs
        .crosswalks
        .iter()
        .position(|c| *c == CrosswalkView::Occupied)
    {
        let track_id = view.seen.crosswalks[k];
        return Explanation {
            track_id,
            approach: Some(roads[k]),
            time_gap_s: track_id.and_then(|id| gap_of(Threat::Pedestrian { track_id: id })),
            ..base(DecisionRule::PedestrianOnCrosswalk)
        };
    }
    if model.must_stop(ego) && !obs.ego.stopped_once {
        return Explanation {
            approach: Some(ego),
            ..base(DecisionRule::StopSign)
        };
    }
    // The vehicle with precedence that is nearest in time (the first, where none was
    // tested).
    let gap_in =
        |k: usize| view.seen.vehicles[k].and_then(|id| gap_of(Threat::Vehicle { track_id: id }));
    let first = (0..VEHICLE_SLOTS)
        .filter_map(|k| observed_precedence(model, obs, k).map(|p| (k, p)))
        .min_by(|a, b| {
            let (ga, gb) = (gap_in(a.0), gap_in(b.0));
            ga.unwrap_or(f64::INFINITY)
                .total_cmp(&gb.unwrap_or(f64::INFINITY))
        });
    if let Some((k, p)) = first {
        return Explanation {
            track_id: view.seen.vehicles[k],
            approach: Some(model.slot_approach(k)),
            time_gap_s: gap_in(k),
            ..base(DecisionRule::of(p))
        };
    }
    if let Some(k) = (0..VEHICLE_SLOTS).find(|&k| {
        obs.vehicles[k] == VehicleView::Occluded
            && gap_of(Threat::Phantom {
                approach: model.slot_approach(k),
            })
            .is_some()
    }) {
        let approach = model.slot_approach(k);
        return Explanation {
            approach: Some(approach),
            time_gap_s: gap_of(Threat::Phantom { approach }),
            ..base(DecisionRule::Occlusion)
        };
    }
    if let Some(k) = obs
        .crosswalks
        .iter()
        .position(|c| *c == CrosswalkView::Occluded)
    {
        return Explanation {
            approach: Some(roads[k]),
            ..base(DecisionRule::Occlusion)
        };
    }
    // The road user the belief is least sure will yield.
    let doubt = view
        .decision
        .into_iter()
        .flat_map(|d| &d.intents)
        .filter_map(|m| {
            let p = 1.0 - m.probabilities.first().copied()?;
            (m.subject < VEHICLE_SLOTS && m.presence * p > UNCERTAIN).then_some((m.subject, p))
        });
    if let Some((k, p)) = doubt.max_by(|a, b| a.1.total_cmp(&b.1)) {
        return Explanation {
            track_id: view.seen.vehicles[k],
            approach: Some(model.slot_approach(k)),
            time_gap_s: gap_in(k),
            probability: Some(p),
            ..base(DecisionRule::UncertainIntent)
        };
    }
    base(DecisionRule::Caution)
}

fn phantom_approach(threat: &Threat) -> Option<Approach> {
    match threat {
        Threat::Phantom { approach } => Some(*approach),
        _ => None,
    }
}

fn nearest(gaps: &[TestedGap]) -> Option<&TestedGap> {
    gaps.iter().min_by(|a, b| a.gap_s.total_cmp(&b.gap_s))
}

/// The explanation in words.
fn words(e: &Explanation, view: &StepView<'_>) -> String {
    let at = e.approach.map(|a| a.wire_name()).unwrap_or_default();
    let vehicle = match e.track_id {
        Some(id) => format!("vehicle {id} from the {at}"),
        None => format!("a vehicle from the {at}"),
    };
    let hand = match view.model.layout().traffic() {
        TrafficSide::Right => "right",
        TrafficSide::Left => "left",
    };
    let mut text = match e.rule {
        DecisionRule::Clear => "no road user has precedence over the ego".to_string(),
        DecisionRule::EgoInJunction => "the ego is in the junction: clearing it".to_string(),
        DecisionRule::PedestrianOnCrosswalk => match e.track_id {
            Some(id) => format!("pedestrian {id} is on the {at} crosswalk"),
            None => format!("a pedestrian is on the {at} crosswalk"),
        },
        DecisionRule::StopSign => {
            format!("the stop sign on the {at} approach is not yet served: stop at the line")
        }
        DecisionRule::VehicleInJunction => format!("{vehicle} is already in the junction"),
        DecisionRule::EarlierArrival => format!("{vehicle} arrived first"),
        DecisionRule::PrecedenceToTheRight => {
            format!("{vehicle} is on the {hand} and has precedence")
        }
        DecisionRule::OncomingTraffic => {
            format!("{vehicle} is oncoming and the ego turns across its path")
        }
        DecisionRule::PriorityRoad => format!("{vehicle} is on the priority road"),
        DecisionRule::ApproachOrder => {
            format!("{vehicle} goes first by the fixed order of approaches")
        }
        DecisionRule::Occlusion => format!("the {at} approach or crosswalk cannot be seen"),
        DecisionRule::UncertainIntent => format!(
            "{vehicle} may not yield (belief {:.2})",
            e.probability.unwrap_or(0.0)
        ),
        DecisionRule::Caution => "no road user to name: the planner favours waiting".into(),
        DecisionRule::SafetyCheck | DecisionRule::Fallback => String::new(),
    };
    if e.rule == DecisionRule::Clear
        && let Some(id) = e.track_id
    {
        let _ = write!(text, "; nearest tested: road user {id}");
    }
    if let Some(gap) = e.time_gap_s {
        let _ = write!(text, "; time gap {gap:+.1} s");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Control, Route};
    use crate::pipeline::{PlannerKind, QmdpCache, SessionDefaults, SessionPipeline};
    use crate::pomdp::right_of_way::{RowConfig, RowContext};
    use crate::sensors::{EgoState, Frame, ObjectClass, ObjectList, TrackedObject};
    use std::f64::consts::{FRAC_PI_2, PI};

    fn pipeline(control: Control) -> SessionPipeline {
        pipeline_with(control, &SessionDefaults::default())
    }

    /// An FSM session under `control` for the ego from the south going straight.
    fn pipeline_with(control: Control, defaults: &SessionDefaults) -> SessionPipeline {
        let model = RowModel::new(
            RowContext {
                control,
                ego_approach: Approach::South,
                ego_route: Route::Straight,
            },
            RowConfig::default(),
        );
        SessionPipeline::new(PlannerKind::Fsm, model, 3, defaults, &QmdpCache::default()).unwrap()
    }

    /// The ego stopped with its front 0.5 m short of the south line, and `objects`.
    fn frame(t: f64, objects: Vec<TrackedObject>) -> Frame {
        Frame {
            timestamp_s: t,
            ego: EgoState {
                x: 1.75,
                y: -10.25,
                speed: 0.0,
                heading: FRAC_PI_2,
            },
            objects: Some(ObjectList {
                objects,
                ..ObjectList::default()
            }),
            ..Frame::default()
        }
    }

    fn object(id: u64, class: ObjectClass, (x, y): (f64, f64), vx: f64) -> TrackedObject {
        TrackedObject {
            id,
            class,
            x,
            y,
            vx,
            vy: 0.0,
            heading: if vx < 0.0 { PI } else { 0.0 },
            covariance: Vec::new(),
            turn_signal: Default::default(),
            length: None,
            width: None,
            existence_probability: None,
        }
    }

    /// A car on the east arm's inbound lane, heading west.
    fn car(id: u64, (x, y): (f64, f64), vx: f64) -> TrackedObject {
        TrackedObject {
            heading: PI,
            ..object(id, ObjectClass::Car, (x, y), vx)
        }
    }

    /// The explanation of the last of three frames a second apart.
    fn explained(control: Control, objects: impl Fn(f64) -> Vec<TrackedObject>) -> Explanation {
        let mut p = pipeline(control);
        let mut last = None;
        for t in 0..3 {
            let f = frame(t as f64, objects(t as f64));
            let obs = p.perceive(&f);
            last = Some(p.step(&obs, f.timestamp_s).unwrap());
        }
        last.unwrap().explanation
    }

    #[test]
    fn a_car_on_the_right_is_named_by_its_track_id_with_the_rule_and_gap() {
        // Right before left: the car stopped at the east line goes first.
        let e = explained(Control::RightBeforeLeft, |_| {
            vec![car(900_004, (10.25, 1.75), 0.0)]
        });
        assert_eq!(e.rule, DecisionRule::PrecedenceToTheRight, "{e:?}");
        assert_eq!(
            (e.track_id, e.approach),
            (Some(900_004), Some(Approach::East))
        );
        assert!(e.time_gap_s.is_some_and(f64::is_finite), "{e:?}");
        assert!(
            e.text.contains("vehicle 900004 from the east"),
            "{}",
            e.text
        );
    }

    #[test]
    fn an_earlier_arrival_is_named_and_a_later_one_is_not() {
        // All-way stop: the east car stopped at its line from 0 s; the ego arrives at 2 s.
        let mut p = pipeline(Control::AllWayStop);
        let east = || vec![car(31, (10.25, 1.75), 0.0)];
        for t in 0..2 {
            let mut f = frame(t as f64, east());
            f.ego.y = -20.0 + 4.0 * t as f64;
            f.ego.speed = 4.0;
            let obs = p.perceive(&f);
            p.step(&obs, f.timestamp_s).unwrap();
        }
        let mut r = None;
        for t in 2..5 {
            let f = frame(t as f64, east());
            let obs = p.perceive(&f);
            r = Some(p.step(&obs, f.timestamp_s).unwrap());
        }
        let e = r.unwrap().explanation;
        assert_eq!(e.rule, DecisionRule::EarlierArrival, "{e:?}");
        assert_eq!(e.track_id, Some(31));
    }

    #[test]
    fn a_car_standing_a_little_over_its_line_came_first_not_in_the_junction() {
        // First come, first served: the east car stands with its front 0.6 m over its
        // line from 0 s; the ego rolls into its own line zone and has not stopped yet.
        let rule = |over: f64| {
            // The planner's own reading, without the check's veto of its YIELD creep.
            let mut defaults = SessionDefaults::default();
            defaults.safety.enabled = false;
            let mut p = pipeline_with(Control::Uncontrolled, &defaults);
            let mut r = None;
            for t in 0..5 {
                let mut f = frame(t as f64, vec![car(41, (9.75 - over, 1.75), 0.0)]);
                f.ego.y = -22.75 + 3.0 * t as f64;
                f.ego.speed = 3.0 - 0.375 * t as f64;
                let obs = p.perceive(&f);
                r = Some(p.step(&obs, f.timestamp_s).unwrap());
            }
            let r = r.unwrap();
            assert_eq!(
                r.action,
                RowAction::Yield,
                "{over} m over: {:?}",
                r.explanation
            );
            r.explanation.rule
        };
        // Its front 1 m short of the line and moving, the ego has not arrived; the car
        // has, and goes first.
        assert_eq!(rule(0.6), DecisionRule::EarlierArrival);
        // 2 m over, it is in the junction.
        assert_eq!(rule(2.0), DecisionRule::VehicleInJunction);
    }

    #[test]
    fn a_car_standing_through_its_turn_lets_the_ego_go_when_asked() {
        // Uncontrolled: the ego and the east car stand at their lines from 0 s, a tie the
        // car on the right wins; it does not go. With the check on.
        let actions = |standing_yields: bool| {
            let mut defaults = SessionDefaults::default();
            defaults.perception.standing_yields = standing_yields;
            let mut p = pipeline_with(Control::Uncontrolled, &defaults);
            (0..6)
                .map(|t| {
                    let f = frame(t as f64, vec![car(41, (10.25, 1.75), 0.0)]);
                    let obs = p.perceive(&f);
                    p.step(&obs, f.timestamp_s).unwrap().action
                })
                .collect::<Vec<RowAction>>()
        };
        let (y, g) = (RowAction::Yield, RowAction::Go);
        // After the patience time (3 s) it is letting the ego go.
        assert_eq!(actions(true), vec![y, y, y, g, g, g]);
        assert_eq!(actions(false), vec![y; 6]);
    }

    #[test]
    fn a_pedestrian_on_the_crosswalk_and_an_unserved_stop_sign_are_named() {
        let walker = object(77, ObjectClass::Pedestrian, (0.0, -5.0), 1.2);
        let e = explained(Control::Uncontrolled, |_| vec![walker.clone()]);
        assert_eq!(e.rule, DecisionRule::PedestrianOnCrosswalk, "{e:?}");
        assert_eq!((e.track_id, e.approach), (Some(77), Some(Approach::South)));
        // At an all-way stop, rolling towards the line without having stopped.
        let mut p = pipeline(Control::AllWayStop);
        let mut f = frame(0.0, Vec::new());
        (f.ego.y, f.ego.speed) = (-14.0, 3.0);
        let obs = p.perceive(&f);
        let e = p.step(&obs, 0.0).unwrap().explanation;
        assert_eq!(e.rule, DecisionRule::StopSign, "{e:?}");
        assert_eq!(e.approach, Some(Approach::South));
    }

    #[test]
    fn a_go_names_the_nearest_road_user_it_let_through() {
        // First come, first served: the ego has arrived and the east car, 60 m out, has
        // not; the GO names whom it tested nearest.
        let e = explained(Control::Uncontrolled, |t| {
            vec![car(5, (70.0 - 5.0 * t, 1.75), -5.0)]
        });
        assert_eq!(e.rule, DecisionRule::Clear, "{e:?}");
        assert!(
            e.text.starts_with("no road user has precedence"),
            "{}",
            e.text
        );
        assert_eq!(e.track_id, Some(5), "{e:?}");
        assert!(e.time_gap_s.is_some_and(|g| g > 1.0), "{e:?}");
        // Nobody at all: clear, and no one named.
        let e = explained(Control::Uncontrolled, |_| Vec::new());
        assert_eq!(
            (e.rule, e.track_id, e.time_gap_s),
            (DecisionRule::Clear, None, None)
        );
    }
}
