//! The stress suite (`rowguard suite --suite stress`, 1000 scenarios by default): the
//! varied suite's junctions, rule sets, frame rates and vehicles, with other road users who
//! are not the planners' model. Every other driver draws a [`DriverProfile`] (headway,
//! reaction time, critical gap; late brakers, creepers, impatient drivers); a further
//! 8 % of vehicles run their stop at 5–14 m/s; of the pedestrians, 30 % start late (when
//! the ego is about to arrive) and 30 % run (2.5–3.5 m/s). The planners keep their own
//! model; the suite measures the mismatch. The drawing is its own random stream on top of
//! the varied scenario of the same seed and index.

use super::drivers::DriverProfile;
use super::scenario::{GeneratorConfig, Scenario, SuiteSeed, suite_of};
use super::varied::generate_varied;
use crate::rng::child_rng;
use rand::RngExt;

/// Scenario `index` of the stress suite seeded with `seed`.
pub fn generate_stress(
    config: &GeneratorConfig,
    seed: u64,
    index: usize,
    adversarial: bool,
) -> Scenario {
    let mut s = generate_varied(config, seed, index, adversarial);
    let mut rng = child_rng(s.seed, 9);
    for o in &mut s.others {
        o.profile = DriverProfile::draw(&mut rng);
        if rng.random_bool(0.08) {
            o.stop_runner = true;
            o.cruise = rng.random_range(5.0..14.0);
        }
    }
    for p in &mut s.pedestrians {
        let u: f64 = rng.random();
        if u < 0.3 {
            // Late: stepping out as the ego nears its line.
            p.start = p.start.max(s.ego_arrival - rng.random_range(0.0..1.5));
        } else if u < 0.6 {
            p.speed = rng.random_range(2.5..3.5);
        }
    }
    s
}

/// A stress suite of `count` scenarios from `seed`, the adversarial third first.
pub fn stress_suite(config: &GeneratorConfig, seed: SuiteSeed, count: usize) -> Vec<Scenario> {
    suite_of(generate_stress, config, seed, count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::drivers::Behaviour;

    #[test]
    fn stress_scenarios_draw_drivers_who_are_not_the_model() {
        let list = stress_suite(&GeneratorConfig::default(), SuiteSeed::Number(5), 300);
        let others: Vec<_> = list.iter().flat_map(|s| s.others.iter()).collect();
        let share = |f: &dyn Fn(&Behaviour) -> bool| {
            others.iter().filter(|o| f(&o.profile.behaviour)).count() as f64 / others.len() as f64
        };
        let late = share(&|b| matches!(b, Behaviour::LateBraker { .. }));
        let creep = share(&|b| matches!(b, Behaviour::Creeper { .. }));
        let impatient = share(&|b| matches!(b, Behaviour::Impatient { .. }));
        assert!((late - 0.15).abs() < 0.04, "late brakers {late}");
        assert!((creep - 0.10).abs() < 0.04, "creepers {creep}");
        assert!((impatient - 0.15).abs() < 0.04, "impatient {impatient}");
        assert!(
            others
                .iter()
                .all(|o| (3.0..7.0).contains(&o.profile.critical_gap_s))
        );
        let runners: Vec<f64> = others
            .iter()
            .filter(|o| o.stop_runner)
            .map(|o| o.cruise)
            .collect();
        assert!(runners.iter().any(|&v| v > 11.0) && runners.iter().any(|&v| v < 7.0));
        assert!(list.iter().all(|s| s.junction.is_some()));
        // The same seed draws the same suite.
        assert_eq!(
            list,
            stress_suite(&GeneratorConfig::default(), SuiteSeed::Number(5), 300)
        );
    }
}
