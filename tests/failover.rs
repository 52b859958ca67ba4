//! When a replica dies, the client re-creates its session on another replica, which starts
//! from the prior belief. This measures, over the paper's suite, how many frames the new
//! session's recommendation takes to agree again with an uninterrupted session's fed the
//! same frames, and checks it settles. The figures are in docs/DEPLOY.md.

use rowguard::eval::ClosedLoop;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig, scenario_model};
use rowguard::intersection::ConflictTable;
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionPipeline};
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::sensors::Frame;
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};
use std::sync::Arc;

fn actions(
    scenario: &Scenario,
    kind: PlannerKind,
    frames: &[Frame],
    config: &SuiteConfig,
    cache: &QmdpCache,
    conflicts: Arc<ConflictTable>,
    seed: u64,
) -> Vec<RowAction> {
    let model = scenario_model(scenario, &config.session.model, conflicts);
    let mut p = SessionPipeline::new(kind, model, seed, &config.session, cache).unwrap();
    frames
        .iter()
        .map(|f| {
            let obs = p.perceive(f);
            p.step(&obs, f.timestamp_s).unwrap().action
        })
        .collect()
}

#[test]
fn a_recreated_session_settles_within_a_few_frames() {
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let conflicts = Arc::new(ConflictTable::new(&config.sim.layout));
    let cache = QmdpCache::default();
    let list = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let mut report = String::new();
    for kind in [PlannerKind::Qmdp, PlannerKind::Despot] {
        let mut settle = Vec::new();
        let mut never = 0;
        for scenario in &list {
            let frames = ClosedLoop::oracle_frames(scenario, &config);
            let cut = 4;
            if frames.len() <= cut + 3 {
                continue;
            }
            let whole = actions(
                scenario,
                kind,
                &frames,
                &config,
                &cache,
                conflicts.clone(),
                scenario.seed,
            );
            // The replacement session, re-created with the same request (so the same
            // seed), sees only the frames after the failure.
            let after = actions(
                scenario,
                kind,
                &frames[cut..],
                &config,
                &cache,
                conflicts.clone(),
                scenario.seed,
            );
            // Settled: the first frame from which the recommendation agrees with the
            // uninterrupted session's for three frames running (or to the end).
            let n = after.len();
            let agrees = |k: usize| after[k] == whole[cut + k];
            let agree_from = (0..n)
                .find(|&k| (k..(k + 3).min(n)).all(agrees))
                .unwrap_or(n);
            if agree_from == n {
                never += 1;
            } else {
                settle.push(agree_from);
            }
        }
        settle.sort();
        let q = |p: f64| settle[((settle.len() - 1) as f64 * p).round() as usize];
        let mean = settle.iter().sum::<usize>() as f64 / settle.len() as f64;
        report.push_str(&format!(
            "{}: {} scenarios, frames to settle after a failover at frame 4: mean {:.2}, median {}, p90 {}, max {}; never re-agreed: {}\n",
            kind.name(),
            settle.len() + never,
            mean,
            q(0.5),
            q(0.9),
            settle.last().unwrap(),
            never
        ));
        assert!(q(0.5) <= 2, "{kind:?}: median {} frames", q(0.5));
        assert!(
            never * 10 <= settle.len() + never,
            "{kind:?}: {never} never re-agreed"
        );
    }
    eprintln!("{report}");
}
