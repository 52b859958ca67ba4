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
use crate::intersection::Intent;
use crate::intersection::zones::IN_BOX;
use crate::pomdp::right_of_way::{
    CrosswalkView, RowAction, RowModel, RowObservation, RowState, VEHICLE_SLOTS, VehicleView,
    observed_precedence, route_of,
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
        } else if (0..VEHICLE_SLOTS).any(|k| observed_precedence(model, obs, k).is_some()) {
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
                let yields =
                    conflicts && zone > IN_BOX && observed_precedence(model, obs, k).is_none();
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
            intents_of_belief: false,
            stats: SearchStats {
                simulations: 1,
                depth_reached: 0,
                tree_nodes: 0,
                elapsed: start.elapsed(),
                stop: StopReason::Converged,
                bound_gap: None,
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
