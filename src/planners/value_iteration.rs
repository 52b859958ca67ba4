//! Value iteration on the fully observable MDP underlying an enumerable POMDP.
//!
//! QMDP is built on its Q table; DESPOT may use its values as an upper bound.

use super::PlanError;
use crate::pomdp::EnumerablePomdp;
use serde::{Deserialize, Serialize};

/// Settings of [`ValueIteration::solve`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueIterationConfig {
    /// Stop when the guaranteed distance to the optimal values, `γ/(1−γ) · max|ΔV|`, is
    /// below this. Default 1e-6.
    pub tolerance: f64,
    /// Give up after this many sweeps (the result then says it did not converge).
    /// Default 100 000.
    pub max_iterations: usize,
    /// Refuse models with more states than this (the transition table is held in memory).
    /// Default 2 000 000.
    pub max_states: usize,
}

impl Default for ValueIterationConfig {
    fn default() -> Self {
        ValueIterationConfig {
            tolerance: 1e-6,
            max_iterations: 100_000,
            max_states: 2_000_000,
        }
    }
}

/// The solved MDP: optimal values and Q values of every state.
#[derive(Clone, Debug)]
pub struct ValueIteration {
    q: Vec<f64>,
    v: Vec<f64>,
    actions: usize,
    /// Sweeps performed.
    pub iterations: usize,
    /// Bound on `max_s |V(s) − V*(s)|` at the end.
    pub error_bound: f64,
    /// Whether the tolerance was met.
    pub converged: bool,
}

impl ValueIteration {
    /// Solves the MDP of `model` by Gauss-Seidel value iteration.
    pub fn solve<M: EnumerablePomdp>(
        model: &M,
        config: &ValueIterationConfig,
    ) -> Result<Self, PlanError> {
        let n = model.num_states();
        let actions = model.actions();
        let na = actions.len();
        if na == 0 {
            return Err(PlanError::NoActions);
        }
        if n > config.max_states {
            return Err(PlanError::InvalidConfig(format!(
                "the model has {n} states, more than value iteration's limit of {}",
                config.max_states
            )));
        }
        if !(config.tolerance > 0.0 && config.tolerance.is_finite()) {
            return Err(PlanError::InvalidConfig(format!(
                "tolerance {} is not a positive number",
                config.tolerance
            )));
        }
        let gamma = model.discount();
        // Transition table in compressed rows: row (s, a) holds its successors.
        let mut offsets = Vec::with_capacity(n * na + 1);
        let mut targets: Vec<u32> = Vec::new();
        let mut probs: Vec<f64> = Vec::new();
        let mut rewards = Vec::with_capacity(n * na);
        let mut terminal = vec![false; n];
        let mut buf = Vec::new();
        offsets.push(0u32);
        for (s, is_terminal) in terminal.iter_mut().enumerate() {
            *is_terminal = model.is_terminal(&model.state(s));
            for &a in actions {
                let mut reward = 0.0;
                if !*is_terminal {
                    buf.clear();
                    reward = model.transitions_and_reward(s, a, &mut buf);
                    for &(sp, p) in &buf {
                        targets.push(sp as u32);
                        probs.push(p);
                    }
                }
                rewards.push(reward);
                offsets.push(targets.len() as u32);
            }
        }
        let backup = |v: &[f64], row: usize| -> f64 {
            let (lo, hi) = (offsets[row] as usize, offsets[row + 1] as usize);
            let future: f64 = (lo..hi).map(|k| probs[k] * v[targets[k] as usize]).sum();
            rewards[row] + gamma * future
        };
        let mut v = vec![0.0; n];
        let factor = if gamma < 1.0 {
            gamma / (1.0 - gamma)
        } else {
            f64::INFINITY
        };
        let mut iterations = 0;
        let mut error_bound = f64::INFINITY;
        while iterations < config.max_iterations {
            iterations += 1;
            let mut delta: f64 = 0.0;
            for s in 0..n {
                if terminal[s] {
                    continue;
                }
                let best = (0..na)
                    .map(|a| backup(&v, s * na + a))
                    .fold(f64::NEG_INFINITY, f64::max);
                delta = delta.max((best - v[s]).abs());
                v[s] = best;
            }
            error_bound = factor * delta;
            if error_bound < config.tolerance {
                break;
            }
        }
        let q = (0..n * na).map(|row| backup(&v, row)).collect();
        Ok(ValueIteration {
            q,
            v,
            actions: na,
            iterations,
            converged: error_bound < config.tolerance,
            error_bound,
        })
    }

    /// Number of states solved.
    pub fn num_states(&self) -> usize {
        self.v.len()
    }

    /// `V*(s)`.
    pub fn value(&self, state: usize) -> f64 {
        self.v[state]
    }

    /// `Q*(s, a)` for the action at position `action`.
    pub fn q(&self, state: usize, action: usize) -> f64 {
        self.q[state * self.actions + action]
    }

    /// All Q values of `state`, in action order.
    pub fn q_row(&self, state: usize) -> &[f64] {
        &self.q[state * self.actions..(state + 1) * self.actions]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::rocksample::RockSample;
    use crate::pomdp::tiger::Tiger;

    #[test]
    fn tiger_mdp_value_is_ten_per_step() {
        let vi =
            ValueIteration::solve(&Tiger::default(), &ValueIterationConfig::default()).unwrap();
        assert!(vi.converged);
        assert!((vi.value(0) - 200.0).abs() < 1e-5, "{}", vi.value(0));
        // Opening the tiger's door: -100 now, then the MDP value.
        assert!((vi.q(0, 1) - (-100.0 + 0.95 * 200.0)).abs() < 1e-5);
    }

    #[test]
    fn rocksample_exit_value() {
        let rs = RockSample::new(7, 8).unwrap();
        let vi = ValueIteration::solve(&rs, &ValueIterationConfig::default()).unwrap();
        // With every rock bad, the best plan walks east: 6 moves then the +10 exit.
        let s = rs.state_index(&crate::pomdp::rocksample::RockState {
            rover: rs.start(),
            good: 0,
            exited: false,
        });
        assert!((vi.value(s) - 10.0 * 0.95f64.powi(6)).abs() < 1e-6);
    }

    #[test]
    fn refuses_oversized_models() {
        let cfg = ValueIterationConfig {
            max_states: 10,
            ..Default::default()
        };
        assert!(matches!(
            ValueIteration::solve(&RockSample::new(7, 8).unwrap(), &cfg),
            Err(PlanError::InvalidConfig(_))
        ));
    }
}
