//! Determinised scenarios: a start state and a random stream per scenario.
//!
//! Scenario `i` at depth `d` always gets the same generator, whatever path led there, so two
//! policies are compared on the same random numbers (common random numbers), as the
//! per-scenario random streams of the C++ DESPOT and ARDESPOT.jl's `MemorizingSource` do.

use crate::pomdp::Pomdp;
use crate::rng::{StreamRng, derive_seed};
use rand::SeedableRng;
use std::ops::Range;

/// The random streams of one search: one seed per scenario, one generator per depth.
#[derive(Clone, Debug)]
pub struct ScenarioStreams {
    seeds: Vec<u64>,
}

impl ScenarioStreams {
    /// Streams for `count` scenarios derived from `base`.
    pub fn new(base: u64, count: usize) -> Self {
        ScenarioStreams {
            seeds: (0..count as u64).map(|i| derive_seed(base, i)).collect(),
        }
    }

    /// The generator of `scenario` at `depth`.
    pub fn rng(&self, scenario: u32, depth: usize) -> StreamRng {
        StreamRng::seed_from_u64(derive_seed(self.seeds[scenario as usize], depth as u64))
    }
}

/// Steps every scenario in `live` under `action` with its own stream at `depth`, in place,
/// then reorders `live` so that the scenarios still running come first, grouped by the
/// observation they produced. Returns the sum of the rewards and the range of each group.
pub(crate) fn step_and_group<M: Pomdp>(
    model: &M,
    streams: &ScenarioStreams,
    action: M::Action,
    live: &mut [(u32, M::State)],
    depth: usize,
) -> (f64, Vec<Range<usize>>) {
    let mut observations = Vec::with_capacity(live.len());
    let mut rewards = 0.0;
    for (id, s) in live.iter_mut() {
        let step = model.step(s, action, &mut streams.rng(*id, depth));
        rewards += step.reward;
        *s = step.next;
        observations.push(step.observation);
    }
    let mut end = live.len();
    let mut i = 0;
    while i < end {
        if model.is_terminal(&live[i].1) {
            end -= 1;
            live.swap(i, end);
            observations.swap(i, end);
        } else {
            i += 1;
        }
    }
    let mut groups = Vec::new();
    let mut start = 0;
    while start < end {
        let mut split = start + 1;
        for j in start + 1..end {
            if observations[j] == observations[start] {
                live.swap(j, split);
                observations.swap(j, split);
                split += 1;
            }
        }
        groups.push(start..split);
        start = split;
    }
    (rewards, groups)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_repeat_per_scenario_and_depth() {
        let s = ScenarioStreams::new(9, 4);
        assert_eq!(s.rng(2, 3).next_u64(), s.rng(2, 3).next_u64());
        assert_ne!(s.rng(2, 3).next_u64(), s.rng(2, 4).next_u64());
        assert_ne!(s.rng(1, 3).next_u64(), s.rng(2, 3).next_u64());
        assert_ne!(
            ScenarioStreams::new(10, 4).rng(2, 3).next_u64(),
            s.rng(2, 3).next_u64()
        );
    }
}
