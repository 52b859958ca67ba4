//! Beliefs: probability distributions over hidden states, and the filters that update them.
//!
//! * [`Belief`] is what a planner reads: draw a state, or visit the weighted support.
//! * [`WeightedStates`] is the normalised weighted set both filters below keep.
//! * [`ParticleFilter`] is a weighted particle filter for any model with an observation
//!   likelihood; it resamples when the effective sample size drops and recovers, without
//!   ever emptying, when no particle explains an observation.
//! * [`DiscreteBelief`] is the exact Bayes filter for enumerable models.
//!
//! Both filters report what an update did in an [`UpdateReport`], including whether the
//! recovery path was taken. `docs/BELIEFS.md` describes the recovery rules.

mod discrete;
mod particle;

pub use discrete::DiscreteBelief;
pub use particle::{ParticleFilter, ParticleFilterConfig};

use crate::rng::SimRng;
use rand::RngExt;

/// A distribution over states, as planners see it.
pub trait Belief<S> {
    /// Draws one state with probability equal to its weight.
    fn sample(&self, rng: &mut SimRng) -> S;

    /// Calls `f(state, weight)` for every state with non-zero weight; weights sum to one.
    fn for_each_weighted(&self, f: &mut dyn FnMut(&S, f64));

    /// Number of states with non-zero weight.
    fn support_size(&self) -> usize;
}

/// Errors in building a belief.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BeliefError {
    /// No states were given.
    #[error("a belief needs at least one state")]
    Empty,
    /// States and weights differ in number.
    #[error("{states} states but {weights} weights")]
    LengthMismatch {
        /// Number of states.
        states: usize,
        /// Number of weights.
        weights: usize,
    },
    /// A weight is negative, NaN or infinite.
    #[error("weight {index} is {value}, not a finite non-negative number")]
    BadWeight {
        /// Position of the weight.
        index: usize,
        /// The weight.
        value: f64,
    },
    /// The weights sum to zero.
    #[error("the weights sum to zero")]
    ZeroMass,
    /// A filter was configured with zero particles or a threshold outside `[0, 1]`.
    #[error("invalid particle filter setting: {0}")]
    BadConfig(String),
}

/// What one belief update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateReport {
    /// Total likelihood of the observation under the predicted belief (before normalising);
    /// zero when the recovery path was taken.
    pub evidence: f64,
    /// Effective sample size after the update, `1 / Σ w²`.
    pub effective_sample_size: f64,
    /// Whether the particles were resampled.
    pub resampled: bool,
    /// Set when no state explained the observation and the filter recovered.
    pub recovery: Option<Recovery>,
}

/// How a filter recovered from an observation that no state explained.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Recovery {
    /// Fresh propagations of resampled particles found states consistent with the
    /// observation, on the given attempt (1-based).
    Repropagated(u32),
    /// Nothing explained the observation: the belief is the prediction alone, as if the
    /// observation had not been received.
    ObservationIgnored,
}

/// A normalised weighted set of states with a cumulative table for `O(log n)` draws.
#[derive(Clone, Debug)]
pub struct WeightedStates<S> {
    states: Vec<S>,
    weights: Vec<f64>,
    cumulative: Vec<f64>,
}

impl<S: Clone> WeightedStates<S> {
    /// Equal weights on `states`.
    pub fn uniform(states: Vec<S>) -> Result<Self, BeliefError> {
        let n = states.len();
        Self::from_weighted(states, vec![1.0; n])
    }

    /// `states` with unnormalised `weights`; they are checked and normalised.
    pub fn from_weighted(states: Vec<S>, weights: Vec<f64>) -> Result<Self, BeliefError> {
        if states.is_empty() {
            return Err(BeliefError::Empty);
        }
        if states.len() != weights.len() {
            return Err(BeliefError::LengthMismatch {
                states: states.len(),
                weights: weights.len(),
            });
        }
        if let Some((index, &value)) = weights
            .iter()
            .enumerate()
            .find(|(_, w)| !w.is_finite() || **w < 0.0)
        {
            return Err(BeliefError::BadWeight { index, value });
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(BeliefError::ZeroMass);
        }
        let weights: Vec<f64> = weights.iter().map(|w| w / total).collect();
        let mut acc = 0.0;
        let cumulative = weights
            .iter()
            .map(|w| {
                acc += w;
                acc
            })
            .collect();
        Ok(WeightedStates {
            states,
            weights,
            cumulative,
        })
    }

    /// The states, in order.
    pub fn states(&self) -> &[S] {
        &self.states
    }

    /// The normalised weights, in the order of [`WeightedStates::states`].
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Number of entries (including zero-weight ones).
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Always false: a `WeightedStates` is never empty.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Effective sample size `1 / Σ w²`.
    pub fn effective_sample_size(&self) -> f64 {
        1.0 / self.weights.iter().map(|w| w * w).sum::<f64>()
    }

    /// The index drawn by the uniform number `u` in `[0, 1)`.
    fn index_at(&self, u: f64) -> usize {
        let total = *self.cumulative.last().expect("never empty");
        let target = u * total;
        let i = self.cumulative.partition_point(|c| *c <= target);
        i.min(self.states.len() - 1)
    }

    /// Systematic resampling to `n` equally weighted states (low variance: one uniform
    /// number, `n` evenly spaced pointers).
    pub fn resample_systematic(&self, n: usize, rng: &mut SimRng) -> Vec<S> {
        let offset: f64 = rng.random::<f64>();
        (0..n)
            .map(|i| self.states[self.index_at((i as f64 + offset) / n as f64)].clone())
            .collect()
    }
}

impl<S: Clone> Belief<S> for WeightedStates<S> {
    fn sample(&self, rng: &mut SimRng) -> S {
        self.states[self.index_at(rng.random::<f64>())].clone()
    }

    fn for_each_weighted(&self, f: &mut dyn FnMut(&S, f64)) {
        for (s, w) in self.states.iter().zip(&self.weights) {
            if *w > 0.0 {
                f(s, *w);
            }
        }
    }

    fn support_size(&self) -> usize {
        self.weights.iter().filter(|w| **w > 0.0).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_from_seed;

    #[test]
    fn rejects_bad_weights() {
        assert_eq!(
            WeightedStates::<u8>::from_weighted(vec![], vec![]).unwrap_err(),
            BeliefError::Empty
        );
        assert!(matches!(
            WeightedStates::from_weighted(vec![1, 2], vec![1.0, f64::NAN]),
            Err(BeliefError::BadWeight { index: 1, .. })
        ));
        assert!(matches!(
            WeightedStates::from_weighted(vec![1], vec![-1.0]),
            Err(BeliefError::BadWeight { index: 0, .. })
        ));
        assert_eq!(
            WeightedStates::from_weighted(vec![1, 2], vec![0.0, 0.0]).unwrap_err(),
            BeliefError::ZeroMass
        );
        assert!(matches!(
            WeightedStates::from_weighted(vec![1, 2], vec![1.0]),
            Err(BeliefError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn sampling_follows_weights_and_skips_zero_weights() {
        let b = WeightedStates::from_weighted(vec!['a', 'b', 'c'], vec![3.0, 0.0, 1.0]).unwrap();
        let mut rng = rng_from_seed(3);
        let n = 40_000;
        let a = (0..n).filter(|_| b.sample(&mut rng) == 'a').count();
        assert!((a as f64 / n as f64 - 0.75).abs() < 0.01);
        assert!((0..1000).all(|_| b.sample(&mut rng) != 'b'));
        assert_eq!(b.support_size(), 2);
        let mut total = 0.0;
        b.for_each_weighted(&mut |_, w| total += w);
        assert!((total - 1.0).abs() < 1e-12);
    }

    #[test]
    fn systematic_resampling_keeps_proportions() {
        let b = WeightedStates::from_weighted(vec![0, 1], vec![1.0, 3.0]).unwrap();
        let r = b.resample_systematic(100, &mut rng_from_seed(9));
        let ones = r.iter().filter(|x| **x == 1).count();
        assert!((74..=76).contains(&ones), "{ones}");
    }
}
