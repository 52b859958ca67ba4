//! The model interface: everything a planner or a belief filter may ask of a problem.
//!
//! A problem is the POMDP tuple `<S, A, T, R, Ω, O, γ, b0>` offered in up to three layers,
//! following POMDPs.jl and the C++ DESPOT `DSPOMDP`:
//!
//! * [`Pomdp`], the generative interface every planner needs: sample an initial state, and
//!   from a state, an action and a random stream sample the next state, the observation and
//!   the reward; a terminal test and the discount.
//! * [`ObservationModel`], the observation likelihood `O(o | s, a, s')`, which a weighted
//!   particle filter needs to weight its particles.
//! * [`EnumerablePomdp`], the explicit form (states by index, transition distributions,
//!   expected rewards, the initial distribution) that QMDP's value iteration and the exact
//!   Bayes filter need.
//!
//! What a problem may offer a solver beyond these (rollout policies, bounds, a
//! decomposition, its ground truth) are the knowledge traits ([`RolloutPolicy`],
//! [`DefaultPolicy`], [`UpperBound`], [`Decomposition`], [`GroundTruth`]), which the problem
//! implements and the solver is handed as values.
//!
//! A new problem is one file in this folder; it never touches a solver. Reference problems
//! with published values live here too: [`tiger`] and [`rocksample`].

mod knowledge;
pub mod right_of_way;
pub mod rocksample;
pub mod tiger;

pub use knowledge::{
    ActionPreference, BlindPolicy, Decomposition, DefaultPolicy, GroundTruth, RolloutPolicy,
    TrivialUpperBound, UniformRollout, UpperBound, pick_uniform,
};

use rand::Rng;
use std::fmt::Debug;
use std::hash::Hash;

/// One sampled transition: the next state, what the agent observes, and the reward.
#[derive(Clone, Debug, PartialEq)]
pub struct Step<S, O> {
    /// The state after the action.
    pub next: S,
    /// The observation the agent receives on arriving in `next`.
    pub observation: O,
    /// The immediate reward of the transition.
    pub reward: f64,
}

/// The generative model: the only view of a problem that POMCP and DESPOT have.
///
/// All randomness comes from the `rng` argument, so a solver that replays the same stream
/// (as DESPOT does with its scenarios) gets the same transition.
pub trait Pomdp {
    /// A full (hidden) state of the world.
    /// Comparable: a report over a belief works out what it needs once per run of equal
    /// particles.
    type State: Clone + PartialEq + Debug;
    /// An action; the solver refers to actions by their position in [`Pomdp::actions`].
    type Action: Copy + Eq + Hash + Debug;
    /// An observation; solvers branch on equal observations, so it must be discrete.
    type Observation: Clone + Eq + Hash + Debug;

    /// Every action, in a fixed order. Never empty.
    fn actions(&self) -> &[Self::Action];

    /// The position of `action` in [`Pomdp::actions`].
    fn action_index(&self, action: Self::Action) -> Option<usize> {
        self.actions().iter().position(|a| *a == action)
    }

    /// Draws a state from the initial belief `b0`.
    fn sample_initial_state<R: Rng + ?Sized>(&self, rng: &mut R) -> Self::State;

    /// Samples `(s', o, r)` from `T(· | s, a)`, `O(· | s, a, s')` and `R(s, a, s')`.
    fn step<R: Rng + ?Sized>(
        &self,
        state: &Self::State,
        action: Self::Action,
        rng: &mut R,
    ) -> Step<Self::State, Self::Observation>;

    /// Whether `state` ends the episode (no further reward is possible).
    fn is_terminal(&self, state: &Self::State) -> bool;

    /// The discount factor γ in `[0, 1)`.
    fn discount(&self) -> f64;

    /// The smallest and largest immediate reward the model can give; solvers use it to
    /// scale exploration and to build trivial bounds.
    fn reward_range(&self) -> (f64, f64);

    /// The model's [`GroundTruth`] (the right action in a known state, the intents of its
    /// road users), if it has one; planners report confidence and intent marginals from
    /// it. The default: none.
    fn ground_truth(&self) -> Option<&dyn GroundTruth<Self::State, Self::Action>> {
        None
    }
}

/// The observation likelihood, for filters that weight particles instead of rejecting them.
pub trait ObservationModel: Pomdp {
    /// `O(o | s, a, s')`: the probability (or density) of `observation` after `action` took
    /// `state` to `next`. Must be finite and non-negative.
    fn observation_probability(
        &self,
        state: &Self::State,
        action: Self::Action,
        next: &Self::State,
        observation: &Self::Observation,
    ) -> f64;

    /// Steps each of `states` under `action` and weighs the result by `observation`,
    /// calling `weighed(i, s', O(o | s_i, a, s'))` in order: what a particle filter does to
    /// its particles. It draws from `rng` exactly as one [`Pomdp::step`] per state does, so
    /// a filter's random stream does not depend on how a model computes it; a model
    /// overrides it to share work between equal states (a resampled set holds runs of
    /// copies).
    fn step_weighted<R: Rng + ?Sized>(
        &self,
        states: &[Self::State],
        action: Self::Action,
        observation: &Self::Observation,
        rng: &mut R,
        weighed: &mut dyn FnMut(usize, Self::State, f64),
    ) {
        for (i, s) in states.iter().enumerate() {
            let next = self.step(s, action, rng).next;
            let likelihood = self.observation_probability(s, action, &next, observation);
            weighed(i, next, likelihood);
        }
    }
}

/// The explicit form of a finite POMDP: QMDP's value iteration and the exact Bayes filter
/// work on it.
pub trait EnumerablePomdp: ObservationModel {
    /// The number of states; states are numbered `0..num_states()`.
    fn num_states(&self) -> usize;

    /// The number of `state`.
    fn state_index(&self, state: &Self::State) -> usize;

    /// The state numbered `index` (`index < num_states()`).
    fn state(&self, index: usize) -> Self::State;

    /// Appends `(s', T(s' | s, a))` for every successor with non-zero probability to `out`
    /// (which the caller has cleared). Probabilities sum to one.
    fn transitions(&self, state: usize, action: Self::Action, out: &mut Vec<(usize, f64)>);

    /// The expected immediate reward `R(s, a)`.
    fn reward(&self, state: usize, action: Self::Action) -> f64;

    /// The initial belief `b0` as `(state, probability)` pairs summing to one.
    fn initial_distribution(&self) -> Vec<(usize, f64)>;

    /// [`EnumerablePomdp::transitions`] and [`EnumerablePomdp::reward`] in one call, for
    /// models where both come from the same enumeration of outcomes.
    fn transitions_and_reward(
        &self,
        state: usize,
        action: Self::Action,
        out: &mut Vec<(usize, f64)>,
    ) -> f64 {
        self.transitions(state, action, out);
        self.reward(state, action)
    }
}

#[cfg(test)]
pub(crate) mod checks {
    //! Consistency checks every enumerable model must pass: its generative and explicit
    //! forms describe the same process.
    use super::*;
    use crate::rng::rng_from_seed;
    use std::collections::HashMap;

    /// Checks that the sampled transition frequencies and mean rewards of `step` agree with
    /// `transitions` and `reward` from the states in `states`, within `tol`.
    pub fn generative_matches_explicit<M: EnumerablePomdp>(
        model: &M,
        states: &[usize],
        samples: usize,
        tol: f64,
    ) {
        let mut rng = rng_from_seed(11);
        let mut buf = Vec::new();
        for &si in states {
            let s = model.state(si);
            if model.is_terminal(&s) {
                continue;
            }
            for &a in model.actions() {
                buf.clear();
                model.transitions(si, a, &mut buf);
                let total: f64 = buf.iter().map(|(_, p)| p).sum();
                assert!(
                    (total - 1.0).abs() < 1e-9,
                    "T(.|{si},{a:?}) sums to {total}"
                );
                let mut counts: HashMap<usize, usize> = HashMap::new();
                let mut reward = 0.0;
                for _ in 0..samples {
                    let step = model.step(&s, a, &mut rng);
                    *counts.entry(model.state_index(&step.next)).or_default() += 1;
                    reward += step.reward;
                    let p = model.observation_probability(&s, a, &step.next, &step.observation);
                    assert!(p > 0.0, "sampled observation has zero likelihood");
                }
                for &(sp, p) in &buf {
                    let freq = *counts.get(&sp).unwrap_or(&0) as f64 / samples as f64;
                    assert!(
                        (freq - p).abs() < tol,
                        "T({sp}|{si},{a:?}) = {p}, sampled {freq}"
                    );
                }
                let mean = reward / samples as f64;
                let expected = model.reward(si, a);
                let scale = 1.0 + expected.abs();
                assert!(
                    (mean - expected).abs() < tol * scale * 10.0,
                    "R({si},{a:?}) = {expected}, sampled {mean}"
                );
            }
        }
    }
}

/// A function of a particle set's states, evaluated once per run of equal states: on the
/// decision bench's frames the 500 particles a report walks come in about 98 runs (copies
/// that resampling left side by side). Its users still add weights particle by particle,
/// in order, so their sums are the ones a call per particle gives.
pub(crate) struct PerRun<S, T> {
    last: Option<(S, T)>,
}

impl<S, T> Default for PerRun<S, T> {
    fn default() -> Self {
        PerRun { last: None }
    }
}

impl<S: Clone + PartialEq, T> PerRun<S, T> {
    /// `f(s)`, worked out again only where `s` differs from the state before.
    pub(crate) fn of(&mut self, s: &S, f: impl FnOnce(&S) -> T) -> &T {
        if self.last.as_ref().is_none_or(|(last, _)| last != s) {
            self.last = Some((s.clone(), f(s)));
        }
        &self.last.as_ref().expect("just set").1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_of_equal_states_is_worked_out_once() {
        let mut calls = 0;
        let mut per_run = PerRun::default();
        let seen: Vec<i32> = [1, 1, 1, 2, 2, 1, 3, 3]
            .iter()
            .map(|s| {
                *per_run.of(s, |s| {
                    calls += 1;
                    s * 10
                })
            })
            .collect();
        assert_eq!(seen, [10, 10, 10, 20, 20, 10, 30, 30]);
        // Runs, not distinct states: 1 comes back after 2 and is worked out again.
        assert_eq!(calls, 4);
    }
}
