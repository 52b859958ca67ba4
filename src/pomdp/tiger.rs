//! The Tiger problem (Kaelbling, Littman & Cassandra 1998), the classic first check of a
//! POMDP solver.
//!
//! A tiger is behind the left or the right door. Listening costs 1 and reports the tiger's
//! side correctly with probability 0.85; opening the tiger's door costs 100, the other door
//! pays 10. Opening either door resets the problem: the tiger is placed again uniformly and
//! the observation after an opening carries no information. γ = 0.95.
//!
//! Reference values (infinite horizon, b0 = ½): the optimal policy is worth about 19.37.

use super::{EnumerablePomdp, ObservationModel, Pomdp, Step};
use crate::pomdp::{ActionPreference, RolloutPolicy};
use crate::rng::SimRng;
use rand::{Rng, RngExt};

/// Where the tiger is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TigerState {
    /// Behind the left door.
    Left,
    /// Behind the right door.
    Right,
}

/// What the agent may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TigerAction {
    /// Listen for the tiger (cost 1).
    Listen,
    /// Open the left door.
    OpenLeft,
    /// Open the right door.
    OpenRight,
}

/// What the agent hears.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TigerObservation {
    /// A growl from the left.
    HearLeft,
    /// A growl from the right.
    HearRight,
}

/// The Tiger POMDP with its standard parameters (see the module documentation).
#[derive(Clone, Debug)]
pub struct Tiger {
    /// Probability that listening reports the tiger's true side.
    pub listen_accuracy: f64,
    /// Reward of listening.
    pub listen_reward: f64,
    /// Reward of opening the door without the tiger.
    pub treasure_reward: f64,
    /// Reward of opening the tiger's door.
    pub tiger_reward: f64,
    /// Discount factor.
    pub discount: f64,
}

impl Default for Tiger {
    fn default() -> Self {
        Tiger {
            listen_accuracy: 0.85,
            listen_reward: -1.0,
            treasure_reward: 10.0,
            tiger_reward: -100.0,
            discount: 0.95,
        }
    }
}

const ACTIONS: [TigerAction; 3] = [
    TigerAction::Listen,
    TigerAction::OpenLeft,
    TigerAction::OpenRight,
];

impl Tiger {
    fn reward_of(&self, state: TigerState, action: TigerAction) -> f64 {
        match (action, state) {
            (TigerAction::Listen, _) => self.listen_reward,
            (TigerAction::OpenLeft, TigerState::Left)
            | (TigerAction::OpenRight, TigerState::Right) => self.tiger_reward,
            _ => self.treasure_reward,
        }
    }

    fn hear(side: TigerState) -> TigerObservation {
        match side {
            TigerState::Left => TigerObservation::HearLeft,
            TigerState::Right => TigerObservation::HearRight,
        }
    }
}

fn other(side: TigerState) -> TigerState {
    match side {
        TigerState::Left => TigerState::Right,
        TigerState::Right => TigerState::Left,
    }
}

impl Pomdp for Tiger {
    type State = TigerState;
    type Action = TigerAction;
    type Observation = TigerObservation;

    fn actions(&self) -> &[TigerAction] {
        &ACTIONS
    }

    fn sample_initial_state<R: Rng + ?Sized>(&self, rng: &mut R) -> TigerState {
        if rng.random_bool(0.5) {
            TigerState::Left
        } else {
            TigerState::Right
        }
    }

    fn step<R: Rng + ?Sized>(
        &self,
        state: &TigerState,
        action: TigerAction,
        rng: &mut R,
    ) -> Step<TigerState, TigerObservation> {
        let reward = self.reward_of(*state, action);
        match action {
            TigerAction::Listen => {
                let heard = if rng.random::<f64>() < self.listen_accuracy {
                    *state
                } else {
                    other(*state)
                };
                Step {
                    next: *state,
                    observation: Self::hear(heard),
                    reward,
                }
            }
            TigerAction::OpenLeft | TigerAction::OpenRight => {
                let next = self.sample_initial_state(rng);
                let observation = if rng.random_bool(0.5) {
                    TigerObservation::HearLeft
                } else {
                    TigerObservation::HearRight
                };
                Step {
                    next,
                    observation,
                    reward,
                }
            }
        }
    }

    fn is_terminal(&self, _state: &TigerState) -> bool {
        false
    }

    fn discount(&self) -> f64 {
        self.discount
    }

    fn reward_range(&self) -> (f64, f64) {
        (self.tiger_reward, self.treasure_reward)
    }
}

impl ObservationModel for Tiger {
    fn observation_probability(
        &self,
        _state: &TigerState,
        action: TigerAction,
        next: &TigerState,
        observation: &TigerObservation,
    ) -> f64 {
        match action {
            TigerAction::Listen => {
                if *observation == Self::hear(*next) {
                    self.listen_accuracy
                } else {
                    1.0 - self.listen_accuracy
                }
            }
            _ => 0.5,
        }
    }
}

impl EnumerablePomdp for Tiger {
    fn num_states(&self) -> usize {
        2
    }

    fn state_index(&self, state: &TigerState) -> usize {
        match state {
            TigerState::Left => 0,
            TigerState::Right => 1,
        }
    }

    fn state(&self, index: usize) -> TigerState {
        if index == 0 {
            TigerState::Left
        } else {
            TigerState::Right
        }
    }

    fn transitions(&self, state: usize, action: TigerAction, out: &mut Vec<(usize, f64)>) {
        match action {
            TigerAction::Listen => out.push((state, 1.0)),
            _ => out.extend([(0, 0.5), (1, 0.5)]),
        }
    }

    fn reward(&self, state: usize, action: TigerAction) -> f64 {
        self.reward_of(self.state(state), action)
    }

    fn initial_distribution(&self) -> Vec<(usize, f64)> {
        vec![(0, 0.5), (1, 0.5)]
    }
}

/// A history-based rollout policy for Tiger: listen until one side has been heard twice
/// more often than the other since the last opening, then open the other door.
///
/// Uniformly random rollouts value the future after an opening far below its true worth
/// (random openings cost 45 a step on average), which makes a tree search postpone every
/// opening; this policy's value is close to the optimum's, so the search compares actions
/// on an honest continuation.
#[derive(Clone, Copy, Debug, Default)]
pub struct TigerCountingRollout;

impl RolloutPolicy<Tiger> for TigerCountingRollout {
    /// Growls heard on the left minus growls heard on the right since the last opening.
    type Knowledge = i32;

    fn initial_knowledge(&self, _model: &Tiger) -> i32 {
        0
    }

    fn update_knowledge(&self, _m: &Tiger, k: &mut i32, a: TigerAction, o: &TigerObservation) {
        match (a, o) {
            (TigerAction::Listen, TigerObservation::HearLeft) => *k += 1,
            (TigerAction::Listen, TigerObservation::HearRight) => *k -= 1,
            _ => *k = 0,
        }
    }

    fn rollout_action(
        &self,
        _model: &Tiger,
        _state: &TigerState,
        k: &i32,
        _prefs: &mut [ActionPreference],
        _rng: &mut SimRng,
    ) -> usize {
        match *k {
            k if k >= 2 => 2,
            k if k <= -2 => 1,
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pomdp::checks::generative_matches_explicit;

    #[test]
    fn explicit_and_generative_forms_agree() {
        generative_matches_explicit(&Tiger::default(), &[0, 1], 20_000, 0.02);
    }

    #[test]
    fn counting_rollout_opens_after_two_net_growls() {
        let t = Tiger::default();
        let p = TigerCountingRollout;
        let mut k = p.initial_knowledge(&t);
        let mut rng = crate::rng::rng_from_seed(0);
        let mut prefs = [ActionPreference::Legal; 3];
        let act = |k: &i32, rng: &mut SimRng, prefs: &mut [ActionPreference]| {
            p.rollout_action(&t, &TigerState::Left, k, prefs, rng)
        };
        p.update_knowledge(&t, &mut k, TigerAction::Listen, &TigerObservation::HearLeft);
        assert_eq!(act(&k, &mut rng, &mut prefs), 0);
        p.update_knowledge(&t, &mut k, TigerAction::Listen, &TigerObservation::HearLeft);
        assert_eq!(
            t.actions()[act(&k, &mut rng, &mut prefs)],
            TigerAction::OpenRight
        );
        p.update_knowledge(
            &t,
            &mut k,
            TigerAction::OpenRight,
            &TigerObservation::HearLeft,
        );
        assert_eq!(k, 0);
    }

    #[test]
    fn rewards_follow_the_doors() {
        let t = Tiger::default();
        assert_eq!(t.reward(0, TigerAction::OpenLeft), -100.0);
        assert_eq!(t.reward(0, TigerAction::OpenRight), 10.0);
        assert_eq!(t.reward(1, TigerAction::Listen), -1.0);
    }
}
