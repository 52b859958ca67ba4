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
        if n >= SuccessorTable::NONE as usize {
            return Err(PlanError::InvalidConfig(format!(
                "the model has {n} states; value iteration indexes them in 32 bits"
            )));
        }
        let gamma = model.discount();
        // Row (s, a) of the table holds the successors of s under a.
        let mut table = SuccessorTable::with_rows(n * na);
        let mut rewards = Vec::with_capacity(n * na);
        let mut terminal = vec![false; n];
        let mut buf = Vec::new();
        for (s, is_terminal) in terminal.iter_mut().enumerate() {
            *is_terminal = model.is_terminal(&model.state(s));
            for &a in actions {
                let mut reward = 0.0;
                buf.clear();
                if !*is_terminal {
                    reward = model.transitions_and_reward(s, a, &mut buf);
                }
                table.push_row(&buf);
                rewards.push(reward);
            }
        }
        let backup =
            |v: &[f64], row: usize| -> f64 { rewards[row] + gamma * table.expected(v, row) };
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
        // Q in place of the rewards it is built from: one table less at the peak.
        let mut q = rewards;
        for (row, q) in q.iter_mut().enumerate() {
            *q += gamma * table.expected(&v, row);
        }
        Ok(ValueIteration {
            q,
            v,
            actions: na,
            iterations,
            converged: error_bound < config.tolerance,
            error_bound,
        })
    }

    /// The optimal values `V*`, by state index, without the Q table.
    pub fn into_values(self) -> Vec<f64> {
        self.v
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

/// The transition table by row `(s, a)`: one successor per row while every row is
/// deterministic (RockSample's all are), rows of (successor, probability) once one is not.
/// Either gives the same expected values, bit for bit.
enum SuccessorTable {
    /// Each row's only successor, reached with probability 1, or `NONE` if it has none.
    Deterministic(Vec<u32>),
    /// Row `r`'s successors are `targets[offsets[r]..offsets[r + 1]]`, with `probs`.
    Rows {
        offsets: Vec<u32>,
        targets: Vec<u32>,
        probs: Vec<f64>,
    },
}

impl SuccessorTable {
    /// A row without successors (a terminal state's).
    const NONE: u32 = u32::MAX;

    fn with_rows(rows: usize) -> Self {
        SuccessorTable::Deterministic(Vec::with_capacity(rows))
    }

    /// Appends the next row.
    fn push_row(&mut self, row: &[(usize, f64)]) {
        if let SuccessorTable::Deterministic(only) = self {
            match row {
                [] => return only.push(Self::NONE),
                [(sp, p)] if *p == 1.0 => return only.push(*sp as u32),
                _ => *self = Self::rows_from(std::mem::take(only)),
            }
        }
        if let SuccessorTable::Rows {
            offsets,
            targets,
            probs,
        } = self
        {
            targets.extend(row.iter().map(|&(sp, _)| sp as u32));
            probs.extend(row.iter().map(|&(_, p)| p));
            offsets.push(targets.len() as u32);
        }
    }

    /// The general form of a deterministic table.
    fn rows_from(only: Vec<u32>) -> Self {
        let mut offsets = Vec::with_capacity(only.capacity() + 1);
        let mut targets = Vec::with_capacity(only.len());
        offsets.push(0);
        for sp in only {
            if sp != Self::NONE {
                targets.push(sp);
            }
            offsets.push(targets.len() as u32);
        }
        let probs = vec![1.0; targets.len()];
        SuccessorTable::Rows {
            offsets,
            targets,
            probs,
        }
    }

    /// `Σ_s' T(s' | row) · v(s')`.
    fn expected(&self, v: &[f64], row: usize) -> f64 {
        match self {
            SuccessorTable::Deterministic(only) => match only[row] {
                // What a sum of no terms gives, as the general form's does.
                Self::NONE => -0.0,
                sp => v[sp as usize],
            },
            SuccessorTable::Rows {
                offsets,
                targets,
                probs,
            } => {
                let (lo, hi) = (offsets[row] as usize, offsets[row + 1] as usize);
                (lo..hi).map(|k| probs[k] * v[targets[k] as usize]).sum()
            }
        }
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
    fn a_table_that_turns_general_gives_the_same_expectations() {
        let rows: [&[(usize, f64)]; 5] = [
            &[],
            &[(3, 1.0)],
            &[(0, 1.0)],
            &[(1, 0.25), (2, 0.75)],
            &[(2, 1.0)],
        ];
        let mut table = SuccessorTable::with_rows(rows.len());
        let mut general = SuccessorTable::rows_from(Vec::new());
        for (i, row) in rows.iter().enumerate() {
            table.push_row(row);
            general.push_row(row);
            let deterministic = matches!(table, SuccessorTable::Deterministic(_));
            assert_eq!(deterministic, i < 3, "row {i}");
        }
        let v = [1.5, -2.0, 0.1, 7.0];
        let want: [f64; 5] = [-0.0, 7.0, 1.5, 0.25 * -2.0 + 0.75 * 0.1, 0.1];
        for (row, want) in want.iter().enumerate() {
            assert_eq!(
                table.expected(&v, row).to_bits(),
                want.to_bits(),
                "row {row}"
            );
            assert_eq!(
                general.expected(&v, row).to_bits(),
                want.to_bits(),
                "row {row}"
            );
        }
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
