//! QMDP (Littman, Cassandra & Kaelbling 1995): solve the fully observable MDP once, then
//! act on `Q(b, a) = Σ_s b(s) Q*(s, a)`.
//!
//! QMDP assumes all uncertainty vanishes after one step, so it never pays to gather
//! information; it is fast and good when the state is nearly observed.

use super::value_iteration::{ValueIteration, ValueIterationConfig};
use super::{
    ActionValue, Budget, ConfidenceBasis, Decision, PlanError, Planner, SearchClock, SearchStats,
    StopReason, argmax,
};
use crate::belief::Belief;
use crate::pomdp::{Decomposition, EnumerablePomdp, Pomdp};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Settings of [`QmdpPlanner`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QmdpConfig {
    /// Caps the belief states evaluated per decision and the time spent; the default is
    /// the paper's 50 ms deadline and no cap on states.
    pub budget: Budget,
    /// The offline value iteration.
    pub value_iteration: ValueIterationConfig,
}

impl Default for QmdpConfig {
    fn default() -> Self {
        QmdpConfig {
            budget: Budget::deadline(Duration::from_millis(50)),
            value_iteration: ValueIterationConfig::default(),
        }
    }
}

/// The QMDP planner: a Q table solved at construction, applied to beliefs.
#[derive(Clone, Debug)]
pub struct QmdpPlanner {
    solution: ValueIteration,
    config: QmdpConfig,
}

impl QmdpPlanner {
    /// Solves `model`'s MDP to the configured tolerance.
    pub fn new<M: EnumerablePomdp>(model: &M, config: QmdpConfig) -> Result<Self, PlanError> {
        config.budget.check()?;
        let solution = ValueIteration::solve(model, &config.value_iteration)?;
        Ok(QmdpPlanner { solution, config })
    }

    /// The underlying MDP solution.
    pub fn solution(&self) -> &ValueIteration {
        &self.solution
    }
}

impl<M: EnumerablePomdp> Planner<M> for QmdpPlanner {
    fn name(&self) -> &'static str {
        "qmdp"
    }

    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError> {
        let solution = &self.solution;
        let states = solution.num_states();
        belief_q_decision(model, belief, self.config.budget, |s, row| {
            let index = model.state_index(s);
            if index >= states {
                return Err(PlanError::UnknownState { index, states });
            }
            for (v, r) in row.iter_mut().zip(solution.q_row(index)) {
                *v = *r;
            }
            Ok(())
        })
    }
}

/// The QMDP decision both planners share: `Q(b, a) = Σ_s b(s) Q(s, a)` over the belief's
/// weighted states within `budget`, with `q_of(s, row)` writing `Q(s, ·)` into `row`. The
/// confidence is the belief's mass on states whose oracle action is the chosen one, or,
/// for models without an oracle, on states whose own best action it is.
fn belief_q_decision<M: Pomdp>(
    model: &M,
    belief: &dyn Belief<M::State>,
    budget: Budget,
    mut q_of: impl FnMut(&M::State, &mut [f64]) -> Result<(), PlanError>,
) -> Result<Decision<M::Action>, PlanError> {
    let actions = model.actions();
    let na = actions.len();
    if na == 0 {
        return Err(PlanError::NoActions);
    }
    let mut clock = SearchClock::start(budget);
    let mut q = vec![0.0; na];
    let mut best_mass = vec![0.0; na];
    let mut mass = 0.0;
    let mut stop = StopReason::Converged;
    let mut error = None;
    let mut row = vec![0.0; na];
    belief.for_each_weighted(&mut |s, w| {
        if error.is_some() || stop != StopReason::Converged {
            return;
        }
        if let Some(reason) = clock.exhausted() {
            stop = reason;
            return;
        }
        if let Err(e) = q_of(s, &mut row) {
            error = Some(e);
            return;
        }
        for (qa, r) in q.iter_mut().zip(&row) {
            *qa += w * r;
        }
        if let Some(a) = argmax(row.iter().copied()) {
            best_mass[a] += w;
        }
        mass += w;
        clock.tick();
    });
    if let Some(e) = error {
        return Err(e);
    }
    if mass > 0.0 {
        q.iter_mut().for_each(|v| *v /= mass);
        best_mass.iter_mut().for_each(|v| *v /= mass);
    }
    let chosen = argmax(q.iter().copied()).expect("at least one action");
    let values = actions
        .iter()
        .zip(&q)
        .map(|(a, v)| ActionValue {
            action: *a,
            value: Some(*v),
            visits: clock.done(),
        })
        .collect();
    let state_argmax_mass = || {
        (
            best_mass[chosen].clamp(0.0, 1.0),
            ConfidenceBasis::StateArgmaxMass,
        )
    };
    let stats = SearchStats {
        simulations: clock.done(),
        depth_reached: 1,
        tree_nodes: 0,
        elapsed: clock.elapsed(),
        stop,
        bound_gap: None,
    };
    Ok(Decision::reported(
        model,
        belief,
        values,
        chosen,
        state_argmax_mass,
        stats,
    ))
}

/// QMDP on a model too large to enumerate: each component model is solved exactly, and a
/// full state's Q value is a weighted sum of its components' (an additive utility
/// decomposition).
#[derive(Clone, Debug)]
pub struct FactoredQmdpPlanner<D> {
    solutions: std::sync::Arc<Vec<ValueIteration>>,
    decomposition: D,
    config: QmdpConfig,
}

impl<D> FactoredQmdpPlanner<D> {
    /// A planner over already solved components (component `c` is `solutions[c]`).
    pub fn new(
        solutions: std::sync::Arc<Vec<ValueIteration>>,
        decomposition: D,
        config: QmdpConfig,
    ) -> Result<Self, PlanError> {
        config.budget.check()?;
        if solutions.is_empty() {
            return Err(PlanError::InvalidConfig(
                "a factored QMDP needs at least one component".into(),
            ));
        }
        Ok(FactoredQmdpPlanner {
            solutions,
            decomposition,
            config,
        })
    }

    /// Solves `component` for use as one of the components.
    pub fn solve_component<E: EnumerablePomdp>(
        component: &E,
        config: &QmdpConfig,
    ) -> Result<ValueIteration, PlanError> {
        ValueIteration::solve(component, &config.value_iteration)
    }
}

impl<M: Pomdp, D: Decomposition<M>> Planner<M> for FactoredQmdpPlanner<D> {
    fn name(&self) -> &'static str {
        "qmdp"
    }

    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError> {
        let mut parts = Vec::new();
        let (solutions, decomposition) = (&self.solutions, &self.decomposition);
        belief_q_decision(model, belief, self.config.budget, |s, row| {
            parts.clear();
            decomposition.project(s, &mut parts);
            row.iter_mut().for_each(|v| *v = 0.0);
            for &(c, index, weight) in &parts {
                let Some(solution) = solutions.get(c) else {
                    return Err(PlanError::InvalidConfig(format!("no solved component {c}")));
                };
                if index >= solution.num_states() {
                    return Err(PlanError::UnknownState {
                        index,
                        states: solution.num_states(),
                    });
                }
                for (v, r) in row.iter_mut().zip(solution.q_row(index)) {
                    *v += weight * r;
                }
            }
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::DiscreteBelief;
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerObservation};

    #[test]
    fn tiger_listens_then_opens_the_other_door() {
        let t = Tiger::default();
        let mut p = QmdpPlanner::new(&t, QmdpConfig::default()).unwrap();
        let mut b = DiscreteBelief::initial(&t).unwrap();
        assert_eq!(p.plan(&t, &b).unwrap().action, TigerAction::Listen);
        b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        assert_eq!(p.plan(&t, &b).unwrap().action, TigerAction::Listen);
        b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        let d = p.plan(&t, &b).unwrap();
        assert_eq!(d.action, TigerAction::OpenRight);
        assert_eq!(d.confidence_basis, ConfidenceBasis::StateArgmaxMass);
        // P(tiger left) after two agreeing listens.
        let p_left = 0.85f64.powi(2) / (0.85f64.powi(2) + 0.15f64.powi(2));
        assert!((d.confidence - p_left).abs() < 1e-9);
        // Q(b, open right) = p·(10 + γV) + (1-p)·(-100 + γV) with V = 200.
        let expected = p_left * 10.0 + (1.0 - p_left) * -100.0 + 0.95 * 200.0;
        assert!((d.action_values[2].value.unwrap() - expected).abs() < 1e-4);
    }

    #[test]
    fn budget_caps_states_evaluated() {
        let t = Tiger::default();
        let cfg = QmdpConfig {
            budget: Budget::simulations(1),
            ..Default::default()
        };
        let mut p = QmdpPlanner::new(&t, cfg).unwrap();
        let d = p.plan(&t, &DiscreteBelief::initial(&t).unwrap()).unwrap();
        assert_eq!(d.stats.simulations, 1);
        assert_eq!(d.stats.stop, StopReason::SimulationBudget);
    }
}
