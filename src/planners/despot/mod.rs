//! Anytime regularised DESPOT (Somani et al. 2013; Ye et al. 2017).
//!
//! A search samples `K` scenarios (a start state from the belief and a random stream each,
//! [`scenarios`]) and grows the Determinized Sparse Partially Observable Tree they induce:
//! a belief node holds the scenarios consistent with its history, and expanding it steps
//! every scenario under every action with that scenario's stream at that depth. Each trial
//! descends by the action with the highest regularised upper bound `μ` and the child with
//! the largest weighted excess uncertainty, expands the leaf, values new nodes with a
//! default-policy lower bound and an upper bound ([`bounds`]), and backs the bounds up.
//! Trials stop at the deadline, at the trial budget, or when the root gap `μ − l` closes.
//! The action with the best regularised lower bound at the root is returned.

mod bounds;
mod scenarios;
mod tree;

pub use bounds::MdpUpperBound;

use super::{
    ActionValue, Budget, ConfidenceBasis, Decision, Interrupt, PlanError, Planner, SearchClock,
    SearchStats, StopReason, argmax,
};
use crate::belief::Belief;
use crate::pomdp::{DefaultPolicy, Pomdp, UpperBound};
use crate::rng::{SimRng, rng_from_seed};
use bounds::default_policy_value;
use rand::Rng;
use scenarios::{ScenarioStreams, step_and_group};
use serde::{Deserialize, Serialize};
use std::time::Duration;
use tree::{ActionNode, BeliefNode, DespotTree, IdRun, UNEXPANDED};

/// Settings of [`DespotPlanner`]; the defaults are the paper's (32 scenarios, depth 4, a
/// 50 ms deadline) with Ye et al.'s λ and ξ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DespotConfig {
    /// Trials and wall-clock time per decision, whichever ends first.
    pub budget: Budget,
    /// Number of sampled scenarios `K`.
    pub scenarios: usize,
    /// Search depth `D`: the tree and the default policy look this many steps ahead.
    pub max_depth: usize,
    /// Regularisation `λ`: the penalty per scenario-weighted node of a policy.
    pub lambda: f64,
    /// Target gap fraction `ξ` of the weighted excess uncertainty.
    pub xi: f64,
    /// Stop when the root gap `μ − l` is at most this.
    pub gap: f64,
    /// Seed of the planner's random stream.
    pub seed: u64,
}

impl Default for DespotConfig {
    fn default() -> Self {
        DespotConfig {
            budget: Budget::deadline(Duration::from_millis(50)),
            scenarios: 32,
            max_depth: 4,
            lambda: 0.01,
            xi: 0.95,
            gap: 1e-3,
            seed: 0,
        }
    }
}

impl DespotConfig {
    fn check(&self) -> Result<(), PlanError> {
        self.budget.check()?;
        if self.scenarios == 0 || self.scenarios > u32::MAX as usize {
            return Err(PlanError::InvalidConfig(format!(
                "scenarios is {}, not in 1..=2^32-1",
                self.scenarios
            )));
        }
        if self.max_depth == 0 {
            return Err(PlanError::InvalidConfig(
                "max_depth must be at least 1".into(),
            ));
        }
        for (name, v) in [("lambda", self.lambda), ("xi", self.xi), ("gap", self.gap)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PlanError::InvalidConfig(format!(
                    "{name} is {v}, not a finite non-negative number"
                )));
            }
        }
        if self.xi > 1.0 {
            return Err(PlanError::InvalidConfig(format!(
                "xi is {}, above 1",
                self.xi
            )));
        }
        Ok(())
    }
}

/// The DESPOT planner, generic over the model, its default policy and its upper bound.
pub struct DespotPlanner<L, U> {
    config: DespotConfig,
    lower: L,
    upper: U,
    rng: SimRng,
    /// Raised from outside: the search stops after the simulation it is in.
    interrupt: Interrupt,
}

impl<L, U> DespotPlanner<L, U> {
    /// DESPOT with the given default policy (lower bound) and upper bound.
    pub fn new(config: DespotConfig, lower: L, upper: U) -> Result<Self, PlanError> {
        config.check()?;
        Ok(DespotPlanner {
            rng: rng_from_seed(config.seed),
            interrupt: Interrupt::default(),
            config,
            lower,
            upper,
        })
    }

    /// The settings.
    pub fn config(&self) -> &DespotConfig {
        &self.config
    }
}

/// One search over one tree.
struct Search<'a, M: Pomdp, L, U> {
    model: &'a M,
    lower: &'a L,
    upper: &'a U,
    config: &'a DespotConfig,
    streams: ScenarioStreams,
    tree: DespotTree<M::State>,
    /// The root's scenarios until the root is expanded (then they are in the tree).
    root: Vec<(u32, M::State)>,
    /// Scratch: a scenario's place in the list of the node being read.
    position: Vec<u32>,
    depth_reached: usize,
}

impl<M: Pomdp, L: DefaultPolicy<M>, U: UpperBound<M>> Search<'_, M, L, U> {
    /// Initial bounds `(l0, mu0, lower0, upper0)` of a node with these scenarios at `depth`.
    fn initial_bounds(&self, scenarios: &[(u32, M::State)], depth: usize) -> (f64, f64, f64, f64) {
        let k = self.config.scenarios as f64;
        let weight = self.model.discount().powi(depth as i32) / k;
        let lower_sum = default_policy_value(
            self.model,
            self.lower,
            &self.streams,
            scenarios,
            depth,
            self.config.max_depth,
        );
        let upper_sum: f64 = scenarios
            .iter()
            .filter(|(_, s)| !self.model.is_terminal(s))
            .map(|(_, s)| self.upper.value(self.model, s))
            .sum();
        let lower = weight * lower_sum;
        let upper = (weight * upper_sum).max(lower);
        (lower, upper, lower, upper)
    }

    /// Adds a belief node reached by `scenarios` (in this order) and values it. `shared`
    /// is the parent's run of ids where `scenarios` are the parent's, in its order.
    fn new_node(
        &mut self,
        scenarios: &[(u32, M::State)],
        shared: Option<IdRun>,
        parent: u32,
        parent_action: u32,
        depth: usize,
    ) -> u32 {
        let (l0, mu, lower0, upper) = self.initial_bounds(scenarios, depth);
        let ids = match shared {
            Some(run) => run,
            None => self.tree.ids.push(scenarios.iter().map(|(id, _)| *id)),
        };
        self.tree.beliefs.push(BeliefNode {
            ids,
            // At most `K`, which the settings keep within u32.
            id_count: scenarios.len() as u32,
            parent,
            parent_action,
            depth: depth as u32,
            first_action: UNEXPANDED,
            l0,
            l: l0,
            mu,
            lower0,
            lower: lower0,
            upper,
        });
        self.depth_reached = self.depth_reached.max(depth);
        (self.tree.beliefs.len() - 1) as u32
    }

    /// The scenarios of unexpanded node `b` with their states: the root's as sampled, any
    /// other's stepped again from its (expanded) parent's under the action between them.
    fn scenarios_of(&mut self, b: u32) -> Vec<(u32, M::State)> {
        if b == 0 {
            return std::mem::take(&mut self.root);
        }
        let node = &self.tree.beliefs[b as usize];
        let parent = &self.tree.beliefs[node.parent as usize];
        let action =
            self.model.actions()[node.parent_action as usize - parent.first_action as usize];
        let depth = parent.depth as usize;
        let from = self.tree.states_of_expanded(node.parent);
        for (i, (id, _)) in from.iter().enumerate() {
            self.position[*id as usize] = i as u32;
        }
        self.tree
            .ids_of(b)
            .iter()
            .map(|&id| {
                let state = &from[self.position[id as usize] as usize].1;
                let step = self
                    .model
                    .step(state, action, &mut self.streams.rng(id, depth));
                (id, step.next)
            })
            .collect()
    }

    fn expand(&mut self, b: u32) {
        let k = self.config.scenarios as f64;
        let depth = self.tree.beliefs[b as usize].depth as usize;
        let count = self.tree.beliefs[b as usize].id_count as f64;
        let discount = self.model.discount().powi(depth as i32);
        let first = self.tree.actions.len() as u32;
        let mut live = self.scenarios_of(b);
        live.retain(|(_, s)| !self.model.is_terminal(s));
        let mut buffer = live.clone();
        for &action in self.model.actions() {
            buffer.clone_from(&live);
            let (rewards, groups) =
                step_and_group(self.model, &self.streams, action, &mut buffer, depth);
            let reward = discount * rewards / k;
            let rho = reward - self.config.lambda * count / k;
            let ba = self.tree.actions.len() as u32;
            self.tree.actions.push(ActionNode {
                first_child: self.tree.beliefs.len() as u32,
                child_count: groups.len() as u32,
                rho,
                reward,
                mu: 0.0,
                l: 0.0,
                lower: 0.0,
                upper: 0.0,
                visits: 0,
            });
            // A step that kept every scenario in one group leaves them in their order.
            let keeps_all = groups.len() == 1 && groups[0].len() == count as usize;
            let shared = keeps_all.then_some(self.tree.beliefs[b as usize].ids);
            for g in groups {
                self.new_node(&buffer[g], shared, b, ba, depth + 1);
            }
            self.tree.refresh_action(ba as usize);
        }
        self.tree.beliefs[b as usize].first_action = first;
        self.tree.expanded.push(live);
    }

    fn excess_uncertainty(&self, b: u32) -> f64 {
        let n = &self.tree.beliefs[b as usize];
        let root = &self.tree.beliefs[0];
        (n.mu - n.l)
            - n.id_count as f64 / self.config.scenarios as f64 * self.config.xi * (root.mu - root.l)
    }

    /// The ancestor of `b` (below the root) whose subtree no longer pays for its size, if
    /// any: `μ(b') − l0(b') ≤ λ · |path from b' to b|`.
    fn find_blocker(&self, b: u32) -> Option<u32> {
        let mut len = 1.0;
        let mut bp = self.tree.beliefs[b as usize].parent;
        while bp != 0 {
            let n = &self.tree.beliefs[bp as usize];
            if n.mu - n.l0 <= self.config.lambda * len {
                return Some(bp);
            }
            bp = n.parent;
            len += 1.0;
        }
        None
    }

    fn prune(&mut self, mut b: u32) -> bool {
        let mut blocked = false;
        while b != 0 {
            match self.find_blocker(b) {
                Some(n) => {
                    self.tree.make_default(n);
                    self.tree.backup(n);
                    blocked = true;
                }
                None => break,
            }
            b = self.tree.beliefs[b as usize].parent;
        }
        blocked
    }

    /// One trial from the root; returns the leaf it stopped at.
    fn explore(&mut self) -> u32 {
        let mut b = 0u32;
        loop {
            let node = &self.tree.beliefs[b as usize];
            if node.depth as usize > self.config.max_depth
                || self.excess_uncertainty(b) <= 0.0
                || self.prune(b)
            {
                break;
            }
            if self.tree.beliefs[b as usize].first_action == UNEXPANDED {
                self.expand(b);
            }
            let range = self.tree.action_range(b);
            let best =
                argmax(range.clone().map(|a| self.tree.actions[a].mu)).expect("actions exist");
            let ba = range.start + best;
            self.tree.actions[ba].visits += 1;
            let children = self.tree.actions[ba].children();
            let Some(next) = argmax(children.clone().map(|c| self.excess_uncertainty(c)))
                .map(|i| children.start + i as u32)
            else {
                // Every scenario ends under the action with the best upper bound, so its
                // bounds are exact. The node's own must show it, or, when it was expanded
                // in this trial, it keeps its initial gap and every later trial that
                // reaches it stops here having done nothing (issue 22; docs/PLANNERS.md,
                // "Trials that do nothing").
                self.tree.refresh_belief(b);
                break;
            };
            b = next;
        }
        if self.tree.beliefs[b as usize].depth as usize > self.config.max_depth {
            self.tree.make_default(b);
        }
        b
    }
}

impl<M, L, U> Planner<M> for DespotPlanner<L, U>
where
    M: Pomdp,
    L: DefaultPolicy<M>,
    U: UpperBound<M>,
{
    fn name(&self) -> &'static str {
        "despot"
    }

    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError> {
        let actions = model.actions();
        if actions.is_empty() {
            return Err(PlanError::NoActions);
        }
        let mut live = false;
        belief.for_each_weighted(&mut |s, _| live |= !model.is_terminal(s));
        if !live {
            return Err(PlanError::TerminalBelief);
        }
        let mut clock = SearchClock::interruptible(self.config.budget, &self.interrupt);
        let k = self.config.scenarios;
        let scenarios: Vec<(u32, M::State)> = (0..k as u32)
            .map(|i| (i, belief.sample(&mut self.rng)))
            .collect();
        let mut search = Search {
            model,
            lower: &self.lower,
            upper: &self.upper,
            config: &self.config,
            streams: ScenarioStreams::new(self.rng.next_u64(), k),
            tree: DespotTree::new(actions.len(), k),
            root: Vec::new(),
            position: vec![0; k],
            depth_reached: 0,
        };
        search.new_node(&scenarios, None, 0, u32::MAX, 0);
        search.root = scenarios;
        let stop = loop {
            let root = &search.tree.beliefs[0];
            if root.mu - root.l <= self.config.gap && root.first_action != UNEXPANDED {
                break StopReason::Converged;
            }
            if let Some(reason) = clock.exhausted() {
                break reason;
            }
            let leaf = search.explore();
            search.tree.backup(leaf);
            clock.tick();
        };
        if search.tree.beliefs[0].first_action == UNEXPANDED {
            search.expand(0);
        }
        let range = search.tree.action_range(0);
        let nodes = &search.tree.actions[range];
        let chosen = argmax(nodes.iter().map(|n| n.l)).expect("actions exist");
        let values = actions
            .iter()
            .zip(nodes)
            .map(|(a, n)| ActionValue {
                action: *a,
                value: Some(n.lower),
                visits: n.visits,
            })
            .collect();
        let visit_share = || {
            let total: u64 = nodes.iter().map(|n| n.visits).sum();
            let share = if total == 0 {
                1.0 / nodes.len() as f64
            } else {
                nodes[chosen].visits as f64 / total as f64
            };
            (share, ConfidenceBasis::VisitShare)
        };
        let stats = SearchStats {
            simulations: clock.done(),
            depth_reached: search.depth_reached,
            tree_nodes: search.tree.len(),
            elapsed: clock.elapsed(),
            stop,
            bound_gap: Some(search.tree.beliefs[0].upper - search.tree.beliefs[0].lower),
        };
        Ok(Decision::reported(
            model,
            belief,
            values,
            chosen,
            visit_share,
            stats,
        ))
    }

    fn set_interrupt(&mut self, interrupt: Interrupt) {
        self.interrupt = interrupt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::DiscreteBelief;
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerObservation};
    use crate::pomdp::{BlindPolicy, TrivialUpperBound};

    fn planner(
        trials: u64,
        seed: u64,
    ) -> DespotPlanner<BlindPolicy<TigerAction>, TrivialUpperBound> {
        let cfg = DespotConfig {
            budget: Budget::simulations(trials),
            scenarios: 500,
            max_depth: 20,
            seed,
            ..Default::default()
        };
        DespotPlanner::new(cfg, BlindPolicy(TigerAction::Listen), TrivialUpperBound).unwrap()
    }

    #[test]
    fn tiger_listens_then_opens_the_other_door() {
        let t = Tiger::default();
        let mut p = planner(2_000, 1);
        let mut b = DiscreteBelief::initial(&t).unwrap();
        assert_eq!(p.plan(&t, &b).unwrap().action, TigerAction::Listen);
        b.update(&t, TigerAction::Listen, &TigerObservation::HearRight);
        b.update(&t, TigerAction::Listen, &TigerObservation::HearRight);
        let d = p.plan(&t, &b).unwrap();
        assert_eq!(d.action, TigerAction::OpenLeft);
        assert!(d.stats.simulations > 0);
        assert!(d.stats.depth_reached >= 1);
    }

    #[test]
    fn bounds_bracket_the_values() {
        let t = Tiger::default();
        let mut p = planner(300, 2);
        let b = DiscreteBelief::initial(&t).unwrap();
        let d = p.plan(&t, &b).unwrap();
        // Listening forever is the default policy; no action can be worth less than it.
        let floor = -(1.0 - 0.95f64.powi(20)) / 0.05;
        assert!(d.action_values[0].value.unwrap() >= floor - 1e-9);
    }

    #[test]
    fn same_seed_same_decision() {
        let t = Tiger::default();
        let b = DiscreteBelief::initial(&t).unwrap();
        let a = planner(200, 7).plan(&t, &b).unwrap();
        let c = planner(200, 7).plan(&t, &b).unwrap();
        assert_eq!(a.action_values, c.action_values);
        assert_eq!(a.stats.tree_nodes, c.stats.tree_nodes);
    }

    #[test]
    fn a_leaf_stepped_again_has_the_states_it_was_valued_with() {
        use crate::pomdp::rocksample::{NearestGoodRockPolicy, RockSample, RockSampleUpperBound};
        let rs = RockSample::new(7, 8).unwrap();
        let k = 64;
        let config = DespotConfig {
            scenarios: k,
            max_depth: 30,
            ..Default::default()
        };
        let belief = DiscreteBelief::initial(&rs).unwrap();
        let mut rng = rng_from_seed(3);
        let scenarios: Vec<_> = (0..k as u32)
            .map(|i| (i, belief.sample(&mut rng)))
            .collect();
        let mut search = Search {
            model: &rs,
            lower: &NearestGoodRockPolicy,
            upper: &RockSampleUpperBound,
            config: &config,
            streams: ScenarioStreams::new(5, k),
            tree: DespotTree::new(rs.actions().len(), k),
            root: Vec::new(),
            position: vec![0; k],
            depth_reached: 0,
        };
        search.new_node(&scenarios, None, 0, u32::MAX, 0);
        search.root = scenarios;
        for _ in 0..40 {
            let leaf = search.explore();
            search.tree.backup(leaf);
        }
        let (mut leaves, mut shared) = (0, 0);
        for b in 1..search.tree.beliefs.len() as u32 {
            let node = search.tree.beliefs[b as usize].clone();
            let parent = &search.tree.beliefs[node.parent as usize];
            shared += usize::from(parent.ids == node.ids);
            if node.first_action != UNEXPANDED {
                let ids: Vec<u32> = search
                    .tree
                    .states_of_expanded(b)
                    .iter()
                    .map(|p| p.0)
                    .collect();
                assert_eq!(ids, search.tree.ids_of(b));
                continue;
            }
            let states = search.scenarios_of(b);
            let ids: Vec<u32> = states.iter().map(|p| p.0).collect();
            assert_eq!(ids, search.tree.ids_of(b), "node {b}");
            let (_, _, lower0, _) = search.initial_bounds(&states, node.depth as usize);
            assert_eq!(lower0.to_bits(), node.lower0.to_bits(), "node {b}");
            leaves += 1;
        }
        assert!(leaves > 100, "{leaves} leaves checked");
        assert!(shared > 10, "{shared} nodes share their parent's ids");
    }

    /// DESPOT as the RockSample validation cases run it (K = 100 here, depth 90, the
    /// nearest-good-rock policy, the exact MDP bound) on RockSample(7,8), one decision.
    fn plan_on_rocksample(
        belief: &dyn Belief<crate::pomdp::rocksample::RockState>,
        trials: u64,
    ) -> Decision<crate::pomdp::rocksample::RockAction> {
        use crate::pomdp::rocksample::{NearestGoodRockPolicy, RockSample, RockSampleMdpBound};
        let rs = RockSample::new(7, 8).unwrap();
        let bound = RockSampleMdpBound::new(&rs).unwrap();
        let config = DespotConfig {
            budget: Budget::simulations(trials),
            scenarios: 100,
            max_depth: 90,
            seed: 4,
            ..Default::default()
        };
        let mut p = DespotPlanner::new(config, NearestGoodRockPolicy, &bound).unwrap();
        p.plan(&rs, belief).unwrap()
    }

    /// The rover at `(x, 3)`, every rock bad but one far rock good in a tenth of the
    /// states: from the east edge (x = 6), leaving is the best action even by the upper
    /// bound, and it ends every scenario. Up to 1000 trials.
    fn plan_near_the_east_edge(x: i32) -> Decision<crate::pomdp::rocksample::RockAction> {
        use crate::belief::WeightedStates;
        use crate::pomdp::rocksample::{Cell, RockState};
        let at = |good| RockState {
            rover: Cell { x, y: 3 },
            good,
            exited: false,
        };
        // Rock 7 lies at (1, 6), 8 moves from the east edge.
        let belief =
            WeightedStates::from_weighted(vec![at(1 << 7), at(0)], vec![0.1, 0.9]).unwrap();
        plan_on_rocksample(&belief, 1_000)
    }

    /// At the root: the first trial shows that the root's gap is closed, and the search
    /// stops there instead of spending its budget on trials that stop at the root.
    #[test]
    fn a_best_action_that_ends_every_scenario_closes_the_gap() {
        let d = plan_near_the_east_edge(6);
        assert_eq!(d.action, crate::pomdp::rocksample::RockAction::East);
        assert_eq!(d.stats.stop, StopReason::Converged, "{:?}", d.stats);
        assert_eq!(d.stats.simulations, 1, "{:?}", d.stats);
        assert!(
            d.stats.bound_gap.is_some_and(|g| g.abs() < 1e-9),
            "{:?}",
            d.stats
        );
    }

    /// The root's bound gap is reported, and more trials on the same scenarios narrow it:
    /// with a consistent upper bound (the MDP value) and the default policy's exact value,
    /// expanding a node can only tighten its parent's bounds.
    #[test]
    fn the_reported_root_gap_narrows_with_trials() {
        let rs = crate::pomdp::rocksample::RockSample::new(7, 8).unwrap();
        let belief = DiscreteBelief::initial(&rs).unwrap();
        let gap = |trials| {
            let d = plan_on_rocksample(&belief, trials);
            assert_eq!(d.stats.stop, StopReason::SimulationBudget, "{:?}", d.stats);
            d.stats.bound_gap.unwrap()
        };
        let (few, more) = (gap(5), gap(200));
        assert!(few > 0.0 && more > 0.0, "{few} {more}");
        assert!(more < few, "{few} after 5 trials, {more} after 200");
    }

    /// One move from the edge, the node after East is such a node, expanded by the first
    /// trial. Unless its own gap closes there, every later trial stops at it having done
    /// nothing and the root never converges: all 1000 trials run.
    #[test]
    fn a_node_below_the_root_whose_best_action_ends_every_scenario_closes_its_gap() {
        let d = plan_near_the_east_edge(5);
        assert_eq!(d.action, crate::pomdp::rocksample::RockAction::East);
        assert_eq!(d.stats.stop, StopReason::Converged, "{:?}", d.stats);
        assert!(d.stats.simulations <= 2, "{:?}", d.stats);
    }

    #[test]
    fn bad_settings_are_refused() {
        let cfg = DespotConfig {
            scenarios: 0,
            ..Default::default()
        };
        assert!(
            DespotPlanner::new(cfg, BlindPolicy(TigerAction::Listen), TrivialUpperBound).is_err()
        );
        let cfg = DespotConfig {
            lambda: f64::INFINITY,
            ..Default::default()
        };
        assert!(
            DespotPlanner::new(cfg, BlindPolicy(TigerAction::Listen), TrivialUpperBound).is_err()
        );
    }
}
