//! DESPOT's bounds: the default-policy lower bound and state-wise upper bounds.
//!
//! The lower bound of a node is the value of a [`DefaultPolicy`] run on the node's
//! scenarios with their own random streams, branching on observations like the tree does
//! (ARDESPOT.jl's `branching_sim`), up to the search depth; past it, the policy's
//! [`DefaultPolicy::leaf_value`] is added. The upper bound is the mean of an
//! [`UpperBound`] over the node's states.

use super::scenarios::{ScenarioStreams, step_and_group};
use crate::planners::value_iteration::ValueIteration;
use crate::pomdp::{EnumerablePomdp, Pomdp};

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

/// The fully observable MDP value `V*_MDP(s)`, from value iteration.
#[derive(Clone, Debug)]
pub struct MdpUpperBound {
    solution: ValueIteration,
}

impl MdpUpperBound {
    /// Wraps a solved MDP.
    pub fn new(solution: ValueIteration) -> Self {
        MdpUpperBound { solution }
    }
}

impl<M: EnumerablePomdp> UpperBound<M> for MdpUpperBound {
    fn value(&self, model: &M, state: &M::State) -> f64 {
        let i = model.state_index(state);
        if i < self.solution.num_states() {
            self.solution.value(i)
        } else {
            TrivialUpperBound.value(model, state)
        }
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

/// Sum over `scenarios` of the discounted return (discounted from `depth`) of `policy`,
/// run from `depth` to `max_depth` with the scenarios' streams.
pub(crate) fn default_policy_value<M: Pomdp, P: DefaultPolicy<M>>(
    model: &M,
    policy: &P,
    streams: &ScenarioStreams,
    scenarios: &[(u32, M::State)],
    depth: usize,
    max_depth: usize,
) -> f64 {
    let mut live: Vec<(u32, M::State)> = scenarios
        .iter()
        .filter(|(_, s)| !model.is_terminal(s))
        .cloned()
        .collect();
    if let Some(v) = policy.closed_form_value(model, &live, depth, max_depth) {
        return v;
    }
    simulated_policy_value(model, policy, streams, &mut live, depth, max_depth)
}

/// [`default_policy_value`] by simulation only, ignoring any closed form.
pub(crate) fn simulated_policy_value<M: Pomdp, P: DefaultPolicy<M>>(
    model: &M,
    policy: &P,
    streams: &ScenarioStreams,
    live: &mut [(u32, M::State)],
    depth: usize,
    max_depth: usize,
) -> f64 {
    branch_value(model, policy, streams, live, depth, max_depth)
}

/// [`default_policy_value`] on non-terminal scenarios, stepped in place: after each step
/// the slice is partitioned by observation (and terminal states moved out), and each part
/// continues on its own, so the policy acts on what a history can tell apart.
fn branch_value<M: Pomdp, P: DefaultPolicy<M>>(
    model: &M,
    policy: &P,
    streams: &ScenarioStreams,
    live: &mut [(u32, M::State)],
    depth: usize,
    max_depth: usize,
) -> f64 {
    match live.len() {
        0 => return 0.0,
        1 => {
            let (id, s) = &live[0];
            return single_rollout(model, policy, streams, *id, s.clone(), depth, max_depth);
        }
        _ => {}
    }
    if depth >= max_depth {
        return live.iter().map(|(_, s)| policy.leaf_value(model, s)).sum();
    }
    let action = policy.action(model, &mut live.iter().map(|(_, s)| s));
    let (rewards, groups) = step_and_group(model, streams, action, live, depth);
    let future: f64 = groups
        .into_iter()
        .map(|g| branch_value(model, policy, streams, &mut live[g], depth + 1, max_depth))
        .sum();
    rewards + model.discount() * future
}

fn single_rollout<M: Pomdp, P: DefaultPolicy<M>>(
    model: &M,
    policy: &P,
    streams: &ScenarioStreams,
    id: u32,
    mut state: M::State,
    mut depth: usize,
    max_depth: usize,
) -> f64 {
    let mut total = 0.0;
    let mut discount = 1.0;
    while depth < max_depth {
        if model.is_terminal(&state) {
            return total;
        }
        let action = policy.action(model, &mut std::iter::once(&state));
        let step = model.step(&state, action, &mut streams.rng(id, depth));
        total += discount * step.reward;
        discount *= model.discount();
        state = step.next;
        depth += 1;
    }
    if !model.is_terminal(&state) {
        total += discount * policy.leaf_value(model, &state);
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerState};

    #[test]
    fn listening_forever_costs_the_discounted_sum() {
        let t = Tiger::default();
        let streams = ScenarioStreams::new(1, 3);
        let scen = vec![
            (0, TigerState::Left),
            (1, TigerState::Right),
            (2, TigerState::Left),
        ];
        let v = default_policy_value(
            &t,
            &BlindPolicy(TigerAction::Listen),
            &streams,
            &scen,
            0,
            10,
        );
        let per = -(1.0 - 0.95f64.powi(10)) / 0.05;
        assert!((v - 3.0 * per).abs() < 1e-9, "{v}");
        // The same value whatever the branching: a singleton rollout agrees.
        let one = default_policy_value(
            &t,
            &BlindPolicy(TigerAction::Listen),
            &streams,
            &scen[..1],
            0,
            10,
        );
        assert!((one - per).abs() < 1e-9);
    }

    #[test]
    fn trivial_bound() {
        let t = Tiger::default();
        assert!((TrivialUpperBound.value(&t, &TigerState::Left) - 200.0).abs() < 1e-9);
    }
}
