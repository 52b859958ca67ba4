//! Problem knowledge for Monte-Carlo tree search: rollout policies and node priors.
//!
//! A [`RolloutPolicy`] picks actions beyond the tree (POMCP's rollouts) and classifies the
//! actions of a new tree node as illegal, legal or preferred (Silver & Veness's
//! "preferred actions"). It may keep a `Knowledge` value, a sufficient statistic of the
//! action-observation history (for RockSample: how often each rock looked good), which the
//! planner updates along every simulated history. [`UniformRollout`] knows nothing and is
//! the default.

use crate::pomdp::Pomdp;
use crate::rng::SimRng;
use rand::RngExt;

/// How a node prior treats one action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionPreference {
    /// Never tried from this node.
    Illegal,
    /// Tried normally.
    Legal,
    /// Starts with prior visits and a prior value, so it is tried first and more often.
    Preferred,
}

/// A rollout policy with optional history knowledge and node priors.
pub trait RolloutPolicy<M: Pomdp> {
    /// What the policy remembers of the history; `()` for memoryless policies.
    type Knowledge: Clone;

    /// Knowledge at the start of an episode.
    fn initial_knowledge(&self, model: &M) -> Self::Knowledge;

    /// Folds one more step of history into `knowledge`.
    fn update_knowledge(
        &self,
        _model: &M,
        _knowledge: &mut Self::Knowledge,
        _action: M::Action,
        _observation: &M::Observation,
    ) {
    }

    /// Classifies every action (in [`Pomdp::actions`] order) into `out`. `state` is one
    /// state consistent with the history (a particle); priors that peek at its hidden
    /// parts stop being valid history-based policies. Default: every action legal.
    fn preferences(
        &self,
        _model: &M,
        _state: &M::State,
        _knowledge: &Self::Knowledge,
        out: &mut [ActionPreference],
    ) {
        out.fill(ActionPreference::Legal);
    }

    /// Value credited to a non-terminal state where a rollout reaches the maximum depth
    /// (BasicPOMCP.jl's `estimate_value` at the horizon). Default 0.
    fn leaf_value(&self, _model: &M, _state: &M::State) -> f64 {
        0.0
    }

    /// The rollout action: uniform among preferred actions if there are any, else among
    /// legal ones, else among all. `prefs` is scratch space of one entry per action.
    fn rollout_action(
        &self,
        model: &M,
        state: &M::State,
        knowledge: &Self::Knowledge,
        prefs: &mut [ActionPreference],
        rng: &mut SimRng,
    ) -> usize {
        self.preferences(model, state, knowledge, prefs);
        pick_uniform(prefs, rng)
    }
}

/// Uniform choice among preferred actions, else legal ones, else all.
pub fn pick_uniform(prefs: &[ActionPreference], rng: &mut SimRng) -> usize {
    for wanted in [ActionPreference::Preferred, ActionPreference::Legal] {
        let n = prefs.iter().filter(|p| **p == wanted).count();
        if n > 0 {
            let k = rng.random_range(0..n);
            return prefs
                .iter()
                .enumerate()
                .filter(|(_, p)| **p == wanted)
                .nth(k)
                .map(|(i, _)| i)
                .expect("k < n");
        }
    }
    rng.random_range(0..prefs.len().max(1))
}

/// The knowledge-free default: every action legal, rollouts uniformly random.
#[derive(Clone, Copy, Debug, Default)]
pub struct UniformRollout;

impl<M: Pomdp> RolloutPolicy<M> for UniformRollout {
    type Knowledge = ();

    fn initial_knowledge(&self, _model: &M) {}

    fn rollout_action(
        &self,
        model: &M,
        _state: &M::State,
        _knowledge: &(),
        _prefs: &mut [ActionPreference],
        rng: &mut SimRng,
    ) -> usize {
        rng.random_range(0..model.actions().len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_from_seed;
    use ActionPreference::*;

    #[test]
    fn pick_prefers_preferred_then_legal() {
        let mut rng = rng_from_seed(1);
        for _ in 0..100 {
            assert_eq!(pick_uniform(&[Legal, Preferred, Illegal], &mut rng), 1);
            assert_ne!(pick_uniform(&[Legal, Illegal, Legal], &mut rng), 1);
        }
        let all_illegal = [Illegal, Illegal];
        assert!(pick_uniform(&all_illegal, &mut rng) < 2);
    }
}
