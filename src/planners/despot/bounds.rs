//! DESPOT's bounds: the default-policy lower bound and state-wise upper bounds.
//!
//! The lower bound of a node is the value of a [`DefaultPolicy`] run on the node's
//! scenarios with their own random streams, branching on observations like the tree does
//! (ARDESPOT.jl's `branching_sim`), up to the search depth; past it, the policy's
//! [`DefaultPolicy::leaf_value`] is added. The upper bound is the mean of an
//! [`UpperBound`] over the node's states.

use super::scenarios::{ScenarioStreams, step_and_group};
use crate::planners::ValueIteration;
use crate::pomdp::{DefaultPolicy, EnumerablePomdp, Pomdp, TrivialUpperBound, UpperBound};

/// The fully observable MDP value `V*_MDP(s)`, from value iteration.
#[derive(Clone, Debug)]
pub struct MdpUpperBound {
    /// `V*` by state index (the Q table is dropped: a bound reads values only).
    values: Vec<f64>,
}

impl MdpUpperBound {
    /// The bound of a solved MDP.
    pub fn new(solution: ValueIteration) -> Self {
        MdpUpperBound {
            values: solution.into_values(),
        }
    }
}

impl<M: EnumerablePomdp> UpperBound<M> for MdpUpperBound {
    fn value(&self, model: &M, state: &M::State) -> f64 {
        let i = model.state_index(state);
        if let Some(&v) = self.values.get(i) {
            v
        } else {
            TrivialUpperBound.value(model, state)
        }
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

/// [`default_policy_value`] by simulation only, ignoring any closed form, on non-terminal
/// scenarios stepped in place: after each step the slice is partitioned by observation
/// (and terminal states moved out), and each part continues on its own, so the policy
/// acts on what a history can tell apart.
pub(crate) fn simulated_policy_value<M: Pomdp, P: DefaultPolicy<M>>(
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
        .map(|g| simulated_policy_value(model, policy, streams, &mut live[g], depth + 1, max_depth))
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
    use crate::intersection::{Approach, Control, Route};
    use crate::planners::{ValueIteration, ValueIterationConfig};
    use crate::pomdp::BlindPolicy;
    use crate::pomdp::right_of_way::{
        ClearingUpperBound, ComponentKind, ComponentModel, RowConfig, RowContext, RowModel,
    };
    use crate::pomdp::rocksample::{
        Cell, NearestGoodRockPolicy, RockSample, RockSampleMdpBound, RockSampleUpperBound,
        RockState,
    };
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerState};
    use crate::rng::rng_from_seed;
    use rand::RngExt;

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
    fn rocksample_upper_bound_dominates_the_mdp_value() {
        let rs = RockSample::new(7, 8).unwrap();
        let mdp = ValueIteration::solve(&rs, &ValueIterationConfig::default()).unwrap();
        for i in (0..rs.num_states()).step_by(37) {
            let ub = RockSampleUpperBound.value(&rs, &rs.state(i));
            assert!(
                ub + 1e-6 >= mdp.value(i),
                "state {i}: {ub} < {}",
                mdp.value(i)
            );
        }
    }

    #[test]
    fn the_rock_subset_program_is_the_mdp_value() {
        for (size, rocks) in [(7, 8), (5, 7), (6, 4)] {
            let rs = RockSample::new(size, rocks).unwrap();
            let mdp = ValueIteration::solve(&rs, &ValueIterationConfig::default()).unwrap();
            let dp = RockSampleMdpBound::new(&rs).unwrap();
            for i in 0..rs.num_states() {
                let s = rs.state(i);
                let v = dp.value(&rs, &s);
                assert!(
                    (v - mdp.value(i)).abs() < 1e-5,
                    "RS({size},{rocks}) state {i}: {v} against value iteration's {}",
                    mdp.value(i)
                );
                assert!(v <= RockSampleUpperBound.value(&rs, &s) + 1e-9, "state {i}");
            }
        }
    }

    #[test]
    fn the_rock_subset_program_refuses_what_it_cannot_hold_and_other_layouts() {
        let big = RockSample::new(20, RockSampleMdpBound::MAX_ROCKS + 1).unwrap();
        assert!(RockSampleMdpBound::new(&big).is_err());
        let dp = RockSampleMdpBound::new(&RockSample::new(7, 8).unwrap()).unwrap();
        let other = RockSample::new(11, 11).unwrap();
        let s = other.state(12_345);
        assert_eq!(
            dp.value(&other, &s),
            RockSampleUpperBound.value(&other, &s),
            "another layout gets the loose bound, not an index into this one's table"
        );
    }

    #[test]
    fn nearest_rock_closed_form_equals_simulation() {
        let rs = RockSample::new(7, 8).unwrap();
        let mut rng = rng_from_seed(8);
        let streams = ScenarioStreams::new(1, 64);
        for trial in 0..200 {
            let rover = Cell {
                x: rng.random_range(0..7),
                y: rng.random_range(0..7),
            };
            let n = 1 + trial % 40;
            let mut scen: Vec<(u32, RockState)> = (0..n as u32)
                .map(|i| {
                    let mut s = rs.sample_initial_state(&mut rng);
                    s.rover = rover;
                    (i, s)
                })
                .collect();
            let (depth, max_depth) = (trial % 7, 5 + trial % 40);
            let closed = NearestGoodRockPolicy
                .closed_form_value(&rs, &scen, depth, max_depth)
                .unwrap();
            let sim = simulated_policy_value(
                &rs,
                &NearestGoodRockPolicy,
                &streams,
                &mut scen,
                depth,
                max_depth,
            );
            assert!(
                (closed - sim).abs() < 1e-9,
                "trial {trial}: {closed} vs {sim}"
            );
        }
    }

    #[test]
    fn right_of_way_upper_bound_dominates_the_components_values() {
        let full = RowModel::new(
            RowContext {
                control: Control::AllWayStop,
                ego_approach: Approach::North,
                ego_route: Route::Straight,
            },
            RowConfig::default(),
        );
        let c = ComponentModel::new(&full, ComponentKind::Pedestrian);
        let vi = ValueIteration::solve(&c, &ValueIterationConfig::default()).unwrap();
        for i in 0..c.num_states() {
            let s = c.state(i);
            assert!(
                ClearingUpperBound.value(&full, &s) + 1e-6 >= vi.value(i),
                "state {i}"
            );
        }
    }
}
