//! The FSM baseline: a deterministic traffic-law state machine.
//!
//! It acts on the single most likely interpretation of the scene (the belief's mode) and
//! assumes every driver is compliant and every unseen approach empty. Each decision it moves
//! to one of five phases, in this order of priority, and recommends that phase's action:
//!
//! | phase | when | action |
//! |---|---|---|
//! | `Proceeding` | the ego is inside the box | GO |
//! | `WaitingForPedestrian` | a pedestrian is on one of the ego's crosswalks | STOP |
//! | `StoppingAtSign` | all-way stop, the ego has not stopped yet | STOP |
//! | `WaitingForRightOfWay` | a vehicle has precedence (earlier arrival, on the right on a tie, oncoming when the ego turns left) | YIELD |
//! | `Proceeding` | otherwise | GO |
//!
//! Intent prediction is the same heuristic: a vehicle that must yield to the ego will yield;
//! any other goes along the route its turn signal suggests. Confidence is the belief mass on
//! which the chosen action is right (the same definition as every other planner's).

use super::{
    ActionValue, ConfidenceBasis, Decision, IntentMarginal, PlanError, Planner, SearchStats,
    StopReason, oracle_confidence,
};
use crate::belief::Belief;
use crate::pomdp::right_of_way::dynamics::{ego_must_yield, ego_party, must_yield, other_party};
use crate::pomdp::right_of_way::state::{IN_BOX, RowState};
use crate::pomdp::right_of_way::{RowAction, RowModel};
use crate::sim::oracle::Intent;
use crate::sim::world::Control;
use serde::Serialize;
use std::collections::HashMap;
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

/// The FSM planner.
#[derive(Clone, Debug)]
pub struct FsmPlanner {
    phase: FsmPhase,
}

impl Default for FsmPlanner {
    fn default() -> Self {
        FsmPlanner {
            phase: FsmPhase::Approaching,
        }
    }
}

impl FsmPlanner {
    /// The phase after the last decision.
    pub fn phase(&self) -> FsmPhase {
        self.phase
    }

    /// The belief's most likely state with every driver taken as compliant.
    fn mode(belief: &dyn Belief<RowState>) -> Option<RowState> {
        let mut mass: HashMap<RowState, f64> = HashMap::new();
        belief.for_each_weighted(&mut |s, w| {
            let mut s = *s;
            for o in s.others.iter_mut().flatten() {
                o.runner = false;
            }
            *mass.entry(s).or_default() += w;
        });
        // Ties broken by the state's debug form, so the choice never depends on hashing.
        mass.into_iter()
            .max_by(|(a, wa), (b, wb)| {
                wa.total_cmp(wb)
                    .then_with(|| format!("{b:?}").cmp(&format!("{a:?}")))
            })
            .map(|(s, _)| s)
    }

    fn next_phase(model: &RowModel, s: &RowState) -> FsmPhase {
        if s.ego.zone <= IN_BOX {
            FsmPhase::Proceeding
        } else if s.crosswalks.iter().any(|c| *c > 0) {
            FsmPhase::WaitingForPedestrian
        } else if model.context.control == Control::AllWayStop && !s.ego.stopped_once {
            FsmPhase::StoppingAtSign
        } else if ego_must_yield(model, s) {
            FsmPhase::WaitingForRightOfWay
        } else {
            FsmPhase::Proceeding
        }
    }

    fn heuristic_intents(model: &RowModel, s: &RowState) -> Vec<IntentMarginal> {
        s.active_others()
            .map(|(k, o)| {
                let yields = !o.agent.entered()
                    && must_yield(model, s.t, other_party(model, k, o), ego_party(model, s));
                let intent = if yields {
                    Intent::Yield
                } else {
                    Intent::going(o.route)
                };
                let mut probabilities = vec![0.0; Intent::ALL.len()];
                probabilities[intent as usize] = 1.0;
                IntentMarginal {
                    subject: k,
                    presence: 1.0,
                    probabilities,
                }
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
        let s = Self::mode(belief).ok_or(PlanError::TerminalBelief)?;
        self.phase = Self::next_phase(model, &s);
        let action = match self.phase {
            FsmPhase::WaitingForPedestrian | FsmPhase::StoppingAtSign => RowAction::Stop,
            FsmPhase::WaitingForRightOfWay | FsmPhase::Approaching => RowAction::Yield,
            FsmPhase::Proceeding => RowAction::Go,
        };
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
            intents: Self::heuristic_intents(model, &s),
            stats: SearchStats {
                simulations: 1,
                depth_reached: 0,
                tree_nodes: 0,
                elapsed: start.elapsed(),
                stop: StopReason::Converged,
            },
        })
    }

    fn reset(&mut self) {
        self.phase = FsmPhase::Approaching;
    }
}
