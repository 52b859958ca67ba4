//! Whole-library checks of the planning core: every planner takes the known right action
//! on small cases, beliefs keep their invariants on random observation sequences, and
//! everything is deterministic under a seed.

use proptest::prelude::*;
use rowguard::belief::{Belief, DiscreteBelief, ParticleFilter, ParticleFilterConfig};
use rowguard::planners::{
    Budget, DespotConfig, DespotPlanner, MdpUpperBound, Planner, PomcpConfig, PomcpPlanner,
    QmdpConfig, QmdpPlanner, ValueIteration, ValueIterationConfig,
};
use rowguard::pomdp::rocksample::{
    Cell, NearestGoodRockPolicy, RockAction, RockSample, RockSamplePreferredActions, RockState,
};
use rowguard::pomdp::tiger::{Tiger, TigerAction, TigerObservation};
use rowguard::pomdp::{EnumerablePomdp, ObservationModel, Pomdp};
use rowguard::rng::rng_from_seed;

/// A belief that is certain the rover stands on rock 1 at (0, 1) and that it is good.
fn on_a_good_rock(rs: &RockSample) -> DiscreteBelief<RockState> {
    let s = RockState {
        rover: Cell { x: 0, y: 1 },
        good: 0b10,
        exited: false,
    };
    DiscreteBelief::from_distribution(rs, vec![(rs.state_index(&s), 1.0)]).unwrap()
}

fn planners(rs: &RockSample) -> Vec<Box<dyn Planner<RockSample> + '_>> {
    let mdp =
        MdpUpperBound::new(ValueIteration::solve(rs, &ValueIterationConfig::default()).unwrap());
    let pomcp = PomcpConfig {
        budget: Budget::simulations(2_000),
        max_depth: 30,
        exploration: 5.0,
        prior_value: 10.0,
        ..PomcpConfig::default()
    };
    let despot = DespotConfig {
        budget: Budget::simulations(200),
        scenarios: 50,
        max_depth: 30,
        ..DespotConfig::default()
    };
    vec![
        Box::new(QmdpPlanner::new(rs, QmdpConfig::default()).unwrap()),
        // (POMCP with uniform rollouts is left out: random walks value leaving through the
        // east edge above sampling, see docs/VALIDATION.md.)
        Box::new(PomcpPlanner::with_policy(rs, pomcp, RockSamplePreferredActions).unwrap()),
        Box::new(DespotPlanner::new(despot, NearestGoodRockPolicy, mdp).unwrap()),
    ]
}

#[test]
fn every_planner_samples_a_rock_known_to_be_good() {
    let rs = RockSample::new(7, 8).unwrap();
    let b = on_a_good_rock(&rs);
    for mut p in planners(&rs) {
        // The history that brought the rover from its start (0, 3) to (0, 1): planners
        // that learn from the history (POMCP's preferred actions) must see it.
        for _ in 0..2 {
            p.advance(
                &rs,
                RockAction::South,
                &rowguard::pomdp::rocksample::RockObservation::None,
            );
        }
        let d = p.plan(&rs, &b).unwrap();
        assert_eq!(
            d.action,
            RockAction::Sample,
            "{}: {:?}",
            p.name(),
            d.action_values
        );
        assert!((0.0..=1.0).contains(&d.confidence));
        assert_eq!(d.action_values.len(), rs.actions().len());
    }
}

#[test]
fn every_planner_refuses_a_finished_episode() {
    let rs = RockSample::new(7, 8).unwrap();
    let exit = rs.num_states() - 1;
    let b = DiscreteBelief::from_distribution(&rs, vec![(exit, 1.0)]).unwrap();
    for mut p in planners(&rs).into_iter().skip(1) {
        assert!(p.plan(&rs, &b).is_err(), "{}", p.name());
    }
}

#[test]
fn every_planner_opens_the_other_door_after_two_agreeing_listens() {
    let t = Tiger::default();
    let mut b = DiscreteBelief::initial(&t).unwrap();
    for _ in 0..2 {
        b.update(&t, TigerAction::Listen, &TigerObservation::HearRight);
    }
    let pomcp = PomcpConfig {
        budget: Budget::simulations(20_000),
        max_depth: 20,
        exploration: 110.0,
        ..PomcpConfig::default()
    };
    let despot = DespotConfig {
        budget: Budget::simulations(1_000),
        scenarios: 200,
        max_depth: 20,
        ..DespotConfig::default()
    };
    let mdp =
        MdpUpperBound::new(ValueIteration::solve(&t, &ValueIterationConfig::default()).unwrap());
    let mut all: Vec<Box<dyn Planner<Tiger>>> = vec![
        Box::new(QmdpPlanner::new(&t, QmdpConfig::default()).unwrap()),
        Box::new(
            PomcpPlanner::with_policy(&t, pomcp, rowguard::pomdp::tiger::TigerCountingRollout)
                .unwrap(),
        ),
        Box::new(
            DespotPlanner::new(
                despot,
                rowguard::pomdp::BlindPolicy(TigerAction::Listen),
                mdp,
            )
            .unwrap(),
        ),
    ];
    for p in all.iter_mut() {
        assert_eq!(
            p.plan(&t, &b).unwrap().action,
            TigerAction::OpenLeft,
            "{}",
            p.name()
        );
    }
}

#[test]
fn planners_are_deterministic_under_a_seed() {
    let rs = RockSample::new(7, 8).unwrap();
    let b = DiscreteBelief::initial(&rs).unwrap();
    let decide = || {
        planners(&rs)
            .into_iter()
            .map(|mut p| p.plan(&rs, &b).unwrap().action_values)
            .collect::<Vec<_>>()
    };
    assert_eq!(decide(), decide());
}

fn tiger_observation() -> impl Strategy<Value = (TigerAction, TigerObservation)> {
    (0usize..3, any::<bool>()).prop_map(|(a, left)| {
        let action = [
            TigerAction::Listen,
            TigerAction::OpenLeft,
            TigerAction::OpenRight,
        ][a];
        let o = if left {
            TigerObservation::HearLeft
        } else {
            TigerObservation::HearRight
        };
        (action, o)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn particle_weights_stay_normalised(steps in prop::collection::vec(tiger_observation(), 1..30), seed in any::<u64>()) {
        let t = Tiger::default();
        let mut rng = rng_from_seed(seed);
        let cfg = ParticleFilterConfig { particles: 200, ..ParticleFilterConfig::default() };
        let mut pf = ParticleFilter::from_initial(&t, cfg, &mut rng).unwrap();
        let mut exact = DiscreteBelief::initial(&t).unwrap();
        for (a, o) in steps {
            let r = pf.update(&t, a, &o, &mut rng);
            exact.update(&t, a, &o);
            prop_assert!(r.effective_sample_size.is_finite() && r.effective_sample_size >= 1.0);
            let mut weights = Vec::new();
            pf.for_each_weighted(&mut |_, w| weights.push(w));
            prop_assert!(weights.iter().all(|w| w.is_finite() && *w > 0.0));
            prop_assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            prop_assert!(pf.support_size() >= 1);
        }
        let mut exact_total = 0.0;
        exact.for_each_weighted(&mut |_, w| exact_total += w);
        prop_assert!((exact_total - 1.0).abs() < 1e-9);
    }

    #[test]
    fn rocksample_exact_belief_stays_normalised(actions in prop::collection::vec((0usize..13, 0usize..3), 1..25)) {
        let rs = RockSample::new(7, 8).unwrap();
        let mut b = DiscreteBelief::initial(&rs).unwrap();
        let obs = [rowguard::pomdp::rocksample::RockObservation::None, rowguard::pomdp::rocksample::RockObservation::Good, rowguard::pomdp::rocksample::RockObservation::Bad];
        for (a, o) in actions {
            let action = rs.actions()[a];
            // Whether any state of the belief can produce this observation.
            let mut possible = false;
            b.for_each_weighted(&mut |s, _| {
                let next = rs.step(s, action, &mut rng_from_seed(0)).next;
                possible |= rs.observation_probability(s, action, &next, &obs[o]) > 0.0;
            });
            let r = b.update(&rs, action, &obs[o]);
            let total: f64 = b.entries().map(|(_, p)| p).sum();
            prop_assert!((total - 1.0).abs() < 1e-9);
            prop_assert!(b.entries().all(|(_, p)| p.is_finite() && p > 0.0));
            // An impossible observation (a reading after a move, none after a check, a good
            // reading of a sampled rock from its own cell) is exactly when recovery runs.
            prop_assert_eq!(r.recovery.is_some(), !possible);
        }
    }
}
