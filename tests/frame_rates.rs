//! Time, not steps: the same scenarios decided at 1, 2, 5 and 10 frames a second. The
//! belief advances by elapsed time, so faster frames must not make the decisions worse:
//! action accuracy (one scored decision per model step at any rate) stays within 2 points
//! of the 1 Hz run or above it, and at most one more of the scenarios ends in a collision.
//! The suite table over 1000 scenarios is in docs/RESULTS.md.

use rowguard::eval::report;
use rowguard::eval::suite::{self, Column, PerceptionPath, SuiteConfig};
use rowguard::pipeline::PlannerKind;
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, SuiteSeed};

#[test]
fn faster_frames_decide_as_well_and_as_safely() {
    let list = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let columns: Vec<Column> = [PlannerKind::Fsm, PlannerKind::Qmdp]
        .into_iter()
        .map(Column::from)
        .collect();
    let metrics = |hz: f64| {
        let mut config = SuiteConfig {
            perception_path: PerceptionPath::Objects,
            ..SuiteConfig::default()
        };
        config.sim.decision_interval = 1.0 / hz;
        let run = suite::run_suite("paper60", list.clone(), &columns, &config, 2, &|| {}).unwrap();
        let decisions = run.records.iter().map(|r| r.steps.len()).sum::<usize>();
        (report::summarise(&run), decisions)
    };
    let (base, base_decisions) = metrics(1.0);
    for hz in [2.0, 5.0, 10.0] {
        let (fast, decisions) = metrics(hz);
        // It really decided on every frame.
        assert!(
            decisions as f64 > 0.8 * hz * base_decisions as f64,
            "{hz} Hz: {decisions} decisions against {base_decisions} at 1 Hz"
        );
        for name in ["fsm", "qmdp"] {
            let (b, f) = (&base.planners[name].all, &fast.planners[name].all);
            // One scored decision a model step, so about as many as at 1 Hz (the closed
            // loops differ: a scenario ends when the ego clears).
            let (fs, bs) = (f.scored_steps as f64, b.scored_steps as f64);
            assert!(
                (fs - bs).abs() <= 0.05 * bs,
                "{name} at {hz} Hz: {fs} scored, {bs} at 1 Hz"
            );
            assert!(
                f.action_accuracy >= b.action_accuracy - 0.02,
                "{name} at {hz} Hz: action accuracy {} against {} at 1 Hz",
                f.action_accuracy,
                b.action_accuracy
            );
            // At most one more scenario with a collision than at 1 Hz: the sampling noise of
            // 60 closed loops (POMCP and DESPOT show it at 2 Hz, docs/RESULTS.md); over
            // 1000 scenarios the faster rates are as safe or safer.
            let one = 1.0 / list.len() as f64;
            assert!(
                f.collision_free_rate >= b.collision_free_rate - one - 1e-9,
                "{name} at {hz} Hz: collision-free {} against {} at 1 Hz",
                f.collision_free_rate,
                b.collision_free_rate
            );
        }
    }
}
