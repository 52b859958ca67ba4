//! POMCP (Silver & Veness 2010): Monte-Carlo tree search over action-observation
//! histories.
//!
//! Each simulation draws a state from the root belief and descends the tree, choosing
//! actions by UCB1 and following the observation the model samples; the first new history
//! it reaches is added to the tree and valued by a rollout. Every history node keeps the
//! states simulations reached it in: its particle belief. With tree reuse on, the subtree of
//! the actual action and observation becomes the next root (its statistics carry over).
//! The root belief itself is whatever the caller passes to [`Planner::plan`]: filtering is
//! not the planner's job (as in BasicPOMCP.jl).

mod tree;

use super::{
    ActionValue, Budget, ConfidenceBasis, Decision, Interrupt, PlanError, Planner, SearchClock,
    SearchStats, argmax,
};
use crate::belief::Belief;
use crate::pomdp::{ActionPreference, Pomdp, RolloutPolicy, UniformRollout};
use crate::rng::{SimRng, rng_from_seed};
use serde::{Deserialize, Serialize};
use std::time::Duration;
use tree::{Tree, UNEXPANDED};

/// Settings of [`PomcpPlanner`]; the defaults are the paper's (150 simulations, depth 6,
/// a 50 ms deadline).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PomcpConfig {
    /// Simulations and wall-clock time per decision, whichever ends first.
    pub budget: Budget,
    /// Maximum depth of a simulation (tree plus rollout) below the root.
    pub max_depth: usize,
    /// UCB1 exploration constant `c` in `Q + c·sqrt(ln N / n)`; scale it to the spread of
    /// returns. Default 1.
    pub exploration: f64,
    /// Keep the subtree of the actual action and observation for the next decision.
    pub reuse_tree: bool,
    /// Most particles kept per history node (0: keep none).
    pub node_particles: usize,
    /// Prior visits given to actions the rollout policy prefers.
    pub prior_visits: u64,
    /// Prior mean value given to actions the rollout policy prefers.
    pub prior_value: f64,
    /// Seed of the planner's random stream.
    pub seed: u64,
}

impl Default for PomcpConfig {
    fn default() -> Self {
        PomcpConfig {
            budget: Budget::new(150, Duration::from_millis(50)),
            max_depth: 6,
            exploration: 1.0,
            reuse_tree: false,
            node_particles: 256,
            prior_visits: 10,
            prior_value: 0.0,
            seed: 0,
        }
    }
}

impl PomcpConfig {
    fn check(&self) -> Result<(), PlanError> {
        self.budget.check()?;
        if self.max_depth == 0 {
            return Err(PlanError::InvalidConfig(
                "max_depth must be at least 1".into(),
            ));
        }
        if !(self.exploration.is_finite() && self.exploration >= 0.0) {
            return Err(PlanError::InvalidConfig(format!(
                "exploration is {}, not a finite non-negative number",
                self.exploration
            )));
        }
        if !self.prior_value.is_finite() {
            return Err(PlanError::InvalidConfig(
                "prior_value must be finite".into(),
            ));
        }
        Ok(())
    }
}

/// The POMCP planner, generic over the model and its rollout policy.
pub struct PomcpPlanner<M: Pomdp, P: RolloutPolicy<M> = UniformRollout> {
    config: PomcpConfig,
    policy: P,
    tree: Tree<M::State, M::Observation>,
    knowledge: Option<P::Knowledge>,
    rng: SimRng,
    /// Raised from outside: the search stops after the simulation it is in.
    interrupt: Interrupt,
}

impl<M: Pomdp> PomcpPlanner<M, UniformRollout> {
    /// POMCP with uniformly random rollouts.
    pub fn new(model: &M, config: PomcpConfig) -> Result<Self, PlanError> {
        Self::with_policy(model, config, UniformRollout)
    }
}

impl<M: Pomdp, P: RolloutPolicy<M>> PomcpPlanner<M, P> {
    /// POMCP with a problem-specific rollout policy and node prior.
    pub fn with_policy(model: &M, config: PomcpConfig, policy: P) -> Result<Self, PlanError> {
        config.check()?;
        let n = model.actions().len();
        if n == 0 {
            return Err(PlanError::NoActions);
        }
        Ok(PomcpPlanner {
            rng: rng_from_seed(config.seed),
            interrupt: Interrupt::default(),
            tree: Tree::new(n),
            knowledge: None,
            policy,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &PomcpConfig {
        &self.config
    }

    /// The particles of the history node reached from the current root by `action` and
    /// `observation`, if the last search created it and the tree is kept
    /// ([`PomcpConfig::reuse_tree`]; otherwise it is dropped once the search answers).
    pub fn particles_after(
        &self,
        model: &M,
        action: M::Action,
        observation: &M::Observation,
    ) -> Option<&[M::State]> {
        let a = model.action_index(action)?;
        let h = self.tree.root_child(a, observation)?;
        Some(&self.tree.histories[h as usize].particles)
    }
}

/// One search: the borrowed pieces a simulation needs.
struct Search<'a, M: Pomdp, P: RolloutPolicy<M>> {
    model: &'a M,
    policy: &'a P,
    config: &'a PomcpConfig,
    tree: &'a mut Tree<M::State, M::Observation>,
    rng: &'a mut SimRng,
    prefs: Vec<ActionPreference>,
    gamma: f64,
    depth_reached: usize,
}

impl<M: Pomdp, P: RolloutPolicy<M>> Search<'_, M, P> {
    fn expand(&mut self, h: u32, state: &M::State, knowledge: &P::Knowledge) {
        self.policy
            .preferences(self.model, state, knowledge, &mut self.prefs);
        if self.prefs.iter().all(|p| *p == ActionPreference::Illegal) {
            self.prefs.fill(ActionPreference::Legal);
        }
        let (visits, value) = (self.config.prior_visits, self.config.prior_value);
        let priors = self.prefs.iter().map(|p| match p {
            ActionPreference::Illegal => (false, 0, 0.0),
            ActionPreference::Legal => (true, 0, 0.0),
            ActionPreference::Preferred => (true, visits, value),
        });
        self.tree.expand(h, priors);
    }

    /// UCB1 over the legal actions of expanded node `h`; untried actions first.
    fn select(&self, h: u32) -> usize {
        let first = self.tree.histories[h as usize].first_action as usize;
        let nodes = &self.tree.actions[first..first + self.tree.num_actions];
        let total: u64 = nodes.iter().filter(|n| n.legal).map(|n| n.visits).sum();
        let log_n = (total.max(1) as f64).ln();
        let mut best = (0, f64::NEG_INFINITY);
        for (i, n) in nodes.iter().enumerate() {
            if !n.legal {
                continue;
            }
            if n.visits == 0 {
                return i;
            }
            let score = n.value + self.config.exploration * (log_n / n.visits as f64).sqrt();
            if score > best.1 {
                best = (i, score);
            }
        }
        best.0
    }

    fn simulate(
        &mut self,
        state: &M::State,
        h: u32,
        depth: usize,
        knowledge: &mut P::Knowledge,
    ) -> f64 {
        if self.model.is_terminal(state) {
            return 0.0;
        }
        if depth >= self.config.max_depth {
            return self.policy.leaf_value(self.model, state);
        }
        self.depth_reached = self.depth_reached.max(depth);
        if self.tree.histories[h as usize].first_action == UNEXPANDED {
            self.expand(h, state, knowledge);
        }
        let a = self.select(h);
        let action = self.model.actions()[a];
        let step = self.model.step(state, action, self.rng);
        self.policy
            .update_knowledge(self.model, knowledge, action, &step.observation);
        let an = self.tree.histories[h as usize].first_action as usize + a;
        let future = match self.tree.child(an, &step.observation) {
            Ok(child) => {
                self.keep_particle(child, &step.next);
                self.simulate(&step.next, child, depth + 1, knowledge)
            }
            Err(vacant) => {
                let child = self.tree.push_history();
                self.tree.actions[an]
                    .children
                    .insert(vacant, step.observation.clone(), child);
                self.keep_particle(child, &step.next);
                self.tree.histories[child as usize].visits += 1;
                self.rollout(step.next, depth + 1, knowledge)
            }
        };
        let ret = step.reward + self.gamma * future;
        let node = &mut self.tree.actions[an];
        node.visits += 1;
        node.value += (ret - node.value) / node.visits as f64;
        self.tree.histories[h as usize].visits += 1;
        ret
    }

    fn keep_particle(&mut self, h: u32, state: &M::State) {
        let particles = &mut self.tree.histories[h as usize].particles;
        if particles.len() < self.config.node_particles {
            particles.push(state.clone());
        }
    }

    fn rollout(
        &mut self,
        mut state: M::State,
        mut depth: usize,
        knowledge: &mut P::Knowledge,
    ) -> f64 {
        let mut total = 0.0;
        let mut discount = 1.0;
        while depth < self.config.max_depth && !self.model.is_terminal(&state) {
            let a = self.policy.rollout_action(
                self.model,
                &state,
                knowledge,
                &mut self.prefs,
                self.rng,
            );
            let action = self.model.actions()[a];
            let step = self.model.step(&state, action, self.rng);
            self.policy
                .update_knowledge(self.model, knowledge, action, &step.observation);
            total += discount * step.reward;
            discount *= self.gamma;
            state = step.next;
            depth += 1;
        }
        if !self.model.is_terminal(&state) {
            total += discount * self.policy.leaf_value(self.model, &state);
        }
        total
    }
}

impl<M: Pomdp, P: RolloutPolicy<M>> Planner<M> for PomcpPlanner<M, P> {
    fn name(&self) -> &'static str {
        "pomcp"
    }

    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError> {
        let actions = model.actions();
        if actions.len() != self.tree.num_actions {
            return Err(PlanError::InvalidConfig(format!(
                "the planner was built for {} actions, the model has {}",
                self.tree.num_actions,
                actions.len()
            )));
        }
        let mut live = false;
        belief.for_each_weighted(&mut |s, _| live |= !model.is_terminal(s));
        if !live {
            return Err(PlanError::TerminalBelief);
        }
        // Without reuse the tree is empty here: every search clears it once it ends.
        let root_knowledge = self
            .knowledge
            .get_or_insert_with(|| self.policy.initial_knowledge(model))
            .clone();
        let mut clock = SearchClock::interruptible(self.config.budget, &self.interrupt);
        let mut search = Search {
            model,
            policy: &self.policy,
            config: &self.config,
            tree: &mut self.tree,
            rng: &mut self.rng,
            prefs: vec![ActionPreference::Legal; actions.len()],
            gamma: model.discount(),
            depth_reached: 0,
        };
        let stop = loop {
            if let Some(reason) = clock.exhausted() {
                break reason;
            }
            let state = belief.sample(search.rng);
            let mut knowledge = root_knowledge.clone();
            search.simulate(&state, 0, 0, &mut knowledge);
            clock.tick();
        };
        let depth_reached = search.depth_reached;
        let first = self.tree.histories[0].first_action;
        if first == UNEXPANDED {
            // Only possible if every sampled root state was terminal.
            if !self.config.reuse_tree {
                self.tree.clear();
            }
            return Err(PlanError::TerminalBelief);
        }
        let nodes = &self.tree.actions[first as usize..first as usize + actions.len()];
        let chosen = argmax(nodes.iter().map(|n| {
            if n.legal && n.visits > 0 {
                n.value
            } else {
                f64::NAN
            }
        }))
        .unwrap_or(0);
        let values = actions
            .iter()
            .zip(nodes)
            .map(|(a, n)| ActionValue {
                action: *a,
                value: (n.legal && n.visits > 0).then_some(n.value),
                visits: n.visits,
            })
            .collect();
        let visit_share = || {
            let total: u64 = nodes.iter().filter(|n| n.legal).map(|n| n.visits).sum();
            let share = nodes[chosen].visits as f64 / total.max(1) as f64;
            (share, ConfidenceBasis::VisitShare)
        };
        let stats = SearchStats {
            simulations: clock.done(),
            depth_reached,
            tree_nodes: self.tree.len(),
            elapsed: clock.elapsed(),
            stop,
            bound_gap: None,
        };
        let decision = Decision::reported(model, belief, values, chosen, visit_share, stats);
        // Without reuse nothing reads the tree again: an idle session does not keep it.
        if !self.config.reuse_tree {
            self.tree.clear();
        }
        Ok(decision)
    }

    fn advance(&mut self, model: &M, action: M::Action, observation: &M::Observation) {
        let knowledge = self
            .knowledge
            .get_or_insert_with(|| self.policy.initial_knowledge(model));
        self.policy
            .update_knowledge(model, knowledge, action, observation);
        let child = model
            .action_index(action)
            .and_then(|a| self.tree.root_child(a, observation));
        match (self.config.reuse_tree, child) {
            (true, Some(h)) => self.tree.reroot(h),
            _ => self.tree.clear(),
        }
    }

    fn reset(&mut self) {
        self.tree.clear();
        self.knowledge = None;
    }

    fn set_interrupt(&mut self, interrupt: Interrupt) {
        self.interrupt = interrupt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::DiscreteBelief;
    use crate::planners::StopReason;
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerObservation, TigerState};

    fn tiger_config(sims: u64) -> PomcpConfig {
        PomcpConfig {
            budget: Budget::simulations(sims),
            max_depth: 20,
            exploration: 100.0,
            seed: 4,
            ..Default::default()
        }
    }

    #[test]
    fn tiger_listens_then_opens_the_other_door() {
        let t = Tiger::default();
        let mut p = PomcpPlanner::new(&t, tiger_config(20_000)).unwrap();
        let mut b = DiscreteBelief::initial(&t).unwrap();
        assert_eq!(p.plan(&t, &b).unwrap().action, TigerAction::Listen);
        for _ in 0..2 {
            b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
            p.advance(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        }
        let d = p.plan(&t, &b).unwrap();
        assert_eq!(d.action, TigerAction::OpenRight);
        assert_eq!(d.stats.simulations, 20_000);
        assert_eq!(d.stats.stop, StopReason::SimulationBudget);
        assert_eq!(d.confidence_basis, ConfidenceBasis::VisitShare);
        assert!(d.confidence > 0.5 && d.confidence <= 1.0);
    }

    #[test]
    fn same_seed_same_decision() {
        let t = Tiger::default();
        let b = DiscreteBelief::initial(&t).unwrap();
        let run = || {
            let mut p = PomcpPlanner::new(&t, tiger_config(3_000)).unwrap();
            p.plan(&t, &b).unwrap()
        };
        let (a, c) = (run(), run());
        assert_eq!(a.action_values, c.action_values);
        let mut other = tiger_config(3_000);
        other.seed = 5;
        let mut p = PomcpPlanner::new(&t, other).unwrap();
        assert_ne!(p.plan(&t, &b).unwrap().action_values, a.action_values);
    }

    #[test]
    fn node_particles_follow_the_observation() {
        let t = Tiger::default();
        let cfg = PomcpConfig {
            reuse_tree: true,
            ..tiger_config(5_000)
        };
        let mut p = PomcpPlanner::new(&t, cfg).unwrap();
        let b = DiscreteBelief::initial(&t).unwrap();
        p.plan(&t, &b).unwrap();
        // Without reuse the tree is gone once the search has answered.
        let mut dropped = PomcpPlanner::new(&t, tiger_config(5_000)).unwrap();
        dropped.plan(&t, &b).unwrap();
        assert!(
            dropped
                .particles_after(&t, TigerAction::Listen, &TigerObservation::HearLeft)
                .is_none()
        );
        let ps = p
            .particles_after(&t, TigerAction::Listen, &TigerObservation::HearLeft)
            .unwrap();
        let left = ps.iter().filter(|s| **s == TigerState::Left).count() as f64;
        let share = left / ps.len() as f64;
        assert!(ps.len() >= 100);
        assert!((share - 0.85).abs() < 0.1, "{share}");
    }

    #[test]
    fn tree_reuse_keeps_statistics() {
        let t = Tiger::default();
        let mut cfg = tiger_config(2_000);
        cfg.reuse_tree = true;
        let mut p = PomcpPlanner::new(&t, cfg).unwrap();
        let mut b = DiscreteBelief::initial(&t).unwrap();
        p.plan(&t, &b).unwrap();
        b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        p.advance(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        let kept: u64 = p.tree.histories[0].visits;
        assert!(kept > 100, "the subtree carried {kept} visits");
        let d = p.plan(&t, &b).unwrap();
        let visits: u64 = d.action_values.iter().map(|v| v.visits).sum();
        assert!(visits >= 2_000 + kept - 1);
    }

    #[test]
    fn deadline_stops_the_search() {
        let t = Tiger::default();
        let cfg = PomcpConfig {
            budget: Budget::deadline(Duration::from_millis(20)),
            max_depth: 20,
            ..Default::default()
        };
        let mut p = PomcpPlanner::new(&t, cfg).unwrap();
        let d = p.plan(&t, &DiscreteBelief::initial(&t).unwrap()).unwrap();
        assert_eq!(d.stats.stop, StopReason::Deadline);
        assert!(d.stats.simulations > 0);
    }

    #[test]
    fn bad_settings_are_refused() {
        let t = Tiger::default();
        let cfg = PomcpConfig {
            exploration: f64::NAN,
            ..Default::default()
        };
        assert!(PomcpPlanner::new(&t, cfg).is_err());
        let cfg = PomcpConfig {
            max_depth: 0,
            ..Default::default()
        };
        assert!(PomcpPlanner::new(&t, cfg).is_err());
    }
}
