//! Adding a planner: implement [`Planner`] for any model the generative interface
//! describes, and every problem (Tiger, RockSample, the right-of-way POMDP) can use it.
//!
//! This one is the one-step greedy baseline: for each action it samples states from the
//! belief, steps the model once, and picks the best mean immediate reward. To offer it to
//! the service's sessions, add a variant to `PlannerKind` and an arm to `build_planner`
//! (`src/pipeline/planners.rs`); see docs/ARCHITECTURE.md.
//!
//! `cargo run --release --example custom_planner`

use rowguard::Planner;
use rowguard::belief::{Belief, DiscreteBelief};
use rowguard::planners::{
    ActionValue, ConfidenceBasis, Decision, PlanError, SearchStats, StopReason, argmax,
};
use rowguard::pomdp::Pomdp;
use rowguard::pomdp::tiger::{Tiger, TigerObservation};
use rowguard::rng::{SimRng, rng_from_seed};
use std::time::Instant;

/// The best action by one step of lookahead on `samples` sampled states.
struct GreedyPlanner {
    samples: usize,
    rng: SimRng,
}

impl<M: Pomdp> Planner<M> for GreedyPlanner {
    fn name(&self) -> &'static str {
        "greedy"
    }

    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError> {
        let start = Instant::now();
        let actions = model.actions();
        let mut totals = vec![0.0; actions.len()];
        for _ in 0..self.samples {
            let state = belief.sample(&mut self.rng);
            for (total, &action) in totals.iter_mut().zip(actions) {
                *total += model.step(&state, action, &mut self.rng).reward;
            }
        }
        let means: Vec<f64> = totals.iter().map(|t| t / self.samples as f64).collect();
        let best = argmax(means.iter().copied()).ok_or(PlanError::NoActions)?;
        Ok(Decision {
            action: actions[best],
            confidence: 1.0 / actions.len() as f64,
            confidence_basis: ConfidenceBasis::VisitShare,
            action_values: actions
                .iter()
                .zip(&means)
                .map(|(&action, &v)| ActionValue {
                    action,
                    value: Some(v),
                    visits: self.samples as u64,
                })
                .collect(),
            intents: Vec::new(),
            intents_of_belief: false,
            stats: SearchStats {
                simulations: (self.samples * actions.len()) as u64,
                depth_reached: 1,
                tree_nodes: 0,
                elapsed: start.elapsed(),
                stop: StopReason::SimulationBudget,
                bound_gap: None,
            },
        })
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let tiger = Tiger::default();
    let mut planner = GreedyPlanner {
        samples: 1_000,
        rng: rng_from_seed(7),
    };
    let mut belief = DiscreteBelief::initial(&tiger)?;
    // One step ahead, listening always costs and opening is a gamble until the belief is
    // sure: the greedy planner listens, then opens the door the growls point away from.
    for _ in 0..3 {
        let decision = planner.plan(&tiger, &belief)?;
        let values: Vec<String> = decision
            .action_values
            .iter()
            .map(|v| format!("{:?} {:.1}", v.action, v.value.unwrap_or(f64::NAN)))
            .collect();
        println!(
            "{}: {:?}   ({})",
            Planner::<Tiger>::name(&planner),
            decision.action,
            values.join(", ")
        );
        belief.update(&tiger, decision.action, &TigerObservation::HearLeft);
    }
    Ok(())
}
