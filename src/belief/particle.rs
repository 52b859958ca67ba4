//! The weighted particle filter (sequential importance resampling).

use super::{Belief, BeliefError, Recovery, UpdateReport, WeightedStates};
use crate::pomdp::{ObservationModel, Pomdp};
use crate::rng::SimRng;

/// Settings of a [`ParticleFilter`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParticleFilterConfig {
    /// Number of particles kept (and drawn on resampling). Default 1000.
    pub particles: usize,
    /// Resample when the effective sample size falls below this fraction of the particle
    /// count. Default 0.5.
    pub resample_below: f64,
    /// How many times to repropagate resampled particles with fresh randomness when no
    /// particle explains an observation, before ignoring the observation. Default 4.
    pub recovery_attempts: u32,
}

impl Default for ParticleFilterConfig {
    fn default() -> Self {
        ParticleFilterConfig {
            particles: 1000,
            resample_below: 0.5,
            recovery_attempts: 4,
        }
    }
}

impl ParticleFilterConfig {
    fn check(&self) -> Result<(), BeliefError> {
        if self.particles == 0 {
            return Err(BeliefError::BadConfig(
                "particles must be at least 1".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.resample_below) {
            return Err(BeliefError::BadConfig(format!(
                "resample_below is {}, not in [0, 1]",
                self.resample_below
            )));
        }
        Ok(())
    }
}

/// A weighted particle filter over the states of a model with an observation likelihood.
///
/// Each update propagates every particle through the generative model, multiplies its
/// weight by `O(o | s, a, s')`, normalises, and resamples systematically when the effective
/// sample size drops below the configured fraction. If every weight becomes zero, the
/// filter recovers (see [`Recovery`]) and never holds an empty or NaN belief.
#[derive(Clone, Debug)]
pub struct ParticleFilter<S> {
    belief: WeightedStates<S>,
    config: ParticleFilterConfig,
}

impl<S: Clone> ParticleFilter<S> {
    /// A filter holding `config.particles` draws from the model's initial belief.
    pub fn from_initial<M>(
        model: &M,
        config: ParticleFilterConfig,
        rng: &mut SimRng,
    ) -> Result<Self, BeliefError>
    where
        M: ObservationModel<State = S>,
    {
        config.check()?;
        let states = (0..config.particles)
            .map(|_| model.sample_initial_state(rng))
            .collect();
        Ok(ParticleFilter {
            belief: WeightedStates::uniform(states)?,
            config,
        })
    }

    /// A filter starting from an explicit weighted set.
    pub fn from_weighted(
        belief: WeightedStates<S>,
        config: ParticleFilterConfig,
    ) -> Result<Self, BeliefError> {
        config.check()?;
        Ok(ParticleFilter { belief, config })
    }

    /// The current weighted particles.
    pub fn particles(&self) -> &WeightedStates<S> {
        &self.belief
    }

    /// Applies `f` to every particle: for parts of the state that are measured exactly
    /// (the ego's own odometry), setting them beats weighting for them.
    pub fn condition(&mut self, mut f: impl FnMut(&mut S)) {
        let weights = self.belief.weights().to_vec();
        let mut states = self.belief.states().to_vec();
        states.iter_mut().for_each(&mut f);
        self.belief = WeightedStates::from_weighted(states, weights).expect("weights unchanged");
    }

    /// Moves every particle one step under `action` with nothing observed (a model step no
    /// frame reported); the weights stay.
    pub fn predict<M: Pomdp<State = S>>(&mut self, model: &M, action: M::Action, rng: &mut SimRng) {
        let states = self
            .belief
            .states()
            .iter()
            .map(|s| model.step(s, action, rng).next)
            .collect();
        let weights = self.belief.weights().to_vec();
        self.belief = WeightedStates::from_weighted(states, weights).expect("weights unchanged");
    }

    /// Bayes update after taking `action` and receiving `observation`.
    pub fn update<M>(
        &mut self,
        model: &M,
        action: M::Action,
        observation: &M::Observation,
        rng: &mut SimRng,
    ) -> UpdateReport
    where
        M: ObservationModel<State = S>,
    {
        let (next, mut weights) =
            self.propagate(model, action, observation, self.belief.states(), rng);
        let mut evidence: f64 = weights.iter().sum();
        if evidence.is_infinite() {
            // Huge densities: rescale so the sum is finite (the posterior is unchanged).
            let max = weights.iter().copied().fold(0.0, f64::max);
            weights.iter_mut().for_each(|w| *w /= max);
            evidence = f64::MAX;
        }
        let mut report = UpdateReport {
            evidence,
            ..UpdateReport::default()
        };
        if evidence > 0.0 {
            self.belief = WeightedStates::from_weighted(next, weights)
                .expect("finite non-negative weights with positive sum");
        } else {
            report.evidence = 0.0;
            report.recovery = Some(self.recover(model, action, observation, next, rng));
        }
        let ess = self.belief.effective_sample_size();
        if ess < self.config.resample_below * self.config.particles as f64
            || self.belief.len() != self.config.particles
        {
            let states = self.belief.resample_systematic(self.config.particles, rng);
            self.belief = WeightedStates::uniform(states).expect("resampling keeps particles");
            report.resampled = true;
        }
        report.effective_sample_size = self.belief.effective_sample_size();
        report
    }

    /// Propagates `from` (with the current weights when `from` is the current set, uniform
    /// otherwise) and returns the next states with their unnormalised weights.
    fn propagate<M>(
        &self,
        model: &M,
        action: M::Action,
        observation: &M::Observation,
        from: &[S],
        rng: &mut SimRng,
    ) -> (Vec<S>, Vec<f64>)
    where
        M: ObservationModel<State = S>,
    {
        let prior: &[f64] = if std::ptr::eq(from, self.belief.states()) {
            self.belief.weights()
        } else {
            &[]
        };
        let mut next = Vec::with_capacity(from.len());
        let mut weights = Vec::with_capacity(from.len());
        model.step_weighted(
            from,
            action,
            observation,
            rng,
            &mut |i, state, likelihood| {
                // A likelihood that is NaN, infinite or negative is a model fault; the particle
                // is treated as inconsistent rather than poisoning the belief.
                let likelihood = if likelihood.is_finite() && likelihood > 0.0 {
                    likelihood
                } else {
                    0.0
                };
                let w = prior.get(i).copied().unwrap_or(1.0);
                next.push(state);
                weights.push(w * likelihood);
            },
        );
        (next, weights)
    }

    /// The recovery path: repropagate resampled particles with fresh randomness, and if
    /// nothing ever explains the observation, keep the prediction and ignore it.
    fn recover<M>(
        &mut self,
        model: &M,
        action: M::Action,
        observation: &M::Observation,
        predicted: Vec<S>,
        rng: &mut SimRng,
    ) -> Recovery
    where
        M: ObservationModel<State = S>,
    {
        for attempt in 1..=self.config.recovery_attempts {
            let from = self.belief.resample_systematic(self.config.particles, rng);
            let (next, weights) = self.propagate(model, action, observation, &from, rng);
            if let Ok(b) = WeightedStates::from_weighted(next, weights) {
                self.belief = b;
                return Recovery::Repropagated(attempt);
            }
        }
        let weights = self.belief.weights().to_vec();
        self.belief = WeightedStates::from_weighted(predicted, weights)
            .expect("the prior weights were already a valid belief");
        Recovery::ObservationIgnored
    }
}

impl<S: Clone> Belief<S> for ParticleFilter<S> {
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
    use crate::pomdp::Step;
    use crate::pomdp::tiger::{Tiger, TigerAction, TigerObservation, TigerState};
    use crate::rng::rng_from_seed;
    use rand::Rng;

    fn prob_left(b: &ParticleFilter<TigerState>) -> f64 {
        let mut p = 0.0;
        b.for_each_weighted(&mut |s, w| {
            if *s == TigerState::Left {
                p += w
            }
        });
        p
    }

    #[test]
    fn tiger_posterior_matches_bayes() {
        let tiger = Tiger::default();
        let mut rng = rng_from_seed(5);
        let cfg = ParticleFilterConfig {
            particles: 20_000,
            ..Default::default()
        };
        let mut pf = ParticleFilter::from_initial(&tiger, cfg, &mut rng).unwrap();
        pf.update(
            &tiger,
            TigerAction::Listen,
            &TigerObservation::HearLeft,
            &mut rng,
        );
        assert!((prob_left(&pf) - 0.85).abs() < 0.02, "{}", prob_left(&pf));
        pf.update(
            &tiger,
            TigerAction::Listen,
            &TigerObservation::HearLeft,
            &mut rng,
        );
        let exact = 0.85f64.powi(2) / (0.85f64.powi(2) + 0.15f64.powi(2));
        assert!((prob_left(&pf) - exact).abs() < 0.02);
    }

    #[test]
    fn rejects_bad_config() {
        let tiger = Tiger::default();
        let mut rng = rng_from_seed(5);
        let zero = ParticleFilterConfig {
            particles: 0,
            ..Default::default()
        };
        assert!(ParticleFilter::from_initial(&tiger, zero, &mut rng).is_err());
        let bad = ParticleFilterConfig {
            resample_below: 1.5,
            ..Default::default()
        };
        assert!(ParticleFilter::from_initial(&tiger, bad, &mut rng).is_err());
    }

    /// A model where a particle filter can be surprised: the state is a counter that
    /// moves +1 with probability 0.9 and +5 with probability 0.1, observed exactly.
    struct Jumpy;
    impl Pomdp for Jumpy {
        type State = i32;
        type Action = u8;
        type Observation = i32;
        fn actions(&self) -> &[u8] {
            &[0]
        }
        fn sample_initial_state<R: Rng + ?Sized>(&self, _rng: &mut R) -> i32 {
            0
        }
        fn step<R: Rng + ?Sized>(&self, s: &i32, _a: u8, rng: &mut R) -> Step<i32, i32> {
            let next = if rng.next_u32().is_multiple_of(10) {
                s + 5
            } else {
                s + 1
            };
            Step {
                next,
                observation: next,
                reward: 0.0,
            }
        }
        fn is_terminal(&self, _s: &i32) -> bool {
            false
        }
        fn discount(&self) -> f64 {
            0.9
        }
        fn reward_range(&self) -> (f64, f64) {
            (0.0, 0.0)
        }
    }
    impl ObservationModel for Jumpy {
        fn observation_probability(&self, _s: &i32, _a: u8, next: &i32, o: &i32) -> f64 {
            if next == o { 1.0 } else { 0.0 }
        }
    }

    #[test]
    fn rare_observation_is_recovered_by_repropagation() {
        let mut rng = rng_from_seed(2);
        let cfg = ParticleFilterConfig {
            particles: 1,
            recovery_attempts: 200,
            ..Default::default()
        };
        let mut pf = ParticleFilter::from_initial(&Jumpy, cfg, &mut rng).unwrap();
        // With one particle the jump is usually missed on the first propagation.
        let mut saw_repropagation = false;
        for _ in 0..20 {
            let mut pf2 = pf.clone();
            let r = pf2.update(&Jumpy, 0, &5, &mut rng);
            assert!(matches!(r.recovery, None | Some(Recovery::Repropagated(_))));
            saw_repropagation |= matches!(r.recovery, Some(Recovery::Repropagated(_)));
            assert_eq!(pf2.particles().states(), &[5]);
        }
        assert!(saw_repropagation);
        pf.update(&Jumpy, 0, &1, &mut rng);
        assert_eq!(pf.particles().states(), &[1]);
    }

    #[test]
    fn impossible_observation_keeps_the_prediction() {
        let mut rng = rng_from_seed(2);
        let mut pf =
            ParticleFilter::from_initial(&Jumpy, ParticleFilterConfig::default(), &mut rng)
                .unwrap();
        let r = pf.update(&Jumpy, 0, &-7, &mut rng);
        assert_eq!(r.recovery, Some(Recovery::ObservationIgnored));
        assert_eq!(r.evidence, 0.0);
        assert_eq!(pf.support_size(), 1000);
        let mut total = 0.0;
        pf.for_each_weighted(&mut |s, w| {
            assert!(*s == 1 || *s == 5);
            assert!(w.is_finite());
            total += w;
        });
        assert!((total - 1.0).abs() < 1e-9);
    }
}
