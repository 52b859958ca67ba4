//! The exact Bayes filter for enumerable models.

use super::{Belief, BeliefError, Recovery, UpdateReport, WeightedStates};
use crate::pomdp::EnumerablePomdp;
use crate::rng::SimRng;
use std::collections::HashMap;

/// An exact belief over an enumerable model's states, kept sparse (only states with
/// non-zero probability are stored) and in ascending state order, so updates are
/// deterministic.
#[derive(Clone, Debug)]
pub struct DiscreteBelief<S> {
    indices: Vec<usize>,
    belief: WeightedStates<S>,
}

impl<S: Clone> DiscreteBelief<S> {
    /// The model's initial belief `b0`.
    pub fn initial<M: EnumerablePomdp<State = S>>(model: &M) -> Result<Self, BeliefError> {
        Self::from_distribution(model, model.initial_distribution())
    }

    /// A belief from `(state index, probability)` pairs (normalised here).
    pub fn from_distribution<M: EnumerablePomdp<State = S>>(
        model: &M,
        mut entries: Vec<(usize, f64)>,
    ) -> Result<Self, BeliefError> {
        entries.sort_by_key(|(i, _)| *i);
        entries.dedup_by(|later, first| {
            if later.0 == first.0 {
                first.1 += later.1;
                true
            } else {
                false
            }
        });
        let states = entries.iter().map(|(i, _)| model.state(*i)).collect();
        let weights = entries.iter().map(|(_, p)| *p).collect();
        Ok(DiscreteBelief {
            indices: entries.iter().map(|(i, _)| *i).collect(),
            belief: WeightedStates::from_weighted(states, weights)?,
        })
    }

    /// Probability of the state numbered `index`.
    pub fn probability(&self, index: usize) -> f64 {
        match self.indices.binary_search(&index) {
            Ok(pos) => self.belief.weights()[pos],
            Err(_) => 0.0,
        }
    }

    /// `(state index, probability)` for every state in the support, ascending.
    pub fn entries(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.indices
            .iter()
            .copied()
            .zip(self.belief.weights().iter().copied())
    }

    /// Exact update `b'(s') ∝ Σ_s b(s) T(s'|s,a) O(o|s,a,s')`.
    ///
    /// If no state explains the observation (zero evidence), the belief becomes the
    /// prediction `Σ_s b(s) T(s'|s,a)` and the report says [`Recovery::ObservationIgnored`].
    pub fn update<M: EnumerablePomdp<State = S>>(
        &mut self,
        model: &M,
        action: M::Action,
        observation: &M::Observation,
    ) -> UpdateReport {
        let mut posterior: HashMap<usize, f64> = HashMap::new();
        let mut predicted: HashMap<usize, f64> = HashMap::new();
        let mut successors = Vec::new();
        let mut next_states: HashMap<usize, S> = HashMap::new();
        for (pos, &si) in self.indices.iter().enumerate() {
            let p = self.belief.weights()[pos];
            if p == 0.0 {
                continue;
            }
            let s = &self.belief.states()[pos];
            successors.clear();
            model.transitions(si, action, &mut successors);
            for &(sj, t) in &successors {
                let next = next_states.entry(sj).or_insert_with(|| model.state(sj));
                let o = model.observation_probability(s, action, next, observation);
                let o = if o.is_finite() && o > 0.0 { o } else { 0.0 };
                *predicted.entry(sj).or_default() += p * t;
                if o > 0.0 {
                    *posterior.entry(sj).or_default() += p * t * o;
                }
            }
        }
        let evidence: f64 = posterior.values().sum();
        let (chosen, recovery) = if evidence > 0.0 && evidence.is_finite() {
            (posterior, None)
        } else {
            (predicted, Some(Recovery::ObservationIgnored))
        };
        let mut entries: Vec<(usize, f64)> = chosen.into_iter().filter(|(_, p)| *p > 0.0).collect();
        entries.sort_by_key(|(i, _)| *i);
        let states = entries
            .iter()
            .map(|(i, _)| {
                next_states
                    .remove(i)
                    .expect("every successor was materialised")
            })
            .collect();
        let weights = entries.iter().map(|(_, p)| *p).collect();
        // The prediction of a valid belief through a valid transition model always has mass.
        self.belief = WeightedStates::from_weighted(states, weights)
            .expect("a prediction of a non-empty belief is non-empty");
        self.indices = entries.into_iter().map(|(i, _)| i).collect();
        UpdateReport {
            evidence: if recovery.is_some() { 0.0 } else { evidence },
            effective_sample_size: self.belief.effective_sample_size(),
            resampled: false,
            recovery,
        }
    }
}

impl<S: Clone> Belief<S> for DiscreteBelief<S> {
    fn sample(&self, rng: &mut SimRng) -> S {
        self.belief.sample(rng)
    }

    fn for_each_weighted(&self, f: &mut dyn FnMut(&S, f64)) {
        self.belief.for_each_weighted(f)
    }

    fn support_size(&self) -> usize {
        self.belief.support_size()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::Pomdp;
    use crate::pomdp::rocksample::{RockAction, RockObservation, RockSample};
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerObservation};

    #[test]
    fn tiger_two_listens() {
        let t = Tiger::default();
        let mut b = DiscreteBelief::initial(&t).unwrap();
        b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
        assert!((b.probability(0) - 0.85).abs() < 1e-12);
        b.update(&t, TigerAction::Listen, &TigerObservation::HearRight);
        assert!((b.probability(0) - 0.5).abs() < 1e-12);
        b.update(&t, TigerAction::OpenLeft, &TigerObservation::HearRight);
        assert!((b.probability(1) - 0.5).abs() < 1e-12, "opening resets");
    }

    #[test]
    fn impossible_observation_falls_back_to_prediction() {
        let rs = RockSample::new(7, 8).unwrap();
        let mut b = DiscreteBelief::initial(&rs).unwrap();
        // After a move the only possible observation is None.
        let r = b.update(&rs, RockAction::North, &RockObservation::Good);
        assert_eq!(r.recovery, Some(Recovery::ObservationIgnored));
        assert_eq!(b.support_size(), 256);
        let total: f64 = b.entries().map(|(_, p)| p).sum();
        assert!((total - 1.0).abs() < 1e-12);
        for (i, _) in b.entries() {
            assert_eq!(rs.state(i).rover.y, 4, "the move was still applied");
        }
    }

    #[test]
    fn a_check_from_the_rock_is_conclusive() {
        let rs = RockSample::new(7, 8).unwrap();
        let mut b = DiscreteBelief::initial(&rs).unwrap();
        // Rock 1 is at (0, 1); the rover starts at (0, 3).
        b.update(&rs, RockAction::South, &RockObservation::None);
        b.update(&rs, RockAction::South, &RockObservation::None);
        b.update(&rs, RockAction::Check(1), &RockObservation::Bad);
        assert_eq!(b.support_size(), 128);
        b.for_each_weighted(&mut |s, _| assert_eq!(s.good & 0b10, 0));
        assert_eq!(rs.actions().len(), 13);
    }
}
