//! Problem knowledge ([`crate::pomdp`]) of the right-of-way model: the rollout
//! policy of POMCP, the default policy and the upper bound of DESPOT.

use super::RowAction;
use super::model::RowModel;
use super::state::RowState;
use crate::intersection::zones::CLEARED;
use crate::pomdp::{
    ActionPreference, DefaultPolicy, GroundTruth, Pomdp, RolloutPolicy, UpperBound,
};
use crate::rng::SimRng;

/// Rollouts that act as the oracle would on the simulated state (an optimistic, fully
/// informed continuation, like QMDP's), valued at the horizon by the clearing value.
#[derive(Clone, Copy, Debug, Default)]
pub struct OracleRollout;

impl RolloutPolicy<RowModel> for OracleRollout {
    type Knowledge = ();

    fn initial_knowledge(&self, _model: &RowModel) {}

    fn leaf_value(&self, model: &RowModel, state: &RowState) -> f64 {
        ClearingUpperBound.value(model, state)
    }

    fn rollout_action(
        &self,
        model: &RowModel,
        state: &RowState,
        _knowledge: &(),
        _prefs: &mut [ActionPreference],
        _rng: &mut SimRng,
    ) -> usize {
        model
            .oracle_action(state)
            .unwrap_or(RowAction::Yield)
            .index()
    }
}

/// DESPOT's default policy: the action the oracle gives in most of the node's scenarios
/// (ties go to the more cautious action).
#[derive(Clone, Copy, Debug, Default)]
pub struct MajorityOraclePolicy;

impl DefaultPolicy<RowModel> for MajorityOraclePolicy {
    fn action(&self, model: &RowModel, states: &mut dyn Iterator<Item = &RowState>) -> RowAction {
        let mut votes = [0usize; 3];
        for s in states {
            if let Some(a) = model.oracle_action(s) {
                votes[a.index()] += 1;
            }
        }
        // Iterating STOP, YIELD, GO keeps the first (most cautious) of equal counts.
        let mut best = 0;
        for i in 1..3 {
            if votes[i] > votes[best] {
                best = i;
            }
        }
        RowAction::ALL[best]
    }

    /// Beyond the search depth: the value of clearing unhindered (the search depth of the
    /// paper's DESPOT, 4 steps, is shorter than a crossing).
    fn leaf_value(&self, model: &RowModel, state: &RowState) -> f64 {
        ClearingUpperBound.value(model, state)
    }
}

/// An upper bound on a state's value: the ego driving straight out at one zone per step,
/// paying only the time cost, and collecting the clearing reward.
#[derive(Clone, Copy, Debug, Default)]
pub struct ClearingUpperBound;

impl UpperBound<RowModel> for ClearingUpperBound {
    fn value(&self, model: &RowModel, s: &RowState) -> f64 {
        if model.is_terminal(s) {
            return 0.0;
        }
        let r = &model.config.rewards;
        let g = model.config.discount;
        // Zones to go: from zone z to CLEARED takes z - CLEARED steps.
        let steps = (s.ego.zone - CLEARED) as i32;
        let time: f64 = (0..steps).map(|t| -r.time * g.powi(t)).sum();
        time + r.cleared * g.powi(steps - 1)
    }
}
