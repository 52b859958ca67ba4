//! The FSM baseline: a deterministic traffic-law state machine on the latest observation.
//!
//! It keeps no belief: it reads the most recent perception frame as the truth, takes every
//! driver for compliant, an occluded approach or crosswalk for empty, a turn signal for the
//! route, and on a lost frame repeats its last decision. Each decision it moves to one of
//! five phases, in this order of priority, and recommends that phase's action:
//!
//! | phase | when | action |
//! |---|---|---|
//! | `Proceeding` | the ego is inside the box | GO |
//! | `WaitingForPedestrian` | a pedestrian is seen on one of the ego's crosswalks | STOP |
//! | `StoppingAtSign` | all-way stop, the ego has not stopped yet | STOP |
//! | `WaitingForRightOfWay` | a seen vehicle has precedence: it is in the box, arrived earlier, is on the right on a tie, or is oncoming while the ego turns left | YIELD |
//! | `Proceeding` | otherwise | GO |
//!
//! Intent prediction is the same heuristic: a seen vehicle the ego has precedence over
//! will yield; any other goes along the route its turn signal shows. Confidence is the
//! belief mass on which the chosen action is right, the definition every planner shares
//! (the FSM itself does not use the belief).

use super::{
    ActionValue, ConfidenceBasis, Decision, IntentMarginal, PlanError, Planner, SearchStats,
    StopReason, oracle_confidence,
};
use crate::belief::Belief;
use crate::intersection::zones::{EXITING, IN_BOX};
use crate::intersection::{Claim, Control, Intent, OrderClock, Route};
use crate::pomdp::right_of_way::{
    CrosswalkView, Cue, Order, RowAction, RowModel, RowObservation, RowState, VEHICLE_SLOTS,
    VehicleView,
};
use serde::Serialize;
use std::time::Instant;

/// The FSM's phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FsmPhase {
    /// Approaching, nothing decided yet.
    Approaching,
    /// Waiting for a pedestrian.
    WaitingForPedestrian,
    /// Making the all-way stop.
    StoppingAtSign,
    /// Waiting for a vehicle with precedence.
    WaitingForRightOfWay,
    /// Going through.
    Proceeding,
}

impl FsmPhase {
    fn action(self) -> RowAction {
        match self {
            FsmPhase::WaitingForPedestrian | FsmPhase::StoppingAtSign => RowAction::Stop,
            FsmPhase::WaitingForRightOfWay | FsmPhase::Approaching => RowAction::Yield,
            FsmPhase::Proceeding => RowAction::Go,
        }
    }
}

/// The FSM planner.
#[derive(Clone, Debug)]
pub struct FsmPlanner {
    phase: FsmPhase,
    last: Option<RowObservation>,
}

impl Default for FsmPlanner {
    fn default() -> Self {
        FsmPlanner {
            phase: FsmPhase::Approaching,
            last: None,
        }
    }
}

fn route_of(cue: Cue) -> Route {
    match cue {
        Cue::None => Route::Straight,
        Cue::Left => Route::Left,
        Cue::Right => Route::Right,
    }
}

/// Whether the vehicle seen in slot `k` goes before the ego, by the FSM's reading.
fn has_precedence(model: &RowModel, obs: &RowObservation, k: usize) -> bool {
    let VehicleView::Seen {
        zone, cue, order, ..
    } = obs.vehicles[k]
    else {
        return false;
    };
    let (ea, er) = (model.context.ego_approach, model.context.ego_route);
    let (va, vr) = (model.slot_approach(k), route_of(cue));
    if model.conflicts().conflict(ea, er, va, vr).is_none()
        || zone <= EXITING
        || obs.ego.zone <= IN_BOX
    {
        return false;
    }
    // The arrivals as the observation orders them: relative, or, before both have
    // arrived, the zones left to the line (first come, first served by distance).
    let (other_arrival, ego_arrival) = match order {
        Order::Earlier => (-1.0, 0.0),
        Order::Later => (1.0, 0.0),
        Order::Tie => (0.0, 0.0),
        Order::Unknown => (zone as f64, obs.ego.zone.max(0) as f64),
    };
    let claim = |approach, route, committed, arrival| Claim {
        approach,
        route,
        committed,
        arrival,
    };
    let mut clock = OrderClock {
        now: 0.0,
        tie_window: 0.5,
        horizon: 4.0,
        standoff: false,
        traffic: model.layout().traffic(),
    };
    let control = model.context.control;
    if control == Control::RightBeforeLeft {
        // Everyone seen and the ego, by the zones left to their lines.
        let mut waiting = vec![claim(ea, er, false, obs.ego.zone.max(0) as f64)];
        for (j, view) in obs.vehicles.iter().enumerate() {
            if let VehicleView::Seen { zone, cue, .. } = *view {
                let committed = zone <= IN_BOX;
                waiting.push(claim(
                    model.slot_approach(j),
                    route_of(cue),
                    committed,
                    zone as f64,
                ));
            }
        }
        clock.standoff = control.standoff(&waiting, &clock, model.conflicts());
    }
    control.yields(
        &claim(ea, er, false, ego_arrival),
        &claim(va, vr, zone == IN_BOX, other_arrival),
        &clock,
    )
}

impl FsmPlanner {
    /// The phase after the last decision.
    pub fn phase(&self) -> FsmPhase {
        self.phase
    }

    fn next_phase(&self, model: &RowModel, obs: &RowObservation) -> FsmPhase {
        if obs.ego.zone <= IN_BOX {
            FsmPhase::Proceeding
        } else if obs.dropout {
            self.phase
        } else if obs.crosswalks.contains(&CrosswalkView::Occupied) {
            FsmPhase::WaitingForPedestrian
        } else if model.must_stop(model.context.ego_approach) && !obs.ego.stopped_once {
            FsmPhase::StoppingAtSign
        } else if (0..VEHICLE_SLOTS).any(|k| has_precedence(model, obs, k)) {
            FsmPhase::WaitingForRightOfWay
        } else {
            FsmPhase::Proceeding
        }
    }

    fn heuristic_intents(model: &RowModel, obs: &RowObservation) -> Vec<IntentMarginal> {
        let (ea, er) = (model.context.ego_approach, model.context.ego_route);
        (0..3)
            .filter_map(|k| {
                let VehicleView::Seen { zone, cue, .. } = obs.vehicles[k] else {
                    return None;
                };
                let route = route_of(cue);
                let conflicts = model
                    .conflicts()
                    .conflict(ea, er, model.slot_approach(k), route)
                    .is_some();
                let yields = conflicts && zone > IN_BOX && !has_precedence(model, obs, k);
                let intent = if yields {
                    Intent::Yield
                } else {
                    Intent::going(route)
                };
                let mut probabilities = vec![0.0; Intent::ALL.len()];
                probabilities[intent as usize] = 1.0;
                Some(IntentMarginal {
                    subject: k,
                    presence: 1.0,
                    probabilities,
                })
            })
            .collect()
    }
}

impl Planner<RowModel> for FsmPlanner {
    fn name(&self) -> &'static str {
        "fsm"
    }

    fn plan(
        &mut self,
        model: &RowModel,
        belief: &dyn Belief<RowState>,
    ) -> Result<Decision<RowAction>, PlanError> {
        let start = Instant::now();
        let obs = self.last.ok_or_else(|| {
            PlanError::InvalidConfig(
                "the FSM has not been given an observation (call advance first)".into(),
            )
        })?;
        self.phase = self.next_phase(model, &obs);
        let action = self.phase.action();
        let confidence = oracle_confidence(model, belief, action).unwrap_or(1.0);
        Ok(Decision {
            action,
            confidence,
            confidence_basis: ConfidenceBasis::OracleMass,
            action_values: RowAction::ALL
                .iter()
                .map(|a| ActionValue {
                    action: *a,
                    value: None,
                    visits: 0,
                })
                .collect(),
            intents: Self::heuristic_intents(model, &obs),
            stats: SearchStats {
                simulations: 1,
                depth_reached: 0,
                tree_nodes: 0,
                elapsed: start.elapsed(),
                stop: StopReason::Converged,
            },
        })
    }

    fn advance(&mut self, _model: &RowModel, _action: RowAction, observation: &RowObservation) {
        self.last = Some(*observation);
    }

    fn reset(&mut self) {
        *self = FsmPlanner::default();
    }
}
