//! Determinised scenarios: a start state and a random stream per scenario.
//!
//! Scenario `i` at depth `d` always gets the same generator, whatever path led there, so two
//! policies are compared on the same random numbers (common random numbers), as the
//! per-scenario random streams of the C++ DESPOT and ARDESPOT.jl's `MemorizingSource` do.

use crate::rng::{SimRng, derive_seed, rng_from_seed};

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
    pub fn rng(&self, scenario: u32, depth: usize) -> SimRng {
        rng_from_seed(derive_seed(self.seeds[scenario as usize], depth as u64))
    }

    /// Number of scenarios.
    pub fn len(&self) -> usize {
        self.seeds.len()
    }

    /// Whether there are no scenarios.
    pub fn is_empty(&self) -> bool {
        self.seeds.is_empty()
    }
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
