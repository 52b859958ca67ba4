//! Problem knowledge: what a model may offer a solver beyond the generative interface, as
//! values the solver is given, never as something the solver knows about the problem.
//!
//! C++ DESPOT keeps these in its `interface/` folder, apart from `solver/`; here they sit
//! beside the model traits so that a problem's own file can implement them without
//! importing a solver:
//!
//! * [`RolloutPolicy`] and [`ActionPreference`]: POMCP's rollouts and node priors (Silver &
//!   Veness's "preferred actions"), with optional history knowledge; [`UniformRollout`]
//!   knows nothing and is the default.
//! * [`DefaultPolicy`] and [`UpperBound`]: DESPOT's lower-bound policy over scenario sets
//!   and its per-state upper bound; [`BlindPolicy`] and [`TrivialUpperBound`] are the
//!   knowledge-free ones.
//! * [`Decomposition`]: how a factored QMDP projects a full state onto solved components.
//! * [`GroundTruth`]: the right action in a known state and the intents of its road users,
//!   from which planners report a confidence and the belief's intent marginals. A model
//!   offers it through [`Pomdp::ground_truth`].

use super::Pomdp;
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

/// A policy over scenario sets, the source of DESPOT's lower bound.
///
/// It sees the states of the scenarios that share a node; a policy that reads their hidden
/// parts is still a valid policy of the sampled tree, but a looser bound on the real one.
pub trait DefaultPolicy<M: Pomdp> {
    /// The action for the scenarios at a node (at least one state).
    fn action(&self, model: &M, states: &mut dyn Iterator<Item = &M::State>) -> M::Action;

    /// Value credited to a non-terminal state where the search depth ends. Default 0.
    fn leaf_value(&self, _model: &M, _state: &M::State) -> f64 {
        0.0
    }

    /// The policy's total discounted return over the non-terminal `scenarios`, from
    /// `depth` to `max_depth`, computed without simulating, when the problem knows a closed
    /// form (as the C++ DESPOT's scenario lower bounds do). It must equal the simulated
    /// value. Default: `None`, simulate.
    fn closed_form_value(
        &self,
        _model: &M,
        _scenarios: &[(u32, M::State)],
        _depth: usize,
        _max_depth: usize,
    ) -> Option<f64> {
        None
    }
}

/// A policy that always takes the same action.
#[derive(Clone, Copy, Debug)]
pub struct BlindPolicy<A>(pub A);

impl<M: Pomdp> DefaultPolicy<M> for BlindPolicy<M::Action> {
    fn action(&self, _model: &M, _states: &mut dyn Iterator<Item = &M::State>) -> M::Action {
        self.0
    }
}

/// An upper bound on the optimal value of a single state (an "particle upper bound").
pub trait UpperBound<M: Pomdp> {
    /// `U(s) ≥ V*(s)`.
    fn value(&self, model: &M, state: &M::State) -> f64;
}

/// `R_max / (1 − γ)`: always valid, rarely tight.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrivialUpperBound;

impl<M: Pomdp> UpperBound<M> for TrivialUpperBound {
    fn value(&self, model: &M, _state: &M::State) -> f64 {
        let (_, max) = model.reward_range();
        max / (1.0 - model.discount())
    }
}

impl<M: Pomdp, T: DefaultPolicy<M> + ?Sized> DefaultPolicy<M> for &T {
    fn action(&self, model: &M, states: &mut dyn Iterator<Item = &M::State>) -> M::Action {
        (**self).action(model, states)
    }

    fn leaf_value(&self, model: &M, state: &M::State) -> f64 {
        (**self).leaf_value(model, state)
    }

    fn closed_form_value(
        &self,
        model: &M,
        scenarios: &[(u32, M::State)],
        depth: usize,
        max_depth: usize,
    ) -> Option<f64> {
        (**self).closed_form_value(model, scenarios, depth, max_depth)
    }
}

impl<M: Pomdp, T: UpperBound<M> + ?Sized> UpperBound<M> for &T {
    fn value(&self, model: &M, state: &M::State) -> f64 {
        (**self).value(model, state)
    }
}

/// How a full state projects onto the states of enumerable component models, for
/// a factored QMDP: `Q(s, a) ≈ Σ_i w_i · Q_{c_i}(x_i, a)`.
pub trait Decomposition<M: Pomdp> {
    /// Appends `(component c, state index x, weight w)` for each term of `s`'s Q value.
    fn project(&self, s: &M::State, out: &mut Vec<(usize, usize, f64)>);
}

/// What a model knows of the truth of a state, for reporting rather than planning: the
/// action that is right when the state is known (the suite's oracle), and the intent of
/// each road user in it. Planners report their confidence as the belief mass on which their
/// action is the right one, and the belief's marginals over the intents.
pub trait GroundTruth<S, A> {
    /// The right action in `state`, if the model defines one there.
    fn oracle_action(&self, state: &S) -> Option<A>;

    /// The intent of each road user in `state` that has one, as `(subject, class)` with
    /// `class < intent_classes()`.
    fn intents(&self, state: &S) -> Vec<(usize, usize)>;

    /// The number of intent classes.
    fn intent_classes(&self) -> usize;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::tiger::{Tiger, TigerState};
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

    #[test]
    fn trivial_bound() {
        let t = Tiger::default();
        assert!((TrivialUpperBound.value(&t, &TigerState::Left) - 200.0).abs() < 1e-9);
    }
}
